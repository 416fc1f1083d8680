"""Runtime controllers of the designs (the loop's Controller protocol: ``dt``, ``reset``, ``update``).

Three laws, one per (kind, mode) of :mod:`ratetable.control.design`; each
is the design's discrete state space (:func:`~ratetable.control.design.pi_state_space`,
:func:`~ratetable.control.design.lqr_state_space`) plus feed-forward,
command clamping and back-calculation anti-windup
(``dt (v - v*) / t_track`` bleeds the integrating state while clamped):

* ``pi`` / ``rate``: :class:`ModelPIController`, the loop's
  :class:`ratetable.loop.PIRateController` (same law, same anti-windup)
  with a feed-forward that may depend on the measurements (cogging at the
  measured angle);
* ``pi`` / ``position``: :class:`PositionPIController`,
  ``v = v_ff + kp (w_ref - w) + ki (phi_ref - phi)``; while clamped the
  reference angle slips (``phi_ref`` is shifted by the back-calculation), so
  a long saturation does not leave an angle debt to be made up later;
* ``pid``: :class:`PIDController`, either mode, with a filtered derivative
  of the measured rate (no derivative kick on reference steps);
* ``lqr``: :class:`LQRController`, ``v = v_ff - k_w (w - w_ref) - k_i (i -
  i_ff) - k_z z [- k_phi (phi - phi_ref)]`` with ``z`` the discrete integral
  of the rate error (rate; back-calculation on ``z``) or of the angle error
  (position; the reference angle slips while clamped, as in the PI).

**Reference.**  A plain callable ``w_ref(t)`` [rad/s]; a
:class:`ratetable.loop.ProfileReference` (what ``ratetable run`` builds from a
profile CSV) or a :class:`ratetable.profiles.Profile`: both add ``phi_ref,
a_ref, v_ff``, interpolated alike, so a law flies the same trajectory on
either.  In the position modes ``phi_ref`` is the profile's angle, or the running sum
``phi_ref += dt w_ref`` for a plain ``w_ref(t)`` (the model the design analysed); either way it is
synchronised to the measured angle at the first update.

**Feed-forward** (``feedforward=``): ``"model"`` — the model's friction,
cogging and back-EMF (and ``J a_ref`` when the reference has ``a_ref``) at
the measured angle, :class:`ratetable.control.feedforward.ModelFeedForward`;
``"profile"`` — the profile's ``v_ff`` column (the OCP's full inverse
dynamics at ``phi_ref``; the LQR current reference then comes from the
model); ``"none"``.  Leads: the runner holds each command over the period
(on average a delay of ``dt/2``) and the current follows the voltage with
the electrical lag ``L/R``, which the quasi-static model feed-forward
leaves out.  So the model feed-forward is evaluated ``ff_lead`` ahead
(``L/R + dt/2``, :attr:`ratetable.control.design.Design.ff_lead`) and a
profile's ``v_ff``, whose inverse dynamics already contain ``L di/dt``,
``profile_lead`` ahead (``dt/2``, :attr:`~ratetable.control.design.Design.profile_lead`);
the LQR's current reference ``i_ff`` stays at ``t``.

**Feedback.**  ``feedback`` is ``w`` (true rate), ``w_est`` (the runner's
estimator output) or ``gyro_w``; ``angle_feedback`` is ``phi`` or
``enc_phi``; the LQR also reads ``i_motor``.
"""

from __future__ import annotations

import math
from typing import Mapping

from ratetable.defaults import CONTROLLER, CONTROLLER_LAW
from ratetable.control.feedforward import ModelFeedForward
from ratetable.control.linear import ANGLE_FEEDBACK, RATE_FEEDBACK
from ratetable.errors import ConfigError
from ratetable.loop.compiled import law_of
from ratetable.loop.controllers import PIRateController

__all__ = ["ModelPIController", "PositionPIController", "PIDController", "LQRController", "make_controller", "FEEDFORWARD_MODES"]

FEEDFORWARD_MODES = ("model", "profile", "none")


class _Reference:
    """Uniform view of a reference: ``sample(t) -> (phi_ref | None, w_ref, a_ref | None, v_ff | None)``.

    A profile, whether a :class:`ratetable.profiles.Profile` (``__call__`` ->
    ``ProfileSample``) or the run's :class:`ratetable.loop.ProfileReference`
    (``sample``), gives its own angle, acceleration and ``v_ff``, so both fly
    the same law; a plain ``w_ref(t)`` has none of them.
    """

    def __init__(self, reference):
        if not callable(reference):
            raise ConfigError(f"reference must be callable (w_ref(t), ProfileReference or Profile), got {reference!r}")
        self.ref = reference
        if callable(getattr(reference, "sample", None)):
            self.kind = "profile"
            self._sample = reference.sample      # ratetable.loop.ProfileReference
        elif all(hasattr(reference, a) for a in ("phi_ref", "a_ref", "v_ff", "w_ref")) and hasattr(reference, "w"):
            self.kind = "profile"
            self._sample = reference             # ratetable.profiles.Profile: __call__ -> ProfileSample
        else:
            self.kind = "rate"

    def sample(self, t: float):
        if self.kind == "profile":
            return tuple(self._sample(t))
        return None, float(self.ref(t)), None, None

    def w(self, t: float) -> float:
        return self.sample(t)[1]


def _feedforward(mode: str, ref: _Reference, terms, params):
    if mode not in FEEDFORWARD_MODES:
        raise ConfigError(f"feedforward must be one of {', '.join(FEEDFORWARD_MODES)}, got {mode!r}")
    if mode == "profile" and ref.kind == "rate":
        raise ConfigError("feedforward = 'profile' needs a profile reference (it has no v_ff)")
    return ModelFeedForward(terms, params) if mode in ("model", "profile") else None


def _lead(ff_lead) -> float:
    if not (ff_lead >= 0 and math.isfinite(ff_lead)):
        raise ConfigError(f"ff_lead must be >= 0 s, got {ff_lead!r}")
    return float(ff_lead)


def _check(dt, v_limit, t_track, feedback, angle_feedback):
    for name, val in (("dt", dt), ("v_limit", v_limit), ("t_track", t_track)):
        if not (val > 0 and math.isfinite(val)):
            raise ConfigError(f"controller {name} must be a positive number, got {val!r}")
    if dt / t_track > 1.0:
        raise ConfigError(f"t_track = {t_track!r} s is shorter than the period dt = {dt!r} s")
    if feedback not in RATE_FEEDBACK:
        raise ConfigError(f"rate feedback must be one of {', '.join(RATE_FEEDBACK)}, got {feedback!r}")
    if angle_feedback not in ANGLE_FEEDBACK:
        raise ConfigError(f"angle feedback must be one of {', '.join(ANGLE_FEEDBACK)}, got {angle_feedback!r}")


class ModelPIController(PIRateController):
    """The loop's PI rate controller with a measurement-dependent feed-forward (see module docstring).

    Parameters
    ----------
    reference : w_ref(t), ProfileReference or Profile.
    dt, kp, ki, v_limit, t_track, feedback : as :class:`ratetable.loop.PIRateController`.
    angle_feedback : angle the cogging feed-forward is evaluated at.
    feedforward : ``"model"``, ``"profile"`` or ``"none"``.
    ff_terms, params : terms and plant parameters of the model feed-forward.
    """

    def __init__(self, reference, dt: float, *, kp: float, ki: float, v_limit: float = CONTROLLER["v_limit"],
                 t_track: float = CONTROLLER["t_track"], feedback: str = "gyro_w", angle_feedback: str = "enc_phi",
                 feedforward: str = "model", ff_terms=("friction", "cogging", "backemf", "inertia"), params=None,
                 ff_lead: float = CONTROLLER_LAW["ff_lead"],
                 profile_lead: float = CONTROLLER_LAW["profile_lead"]):
        _check(dt, v_limit, t_track, feedback, angle_feedback)
        self.ref = _Reference(reference)
        self.ff_mode = feedforward
        self.ff = _feedforward(feedforward, self.ref, ff_terms, params)
        self.ff_lead, self.profile_lead = _lead(ff_lead), _lead(profile_lead)
        self.angle_feedback = angle_feedback
        self._m: Mapping[str, float] = {}
        super().__init__(self.ref.w, dt, kp=kp, ki=ki, v_limit=v_limit, t_track=t_track, feedback=feedback,
                         feedforward=None if self.ff is None else self._v_ff)

    def _v_ff(self, t: float) -> float:
        if self.ff_mode == "profile":
            # the profile's v_ff leads by profile_lead (half a period of hold)
            return self.ref.sample(t + self.profile_lead)[3]
        # the model feed-forward leads by ff_lead (current lag L/R + half a period of hold)
        _, w_l, a_l, _ = self.ref.sample(t + self.ff_lead)
        phi = self._m[self.angle_feedback] + self.ff_lead * w_l
        return self.ff(phi, w_l, a_l or 0.0)[1]

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        self._m = measurements
        return super().update(t, measurements)

    def compiled_law(self):
        """This law in plain numbers for a compiled period loop (:mod:`ratetable.loop.compiled`)."""
        return law_of(self, ModelPIController, "pi", "rate", ("kp", "ki"))


class _Synchronised:
    """Shared parts of the position-synchronised and LQR laws."""

    #: True when the law needs the current reference i_ff (state feedback on the current).
    needs_current = False

    def __init__(self, reference, dt, v_limit, t_track, feedback, angle_feedback, feedforward, ff_terms, params,
                 ff_lead=0.0, profile_lead=0.0):
        _check(dt, v_limit, t_track, feedback, angle_feedback)
        self.ff_lead, self.profile_lead = _lead(ff_lead), _lead(profile_lead)
        self.ref = _Reference(reference)
        self.dt, self.v_limit, self.t_track = float(dt), float(v_limit), float(t_track)
        self.feedback, self.angle_feedback = feedback, angle_feedback
        self.ff_mode = feedforward
        self.ff = _feedforward(feedforward, self.ref, ff_terms, params)

    def reset(self) -> None:
        self.w_ref = math.nan
        self.phi_ref = math.nan
        self._phi_off = None     # measured - reference angle at the first update
        self._phi_sum = 0.0      # sum of dt w_ref (reference without a phi_ref column)
        self.saturated = False

    def _reference(self, t, m):
        phi_r, w_r, a_r, v_ff_p = self.ref.sample(t)
        phi_m = m[self.angle_feedback]
        base = phi_r if phi_r is not None else self._phi_sum
        if self._phi_off is None:
            self._phi_off = phi_m - base
        phi_ref = base + self._phi_off
        if phi_r is None:
            # phi_ref+ = phi_ref + dt w_ref   (the analysed reference generator)
            self._phi_sum += self.dt * w_r
        self.w_ref, self.phi_ref = w_r, phi_ref
        if self.ff is None:
            return phi_ref, w_r, 0.0, 0.0
        # current reference now (LQR only); the command ahead (see the module docstring)
        i_ff = v_ff = 0.0
        if self.needs_current or (self.ff_mode == "model" and self.ff_lead == 0.0):
            i_ff, v_ff = self.ff(phi_m, w_r, a_r or 0.0)
        if self.ff_mode == "model" and self.ff_lead > 0.0:
            _, w_l, a_l, _ = self.ref.sample(t + self.ff_lead)
            v_ff = self.ff(phi_m + self.ff_lead * w_l, w_l, a_l or 0.0)[1]
        elif self.ff_mode == "profile":
            v_ff = self.ref.sample(t + self.profile_lead)[3] if self.profile_lead > 0.0 else v_ff_p
        return phi_ref, w_r, i_ff, v_ff

    def _clip(self, v_star: float) -> float:
        v = min(max(v_star, -self.v_limit), self.v_limit)
        self.saturated = v != v_star
        return v


class PositionPIController(_Synchronised):
    """Position-synchronised PI: ``v = v_ff + kp (w_ref - w) + ki (phi_ref - phi)``.

    Parameters as :class:`ModelPIController`; ``ki`` [V/rad] multiplies the angle error.
    """

    def __init__(self, reference, dt: float, *, kp: float, ki: float, v_limit: float = CONTROLLER["v_limit"],
                 t_track: float = CONTROLLER["t_track"], feedback: str = "gyro_w", angle_feedback: str = "enc_phi",
                 feedforward: str = "model", ff_terms=("friction", "cogging", "backemf", "inertia"), params=None,
                 ff_lead: float = CONTROLLER_LAW["ff_lead"],
                 profile_lead: float = CONTROLLER_LAW["profile_lead"]):
        super().__init__(reference, dt, v_limit, t_track, feedback, angle_feedback, feedforward, ff_terms, params,
                         ff_lead, profile_lead)
        for name, val in (("kp", kp), ("ki", ki)):
            if not (val >= 0 and math.isfinite(val)):
                raise ConfigError(f"PI {name} must be >= 0, got {val!r}")
        if ki == 0:
            raise ConfigError("position-synchronised PI needs ki > 0 (the angle gain)")
        self.kp, self.ki = float(kp), float(ki)
        self.reset()

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        phi_ref, w_ref, _, v_ff = self._reference(t, measurements)
        # v* = v_ff + kp (w_ref - w) + ki (phi_ref - phi)
        v_star = v_ff + self.kp * (w_ref - measurements[self.feedback]) \
            + self.ki * (phi_ref - measurements[self.angle_feedback])
        v = self._clip(v_star)
        # back-calculation on the reference angle: phi_off += dt (v - v*) / (ki t_track)
        self._phi_off += self.dt * (v - v_star) / (self.ki * self.t_track)
        return v

    def compiled_law(self):
        """This law in plain numbers for a compiled period loop (:mod:`ratetable.loop.compiled`)."""
        return law_of(self, PositionPIController, "pi", "position", ("kp", "ki"))


class PIDController(_Synchronised):
    """PID on the rate (rate or position mode) with a filtered derivative of ``u = w - d_weight w_ref``.

    rate:     ``v = v_ff + kp e + I - kd d``, ``I += dt ki e`` (back-calculation while clamped)
    position: ``v = v_ff + kp (w_ref - w) + ki (phi_ref - phi) - kd d`` (reference angle slips while clamped)

    ``d_k = (t_filter d_{k-1} + u_k - u_{k-1}) / (t_filter + dt)``, ``u_{-1} = u_0``; ``d_weight = 1``
    differentiates the error (tracks ramps), 0 the measurement only (no kick on reference steps);
    the law of :func:`ratetable.control.design.pi_state_space` with ``kd > 0``.
    """

    def __init__(self, reference, dt: float, *, mode: str = "rate", kp: float, ki: float, kd: float,
                 t_filter: float, d_weight: float = CONTROLLER_LAW["d_weight"], v_limit: float = CONTROLLER["v_limit"], t_track: float = CONTROLLER["t_track"],
                 feedback: str = "gyro_w", angle_feedback: str = "enc_phi", feedforward: str = "model",
                 ff_terms=("friction", "cogging", "backemf", "inertia"), params=None,
                 ff_lead: float = CONTROLLER_LAW["ff_lead"],
                 profile_lead: float = CONTROLLER_LAW["profile_lead"]):
        super().__init__(reference, dt, v_limit, t_track, feedback, angle_feedback, feedforward, ff_terms, params,
                         ff_lead, profile_lead)
        if mode not in ("rate", "position"):
            raise ConfigError(f"PID mode must be 'rate' or 'position', got {mode!r}")
        for name, val in (("kp", kp), ("ki", ki), ("kd", kd), ("t_filter", t_filter)):
            if not (val >= 0 and math.isfinite(val)):
                raise ConfigError(f"PID {name} must be >= 0, got {val!r}")
        if mode == "position" and ki == 0:
            raise ConfigError("position-synchronised PID needs ki > 0 (the angle gain)")
        self.mode = mode
        if not (0.0 <= d_weight <= 1.0):
            raise ConfigError(f"PID d_weight must be in [0, 1], got {d_weight!r}")
        self.kp, self.ki, self.kd, self.t_filter = float(kp), float(ki), float(kd), float(t_filter)
        self.d_weight = float(d_weight)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.integral = 0.0
        self.d = 0.0
        self._y_prev = None

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        phi_ref, w_ref, _, v_ff = self._reference(t, measurements)
        y = measurements[self.feedback]
        u = y - self.d_weight * w_ref
        if self._y_prev is None:
            self._y_prev = u
        # d = (tf d + u - u_prev) / (tf + dt),  u = y - c w_ref
        self.d = (self.t_filter * self.d + u - self._y_prev) / (self.t_filter + self.dt)
        self._y_prev = u
        e = w_ref - y
        v_star = v_ff + self.kp * e - self.kd * self.d
        if self.mode == "rate":
            v_star += self.integral
        else:
            v_star += self.ki * (phi_ref - measurements[self.angle_feedback])
        v = self._clip(v_star)
        if self.mode == "rate":
            # I += dt (ki e + (v - v*) / t_track)
            self.integral += self.dt * (self.ki * e + (v - v_star) / self.t_track)
        else:
            self._phi_off += self.dt * (v - v_star) / (self.ki * self.t_track)
        return v

    def compiled_law(self):
        """This law in plain numbers for a compiled period loop (:mod:`ratetable.loop.compiled`)."""
        return law_of(self, PIDController, "pid", self.mode, ("kp", "ki", "kd", "t_filter", "d_weight"))


class LQRController(_Synchronised):
    """State feedback with integral action (see module docstring and :func:`ratetable.control.design.design_lqr`).

    Parameters
    ----------
    mode : ``"rate"`` (gains ``k_w, k_i, k_z``) or ``"position"`` (``k_phi, k_w, k_i, k_z``).
    Other parameters as :class:`ModelPIController`.
    """

    def __init__(self, reference, dt: float, *, mode: str, k_w: float, k_i: float, k_z: float, k_phi: float = 0.0,
                 v_limit: float = CONTROLLER["v_limit"], t_track: float = CONTROLLER["t_track"],
                 feedback: str = "gyro_w", angle_feedback: str = "enc_phi", feedforward: str = "model",
                 ff_terms=("friction", "cogging", "backemf", "inertia"), params=None,
                 ff_lead: float = CONTROLLER_LAW["ff_lead"],
                 profile_lead: float = CONTROLLER_LAW["profile_lead"]):
        super().__init__(reference, dt, v_limit, t_track, feedback, angle_feedback, feedforward, ff_terms, params,
                         ff_lead, profile_lead)
        if mode not in ("rate", "position"):
            raise ConfigError(f"LQR mode must be 'rate' or 'position', got {mode!r}")
        for name, val in (("k_w", k_w), ("k_i", k_i), ("k_z", k_z), ("k_phi", k_phi)):
            if not math.isfinite(val):
                raise ConfigError(f"LQR gain {name} must be finite, got {val!r}")
        if k_z == 0:
            raise ConfigError("LQR needs k_z != 0 (integral action)")
        self.mode = mode
        self.k_w, self.k_i, self.k_z, self.k_phi = float(k_w), float(k_i), float(k_z), float(k_phi)
        self.reset()

    needs_current = True

    def reset(self) -> None:
        super().reset()
        self.z = 0.0

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        phi_ref, w_ref, i_ff, v_ff = self._reference(t, measurements)
        e_w = measurements[self.feedback] - w_ref
        e_i = measurements["i_motor"] - i_ff
        # v* = v_ff - k_w e_w - k_i e_i - k_z z [- k_phi e_phi]
        v_star = v_ff - self.k_w * e_w - self.k_i * e_i - self.k_z * self.z
        if self.mode == "position":
            e = measurements[self.angle_feedback] - phi_ref
            v_star -= self.k_phi * e
        else:
            e = e_w
        v = self._clip(v_star)
        if self.mode == "position" and self.k_phi != 0.0:
            # back-calculation on the reference angle (it slips while clamped, as in the PI)
            self._phi_off += self.dt * (v - v_star) / (self.k_phi * self.t_track)
            self.z += self.dt * e
        else:
            # z+ = z + dt e - dt (v - v*) / (k_z t_track)   (back-calculation)
            self.z += self.dt * e - self.dt * (v - v_star) / (self.k_z * self.t_track)
        return v

    def compiled_law(self):
        """This law in plain numbers for a compiled period loop (:mod:`ratetable.loop.compiled`)."""
        return law_of(self, LQRController, "lqr", self.mode, ("k_w", "k_i", "k_z", "k_phi"))


def make_controller(cfg: Mapping, reference, *, rate: float, feedback: str, feedforward=None, params=None,
                    ff_lead: float | None = None, profile_lead: float | None = None):
    """Controller from a ``[controller]`` table (docs/control.md), the ``[loop]`` rate and feedback.

    Parameters
    ----------
    cfg : ``[controller]`` keys: ``kind`` (``pi``/``lqr``), ``mode`` (``rate``/``position``,
        default ``rate``), gains, ``angle_feedback``, ``v_limit``, ``t_track``, ``feedforward``.
    reference : w_ref(t), ProfileReference or Profile.
    rate : loop rate [Hz]; feedback : rate measurement fed back.
    feedforward : overrides ``cfg["feedforward"]``: ``"model"``, ``"profile"``, ``"none"``;
        ``True`` means ``"profile"`` for a profile reference, else ``"model"``; ``False`` ``"none"``.
    params : FMU parameter overrides of the plant (for the model feed-forward).
    ff_lead, profile_lead : override ``cfg["ff_lead"]``, ``cfg["profile_lead"]`` (default 0):
        leads [s] of the model feed-forward and of a profile's ``v_ff``.
    """
    cfg = dict(cfg)
    kind, mode = cfg.get("kind", "pi"), cfg.get("mode", "rate")
    if not (rate > 0 and math.isfinite(rate)):
        raise ConfigError(f"loop rate must be a positive number of Hz, got {rate!r}")
    dt = 1.0 / float(rate)
    ff = feedforward if feedforward is not None else cfg.get("feedforward", CONTROLLER["feedforward"])
    if ff is True:
        ff = "profile" if _Reference(reference).kind != "rate" else "model"
    elif ff is False:
        ff = "none"
    common = dict(v_limit=float(cfg.get("v_limit", CONTROLLER["v_limit"])),
                  t_track=float(cfg.get("t_track", CONTROLLER["t_track"])),
                  feedback=feedback, angle_feedback=cfg.get("angle_feedback", CONTROLLER_LAW["angle_feedback"]),
                  feedforward=ff, ff_terms=tuple(cfg.get("ff_terms", ("friction", "cogging", "backemf", "inertia"))),
                  params=params, ff_lead=float(cfg.get("ff_lead", CONTROLLER_LAW["ff_lead"]) if ff_lead is None else ff_lead),
                  profile_lead=float(cfg.get("profile_lead", CONTROLLER_LAW["profile_lead"]) if profile_lead is None
                                     else profile_lead))

    def need(*names):
        missing = [n for n in names if n not in cfg]
        if missing:
            raise ConfigError(f"[controller] kind = {kind!r}, mode = {mode!r} needs {', '.join(missing)}")
        return {n: float(cfg[n]) for n in names}

    if kind == "pi" and mode == "rate":
        return ModelPIController(reference, dt, **need("kp", "ki"), **common)
    if kind == "pi" and mode == "position":
        return PositionPIController(reference, dt, **need("kp", "ki"), **common)
    if kind == "pid" and mode in ("rate", "position"):
        return PIDController(reference, dt, mode=mode, **need("kp", "ki", "kd", "t_filter"),
                             d_weight=float(cfg.get("d_weight", 1.0)), **common)
    if kind == "lqr" and mode in ("rate", "position"):
        g = need("k_w", "k_i", "k_z", *(("k_phi",) if mode == "position" else ()))
        return LQRController(reference, dt, mode=mode, **g, **common)
    raise ConfigError(f"[controller] kind = {kind!r}, mode = {mode!r}: kind must be 'pi', 'pid' or 'lqr', "
                      f"mode 'rate' or 'position'")
