"""Rate-loop designs on the discretised linear model: PI by loop shaping, LQR with integral action.

All designs work on the ZOH discretisation of the design model
(:meth:`ratetable.control.linear.LinearPlant.design_model`) at the loop
period ``dt``: the command is held over the period by the runner, exactly a
zero-order hold, so the discrete model *is* the sampled loop (no
continuous-design-then-discretise error).

**PID** (``td_ratio > 0``): the same with ``- kd d``, ``d`` the filtered
derivative of the measured rate, ``kd = kp Td``, ``Td = td_ratio / wc``
fixed relative to the crossover, so the loop gain stays linear in
``(kp, ki)`` and the same exact solve applies.

**PI** (``mode="rate"``) ``v = kp e + ki dt sum e`` — the discrete law of
:class:`ratetable.loop.PIRateController`, ``C(z) = kp + ki dt / (z - 1)``.
**Position-synchronised PI** (``mode="position"``): the integral of the
rate error is replaced by the measured angle error, ``v = kp (w_ref - w) +
ki (phi_ref - phi)`` (like a vendor's absolute-rate mode: the table angle
stays in step with the profile, no drift of the integral).  In both, the
loop gain is ``L = kp Q1 + ki Q2`` with ``Q1 = P_w`` and ``Q2 = dt/(z-1) P_w``
(rate) or ``Q2 = P_phi`` (position).  Asking ``L(exp(j wc dt)) =
-exp(j pm)`` (unit gain and the phase margin at the crossover ``wc``) is a
real 2x2 linear system for ``(kp, ki)``: solved exactly.  A bandwidth
specification is met by a root search on ``wc`` (closed-loop -3 dB
bandwidth as a function of the crossover).

**LQR** (:func:`design_lqr`): ``control.dlqr`` on the discrete model
augmented with a discrete integrator of the rate error (``mode="rate"``,
states ``w, i, z``) or with the angle error and its integral
(``mode="position"``, states ``phi, w, i, z``); weights ``Q = diag(...)``
scaled with the target bandwidth, ``R = rho`` found by a root search so
that the closed loop has the requested bandwidth.  The integrator removes
the steady-state error under a constant disturbance torque.

Each design returns a :class:`Design`: gains, analysis (margins, bandwidth),
the discrete plant and controller, and :meth:`Design.controller` builds the
runtime controller (the loop's Controller protocol).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import control as ct
import numpy as np
from scipy.optimize import brentq

from ratetable.defaults import CONTROLLER, LOOP
from ratetable.control.analysis import LoopAnalysis, analyse, closed_loop, quick
from ratetable.control.linear import ANGLE_FEEDBACK, RATE_FEEDBACK, LinearPlant, linearise
from ratetable.errors import ConfigError

__all__ = ["Design", "design_pi", "design_lqr", "pi_from_crossover", "pi_state_space", "lqr_state_space",
           "DEFAULT_PM_DEG", "DEFAULT_TD_RATIO", "DEFAULT_N_FILTER", "MODES"]

#: Default phase-margin specification of the PI designs [deg].
DEFAULT_PM_DEG = 60.0
#: Default derivative time of the PID designs relative to the crossover (Td = ratio / wc).
DEFAULT_TD_RATIO = 0.5
#: Default derivative filter of the PID designs (Tf = Td / N).
DEFAULT_N_FILTER = 8.0
MODES = ("rate", "position")


@dataclass
class Design:
    """A designed discrete rate controller and its analysis.

    Attributes
    ----------
    kind : ``"pi"`` or ``"lqr"``; mode : ``"rate"`` or ``"position"``.
    gains : gain name -> value (SI: V/(rad/s), V/rad, V/A, V/(rad s)).
    dt : loop period [s].
    feedback, angle_feedback : measurement names fed back.
    plant : the linear model designed on; P : discrete design plant; K : discrete controller.
    analysis : margins and bandwidth of the discrete loop.
    spec : the specification (bandwidth, phase margin, weights...).
    out : index of the fed-back rate among the outputs of ``P``.
    """

    kind: str
    mode: str
    gains: dict
    dt: float
    feedback: str
    angle_feedback: str
    plant: LinearPlant = field(repr=False)
    P: ct.StateSpace = field(repr=False)
    K: ct.StateSpace = field(repr=False)
    analysis: LoopAnalysis
    spec: dict = field(default_factory=dict)
    out: int = 0  # index of the fed-back rate among the outputs of P

    @property
    def loop(self) -> ct.StateSpace:
        from ratetable.control.analysis import loop_gain

        return loop_gain(self.P, self.K)

    @property
    def closed_loop(self) -> ct.StateSpace:
        return closed_loop(self.P, self.K, self.out)

    def controller(self, reference, *, feedforward="model", v_limit: float = CONTROLLER["v_limit"],
                   t_track: float = CONTROLLER["t_track"], params: Mapping[str, float] | None = None,
                   ff_lead: float | None = None, profile_lead: float | None = None):
        """The runtime controller for ``reference`` (see :mod:`ratetable.control.controllers`).

        ``ff_lead`` and ``profile_lead`` default to :attr:`ff_lead` and :attr:`profile_lead`.
        """
        from ratetable.control.controllers import make_controller

        cfg = self.to_config(v_limit=v_limit, t_track=t_track)
        return make_controller(cfg["controller"], reference, rate=cfg["loop"]["rate"],
                               feedback=cfg["loop"]["feedback"], feedforward=feedforward, params=params,
                               ff_lead=self.ff_lead if ff_lead is None else ff_lead,
                               profile_lead=self.profile_lead if profile_lead is None else profile_lead)

    @property
    def ff_lead(self) -> float:
        """Lead [s] of the model feed-forward: the electrical time constant (fastest pole of the rate plant) + dt/2."""
        poles = np.linalg.eigvals(self.plant.design_model(["w"]).A)
        return float(1.0 / np.abs(poles).max() + 0.5 * self.dt)

    @property
    def profile_lead(self) -> float:
        """Lead [s] of a profile's ``v_ff`` (its inverse dynamics contain ``L di/dt``): the hold's ``dt/2``."""
        return 0.5 * self.dt

    def to_config(self, *, v_limit: float = CONTROLLER["v_limit"], t_track: float = CONTROLLER["t_track"],
                  feedforward: bool = CONTROLLER["feedforward"]) -> dict:
        """Run-config fragment ``{"loop": ..., "controller": ..., "design": ...}`` (docs/control.md).

        ``loop`` holds the keys the design depends on (``rate``, ``feedback``);
        ``controller`` the law (``kind``; ``mode`` unless ``pi``/``rate``,
        which is the built-in PI; ``angle_feedback`` in position mode), the
        gains, ``v_limit``, ``t_track``, ``feedforward``; ``design`` the
        specification and the analysis (information only, not read back).
        The run-config schema refuses a key the law does not use.
        """
        ctl = {"kind": self.kind}
        if not (self.kind == "pi" and self.mode == "rate"):  # PI/rate: the built-in PI of a run config
            ctl["mode"] = self.mode
        if self.mode == "position":
            ctl["angle_feedback"] = self.angle_feedback
        ctl.update(self.gains)
        ctl.update({"v_limit": float(v_limit), "t_track": float(t_track), "feedforward": bool(feedforward)})
        if "mode" in ctl:
            ctl["ff_lead"] = self.ff_lead
            ctl["profile_lead"] = self.profile_lead
        info = {**self.spec, "w0": self.plant.w0, "phi0": self.plant.phi0, **self.analysis.as_dict(),
                "ff_lead": self.ff_lead, "profile_lead": self.profile_lead}
        return {"loop": {"rate": 1.0 / self.dt, "feedback": self.feedback}, "controller": ctl, "design": info}


def _check_feedback(feedback: str, angle_feedback: str, mode: str) -> None:
    if feedback not in RATE_FEEDBACK:
        raise ConfigError(f"rate feedback must be one of {', '.join(RATE_FEEDBACK)}, got {feedback!r}")
    if angle_feedback not in ANGLE_FEEDBACK:
        raise ConfigError(f"angle feedback must be one of {', '.join(ANGLE_FEEDBACK)}, got {angle_feedback!r}")
    if mode not in MODES:
        raise ConfigError(f"controller mode must be one of {', '.join(MODES)}, got {mode!r}")


def _check_positive(**vals) -> None:
    for name, val in vals.items():
        if val is not None and not (val > 0 and math.isfinite(val)):
            raise ConfigError(f"{name} must be a positive number, got {val!r}")


# --------------------------------------------------------------------------------------- PI
def pi_state_space(kp: float, ki: float, dt: float, mode: str, kd: float = 0.0, tf: float = 0.0,
                   d_weight: float = 1.0) -> ct.StateSpace:
    """Discrete PI / PID as ``K: [r, y...] -> v`` (rate: ``y = [w]``; position: ``y = [w, phi]``).

    rate:      ``I+ = I + dt ki (r - w)``, ``v = kp (r - w) + I - kd d``
    position:  ``phi_ref+ = phi_ref + dt r``, ``v = kp (r - w) + ki (phi_ref - phi) - kd d``

    ``d`` (PID only, ``kd > 0``) is the filtered derivative of ``u = w - c r``
    (``c = d_weight``: 1 derivative of the error, 0 of the measurement only),
    backward Euler of ``s / (tf s + 1)``: ``d_k = (tf d_{k-1} + u_k - u_{k-1}) / (tf + dt)``
    (states ``d_{k-1}, u_{k-1}`` after the first one).
    """
    if mode == "rate":
        A, B, C, D = [[1.0]], [[dt * ki, -dt * ki]], [[1.0]], [[kp, -kp]]
    else:
        A, B, C, D = [[1.0]], [[dt, 0.0, 0.0]], [[ki]], [[kp, -kp, -ki]]
    if kd == 0.0:
        return ct.ss(A, B, C, D, dt)
    a, b = tf / (tf + dt), 1.0 / (tf + dt)
    n_in = len(B[0])
    c = d_weight
    # s1 = d_{k-1}, s2 = u_{k-1}:  d_k = a s1 - b s2 + b u_k,  u = w - c r
    A = [[1.0, 0.0, 0.0], [0.0, a, -b], [0.0, 0.0, 0.0]]
    B = [B[0], [-c * b, b] + [0.0] * (n_in - 2), [-c, 1.0] + [0.0] * (n_in - 2)]
    C = [[C[0][0], -kd * a, kd * b]]
    D = [[D[0][0] + kd * b * c, D[0][1] - kd * b] + D[0][2:]]
    return ct.ss(A, B, C, D, dt)


def _pi_plant(lin: LinearPlant, dt: float, feedback: str, angle_feedback: str, mode: str) -> ct.StateSpace:
    if mode == "rate":
        return ct.sample_system(lin.design_model([feedback]), dt, method="zoh")
    return ct.sample_system(lin.design_model([feedback, angle_feedback], with_angle=True), dt, method="zoh")


def _freq(P: ct.StateSpace, w: float) -> np.ndarray:
    return np.atleast_1d(np.squeeze(P.frequency_response([w]).complex))


def _derivative(wc: float, dt: float, tf: float) -> complex:
    # D(z) = (z - 1) / ((tf + dt) z - tf), backward Euler of s / (tf s + 1)
    z = np.exp(1j * wc * dt)
    return (z - 1.0) / ((tf + dt) * z - tf)


def pi_from_crossover(P: ct.StateSpace, wc: float, pm_deg: float, mode: str, td: float = 0.0,
                      tf: float = 0.0) -> tuple[float, float]:
    """``(kp, ki)`` with ``|L| = 1`` and phase margin ``pm_deg`` at ``wc`` [rad/s] (exact).

    With ``td > 0`` (PID, ``kd = kp td``, derivative filter ``tf``) the loop
    gain is still linear in ``(kp, ki)``: ``L = kp (Q1 + td D Q1) + ki Q2``.
    """
    dt = P.dt
    z = np.exp(1j * wc * dt)
    if mode == "rate":
        pw = complex(_freq(P, wc)[0])
        q1, q2 = pw, pw * dt / (z - 1.0)
    else:
        pw, pphi = (complex(c) for c in _freq(P, wc))
        q1, q2 = pw, pphi
    if td > 0.0:
        q1 = q1 + td * _derivative(wc, dt, tf) * pw
    target = -np.exp(1j * math.radians(pm_deg))
    M = np.array([[q1.real, q2.real], [q1.imag, q2.imag]])
    kp, ki = np.linalg.solve(M, [target.real, target.imag])
    return float(kp), float(ki)


def design_pi(lin: LinearPlant, dt: float = 1.0 / LOOP["rate"], *, bandwidth_hz: float | None = None,
              crossover_hz: float | None = None, pm_deg: float = DEFAULT_PM_DEG, feedback: str = LOOP["feedback"],
              angle_feedback: str = "enc_phi", mode: str = "rate", td_ratio: float = 0.0,
              n_filter: float = DEFAULT_N_FILTER, d_weight: float = 1.0) -> Design:
    """PI or PID (or their position-synchronised forms) for a crossover or a closed-loop bandwidth.

    Parameters
    ----------
    lin : linear plant (:func:`ratetable.control.linear.linearise`).
    dt : loop period [s].
    bandwidth_hz : closed-loop -3 dB bandwidth target [Hz]; or
    crossover_hz : gain-crossover frequency [Hz] (exactly one of the two).
    pm_deg : phase margin at the crossover [deg].
    feedback : rate measurement (``w``, ``w_est``, ``gyro_w``).
    angle_feedback : angle measurement (``phi``, ``enc_phi``), position mode.
    mode : ``"rate"`` or ``"position"``.
    td_ratio : PID: derivative time ``Td = td_ratio / wc`` (``kd = kp Td``, on the measured
        rate); 0 gives the PI.
    n_filter : PID: derivative filter ``Tf = Td / n_filter``.
    d_weight : PID: reference weight of the derivative (1: on the error, tracks ramps;
        0: on the measurement only, no kick on reference steps).  The loop gain of given
        gains does not depend on it; the reference-to-rate bandwidth, hence the bandwidth-matched
        gains, does.
    """
    _check_feedback(feedback, angle_feedback, mode)
    _check_positive(dt=dt, bandwidth_hz=bandwidth_hz, crossover_hz=crossover_hz, n_filter=n_filter)
    if not (td_ratio >= 0 and math.isfinite(td_ratio)):
        raise ConfigError(f"td_ratio must be >= 0, got {td_ratio!r}")
    if not (0.0 < pm_deg < 90.0):
        raise ConfigError(f"phase margin must be between 0 and 90 deg, got {pm_deg!r}")
    if (bandwidth_hz is None) == (crossover_hz is None):
        raise ConfigError("give exactly one of bandwidth_hz and crossover_hz")
    P = _pi_plant(lin, dt, feedback, angle_feedback, mode)
    nyq = math.pi / dt

    n_gen = 1 if mode == "position" else 0

    def law(wc: float):
        td = td_ratio / wc
        tf = td / n_filter
        kp, ki = pi_from_crossover(P, wc, pm_deg, mode, td, tf)
        return kp, ki, kp * td, tf

    def bw_of(wc: float) -> float:
        kp, ki, kd, tf = law(wc)
        if kp < 0 or ki < 0:
            return math.nan
        bw, _ = quick(P, pi_state_space(kp, ki, dt, mode, kd, tf, d_weight), n_gen)
        return bw

    if crossover_hz is not None:
        wc = 2 * math.pi * crossover_hz
        if wc >= nyq:
            raise ConfigError(f"crossover {crossover_hz!r} Hz is above the Nyquist frequency {0.5 / dt!r} Hz")
    else:
        target = bandwidth_hz
        grid = np.geomspace(1e-3 * nyq, 0.6 * nyq, 40)
        vals = np.array([bw_of(w) - target for w in grid])
        bracket = None
        for k in range(len(grid) - 1):
            if np.isfinite(vals[k]) and np.isfinite(vals[k + 1]) and vals[k] <= 0 < vals[k + 1]:
                bracket = (grid[k], grid[k + 1])
                break
        if bracket is None:
            ok = vals[np.isfinite(vals)] + target
            rng = f"{ok.min():.3g} to {ok.max():.3g} Hz" if ok.size else "none"
            raise ConfigError(f"PI bandwidth {bandwidth_hz!r} Hz with phase margin {pm_deg!r} deg is not reachable "
                              f"at dt = {dt!r} s (achievable with positive gains and a stable loop: {rng})")
        wc = brentq(lambda w: bw_of(w) - target, *bracket, xtol=1e-9, rtol=1e-11)
    kp, ki, kd, tf = law(wc)
    K = pi_state_space(kp, ki, dt, mode, kd, tf, d_weight)
    an = analyse(P, K, n_gen) if kp >= 0 and ki >= 0 else None
    if an is None or not an.stable:
        raise ConfigError(f"PI for crossover {wc / (2 * math.pi):.4g} Hz, phase margin {pm_deg!r} deg needs "
                          f"kp = {kp:.4g}, ki = {ki:.4g} (negative or unstable); lower the crossover")
    spec = {"crossover_hz_spec": wc / (2 * math.pi), "pm_deg_spec": float(pm_deg)}
    if bandwidth_hz is not None:
        spec["bandwidth_hz_spec"] = float(bandwidth_hz)
    gains = {"kp": kp, "ki": ki}
    kind = "pi"
    if td_ratio > 0:
        kind = "pid"
        gains.update(kd=kd, t_filter=tf, d_weight=float(d_weight))
        spec.update(td_ratio=float(td_ratio), n_filter=float(n_filter))
    return Design(kind, mode, gains, float(dt), feedback, angle_feedback, lin, P, K, an, spec)


# ----------------------------------------------------------------------------------- LQR
def lqr_state_space(K: np.ndarray, c: np.ndarray, dt: float, mode: str) -> ct.StateSpace:
    """Discrete LQR law as ``K: [r, y...] -> v`` with the integrator (and reference angle) as states.

    ``c`` are the measurement scales (``y_j = c_j x_j``; the LQR acts on ``x = y / c``).

    rate (``y = [w, i]``, ``K = [k_w, k_i, k_z]``)::

        z+ = z + dt (w - r);   v = -k_w (w - r) - k_i i - k_z z

    position (``y = [phi, w, i]``, ``K = [k_phi, k_w, k_i, k_z]``)::

        phi_ref+ = phi_ref + dt r;   z+ = z + dt (phi - phi_ref)
        v = -k_phi (phi - phi_ref) - k_w (w - r) - k_i i - k_z z
    """
    K = np.asarray(K, float).ravel()
    if mode == "rate":
        kw, ki, kz = K
        cw, ci = c
        A = [[1.0]]
        B = [[-dt, dt / cw, 0.0]]
        C = [[-kz]]
        D = [[kw, -kw / cw, -ki / ci]]
        return ct.ss(A, B, C, D, dt)
    kphi, kw, ki, kz = K
    cphi, cw, ci = c
    # states (phi_ref, z)
    A = [[1.0, 0.0], [-dt, 1.0]]
    B = [[dt, 0.0, 0.0, 0.0], [0.0, dt / cphi, 0.0, 0.0]]
    C = [[kphi, -kz]]
    D = [[kw, -kphi / cphi, -kw / cw, -ki / ci]]
    return ct.ss(A, B, C, D, dt)


def _lqr_plant(lin, dt, feedback, angle_feedback, mode):
    if mode == "rate":
        outs = [feedback, "i_motor"]
        P = ct.sample_system(lin.design_model(outs), dt, method="zoh")
    else:
        outs = [angle_feedback, feedback, "i_motor"]
        P = ct.sample_system(lin.design_model(outs, with_angle=True), dt, method="zoh")
    C = P.C
    if not np.allclose(C, np.diag(np.diag(C)), rtol=0, atol=1e-12 * np.abs(C).max()):
        raise ConfigError(f"LQR needs each fed-back signal to measure one state; outputs {outs} give C = {C.tolist()}")
    c = np.diag(C).copy()
    if not np.allclose(c, 1.0, rtol=0, atol=1e-12):
        # the runtime law (LQRController) uses the measurements as the states
        raise ConfigError(f"LQR needs unit-gain measurements; outputs {outs} have gains {c.tolist()} "
                          f"(gyro scale factor or misalignment?): design with feedback='w'")
    return P, c


def design_lqr(lin: LinearPlant, dt: float = 1.0 / LOOP["rate"], *, bandwidth_hz: float,
               feedback: str = LOOP["feedback"], angle_feedback: str = "enc_phi", mode: str = "rate",
               integral_ratio: float = 0.25) -> Design:
    """LQR with integral action for a closed-loop bandwidth.

    Weights (on the discrete augmented state, ``wb = 2 pi bandwidth_hz``)::

        rate:     Q = diag(1, 0, (r_i wb)^2)                     over (w, i, z)
        position: Q = diag(wb^2, 1, 0, (r_i wb)^2 wb^2)          over (phi, w, i, z)
        R = rho,  rho found so that the closed-loop bandwidth is bandwidth_hz

    ``r_i = integral_ratio`` sets the integrator's corner relative to the
    bandwidth (how fast a disturbance's steady error is removed).
    """
    _check_feedback(feedback, angle_feedback, mode)
    _check_positive(dt=dt, bandwidth_hz=bandwidth_hz, integral_ratio=integral_ratio)
    P, c = _lqr_plant(lin, dt, feedback, angle_feedback, mode)
    Ad, Bd = P.A, P.B
    n = Ad.shape[0]
    wb = 2 * math.pi * bandwidth_hz
    # augmented: x_aug = (x, z), z+ = z + dt x_0 (x_0 = w in rate mode, phi in position mode)
    Aa = np.block([[Ad, np.zeros((n, 1))], [dt * np.eye(1, n), np.ones((1, 1))]])
    Ba = np.vstack([Bd, np.zeros((1, 1))])
    if mode == "rate":
        Q = np.diag([1.0, 0.0, (integral_ratio * wb) ** 2])
    else:
        Q = np.diag([wb**2, 1.0, 0.0, (integral_ratio * wb) ** 2 * wb**2])

    n_gen, out = (1, 1) if mode == "position" else (0, 0)

    def build(log_rho: float):
        K, _, _ = ct.dlqr(Aa, Ba, Q, np.array([[10.0**log_rho]]))
        return K, lqr_state_space(K, c, dt, mode)

    def bw_of(log_rho: float) -> float:
        return quick(P, build(log_rho)[1], n_gen, out)[0]

    grid = np.linspace(-12.0, 6.0, 25)
    vals = np.array([bw_of(g) - bandwidth_hz for g in grid])
    bracket = None
    for k in range(len(grid) - 1):
        if vals[k] > 0 >= vals[k + 1]:
            bracket = (grid[k], grid[k + 1])
            break
    if bracket is None:
        fin = vals[np.isfinite(vals)] + bandwidth_hz
        raise ConfigError(f"LQR bandwidth {bandwidth_hz!r} Hz not reachable at dt = {dt!r} s "
                          f"(rho from 1e-12 to 1e6 gives {fin.min():.3g} to {fin.max():.3g} Hz)")
    log_rho = brentq(lambda g: bw_of(g) - bandwidth_hz, *bracket, xtol=1e-10)
    K, Kss = build(log_rho)
    an = analyse(P, Kss, n_gen, out)
    names = ("k_w", "k_i", "k_z") if mode == "rate" else ("k_phi", "k_w", "k_i", "k_z")
    gains = {nm: float(v) for nm, v in zip(names, np.ravel(K))}
    spec = {"bandwidth_hz_spec": float(bandwidth_hz), "rho": 10.0**log_rho, "integral_ratio": float(integral_ratio),
            "Q_diag": np.diag(Q).tolist()}
    return Design("lqr", mode, gains, float(dt), feedback, angle_feedback, lin, P, Kss, an, spec, out=out)


def design(kind: str, *, rate: float = 0.0, phi0: float = 0.0, bandwidth_hz: float, dt: float = 1.0 / LOOP["rate"],
           params: Mapping[str, float] | None = None, **kw) -> Design:
    """Linearise at ``rate`` [rad/s], ``phi0`` [rad] and design ``kind`` (``"pi"``, ``"pid"`` or ``"lqr"``)."""
    lin = linearise(rate, phi0, params)
    if kind == "pi":
        return design_pi(lin, dt, bandwidth_hz=bandwidth_hz, **kw)
    if kind == "pid":
        kw.setdefault("td_ratio", DEFAULT_TD_RATIO)
        return design_pi(lin, dt, bandwidth_hz=bandwidth_hz, **kw)
    if kind == "lqr":
        return design_lqr(lin, dt, bandwidth_hz=bandwidth_hz, **kw)
    raise ConfigError(f"controller kind must be 'pi', 'pid' or 'lqr', got {kind!r}")


__all__.append("design")
