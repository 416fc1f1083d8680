"""Built-in control laws as plain numbers, for a source that runs them inside its compiled period loop.

A built-in controller (:class:`ratetable.loop.PIRateController`, and
:class:`~ratetable.control.ModelPIController`, :class:`~ratetable.control.PositionPIController`,
:class:`~ratetable.control.PIDController`, :class:`~ratetable.control.LQRController`) whose
feed-forward is none, a profile's ``v_ff``, a ``v_ff(t)`` or the model's at the measured angle (its
CasADi function generated as C) is described by a
:class:`LawSpec`: its law (kind, mode), gains, clamp and anti-windup, the frame channels it reads,
its state (the controller's own attributes, read at the start and written back after every chunk)
and its references sampled for a whole chunk at once (vectorised for
:class:`~ratetable.loop.SegmentSchedule` and :class:`~ratetable.loop.ProfileReference`).  A source
that can run it (:meth:`ratetable.source.fmu_table.FmuTable.compiled_law`) does a chunk of
periods in one call; :class:`ratetable.loop.LoopRunner` chooses that path by itself
(docs/closed_loop.md, "Compiled built-in laws").

:func:`compiled_law` returns ``(None, reason)`` for everything else -- a user's controller, or a
subclass with its own ``update()`` -- which keeps the per-period path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ratetable.loop.setpoint import ProfileReference, SegmentSchedule

__all__ = ["LawSpec", "compiled_law", "law_of"]

#: State of a law: (name in LawSpec.state, controller attribute).
_STATE = {"integral": "integral", "z": "z", "d": "d", "w_ref": "w_ref", "phi_ref": "phi_ref",
          "saturated": "saturated", "phi_sum": "_phi_sum"}


@dataclass
class LawSpec:
    """A built-in law in plain numbers (see module docstring).

    kind, mode : ``pi`` / ``pid`` / ``lqr``; ``rate`` / ``position``.
    feedback, angle_feedback, current : frame channels read (the last two None when unused).
    gains : ``dt, kp, ki, kd, t_filter, d_weight, v_limit, t_track, k_w, k_i, k_z, k_phi`` (0 when unused).
    has_ff : the PI adds ``v_ff`` (the Python controller has a feed-forward).
    has_phi_ref : the reference gives ``phi_ref`` (else the synchronised laws integrate ``dt w_ref``).
    references : ``t`` (array [s]) -> the six arrays ``w_ref, phi_ref, v_ff`` (a profile's, at its lead),
        ``a_ref`` and ``w_ref, a_ref`` at ``t + ff_lead`` (zeros where the law does not use them).
    controller : the Python controller (state read from and written back to it).
    ff_mode : ``"none"``, ``"profile"`` (a function of time) or ``"model"`` (the model at the measured angle).
    needs_current : the LQR's current reference ``i_ff`` from the model.
    ff_lead : lead of the model feed-forward [s].
    ff_model : the :class:`~ratetable.control.feedforward.ModelFeedForward` (its ``c_source()``), or None.
    """

    kind: str
    mode: str
    feedback: str
    angle_feedback: str | None
    current: str | None
    gains: dict
    has_ff: bool
    has_phi_ref: bool
    references: Callable[[np.ndarray], tuple]
    controller: Any = field(repr=False)
    ff_mode: str = "none"
    needs_current: bool = False
    ff_lead: float = 0.0
    ff_model: Any = field(default=None, repr=False)

    @property
    def channels(self) -> tuple[str, ...]:
        """The frame channels the law reads."""
        return tuple(c for c in (self.feedback, self.angle_feedback, self.current) if c is not None)

    def state(self) -> dict:
        """The controller's state as numbers (``has_*`` flags for the ones still unset)."""
        c = self.controller
        s = {k: float(getattr(c, a, 0.0)) for k, a in _STATE.items()}
        off, u_prev = getattr(c, "_phi_off", None), getattr(c, "_y_prev", None)
        s.update(phi_off=0.0 if off is None else float(off), has_phi_off=int(off is not None),
                 u_prev=0.0 if u_prev is None else float(u_prev), has_u_prev=int(u_prev is not None))
        return s

    def load(self, s: dict) -> None:
        """Write the compiled loop's state back into the controller (what its own updates would have left)."""
        c = self.controller
        for k, a in _STATE.items():
            if hasattr(c, a):
                setattr(c, a, bool(s[k]) if k == "saturated" else float(s[k]))
        if hasattr(c, "_phi_off"):
            c._phi_off = float(s["phi_off"]) if s["has_phi_off"] else None
        if hasattr(c, "_y_prev"):
            c._y_prev = float(s["u_prev"]) if s["has_u_prev"] else None


def _rates(ref) -> Callable[[np.ndarray], np.ndarray]:
    """``w_ref(t)`` over an array of times: vectorised for the references ratetable builds."""
    if isinstance(ref, SegmentSchedule):
        return ref.rates
    if isinstance(ref, ProfileReference):
        return lambda t: ref.samples(t)[1]
    return lambda t: np.array([float(ref(tk)) for tk in t.tolist()])


def _function(fn) -> Callable[[np.ndarray], np.ndarray]:
    """``v_ff(t)`` over an array of times (a profile's ``feedforward`` vectorised)."""
    owner = getattr(fn, "__self__", None)
    if isinstance(owner, ProfileReference) and getattr(fn, "__func__", None) is ProfileReference.feedforward:
        return lambda t: owner.samples(t)[3]
    return lambda t: np.array([float(fn(tk)) for tk in t.tolist()])


def _profile_samples(ref) -> Callable[[np.ndarray], tuple]:
    """``(phi_ref, w_ref, a_ref, v_ff)`` of a controllers._Reference over an array of times."""
    if ref.kind == "rate":
        rates = _rates(ref.ref)
        return lambda t: (None, rates(t), None, None)
    if isinstance(ref.ref, ProfileReference):
        return ref.ref.samples
    sample = ref.sample

    def each(t):
        rows = np.array([[math.nan if v is None else float(v) for v in sample(tk)] for tk in t.tolist()])
        return tuple(rows.reshape(-1, 4).T)
    return each


def _gains(ctrl, *names: str) -> dict:
    g = dict.fromkeys(("kp", "ki", "kd", "t_filter", "d_weight", "k_w", "k_i", "k_z", "k_phi"), 0.0)
    g.update(dt=ctrl.dt, v_limit=ctrl.v_limit, t_track=ctrl.t_track)
    g.update({k: float(getattr(ctrl, k)) for k in names})
    return g


def law_of(ctrl, cls, kind: str, mode: str, gains: tuple[str, ...]) -> tuple[LawSpec | None, str]:
    """The :class:`LawSpec` of ``ctrl``, a built-in controller of class ``cls`` (``kind``, ``mode``, its
    gain attributes ``gains``), or ``(None, why not)``.  Called by the controllers' ``compiled_law()``."""
    from ratetable.loop.controllers import PIRateController

    if type(ctrl).update is not cls.update:
        return None, f"{type(ctrl).__name__} has its own update()"
    g = _gains(ctrl, *gains)
    if cls is PIRateController:  # the loop's PI: w_ref(t) and an optional v_ff(t)
        ff = ctrl.feedforward
        rates, ffs = _rates(ctrl.reference), (_function(ff) if ff is not None else None)

        def refs(t):
            w = rates(t)
            z = np.zeros_like(w)
            return w, z, (ffs(t) if ffs is not None else z), z, z, z
        return LawSpec(kind, mode, ctrl.feedback, None, None, g, ff is not None, False, refs, ctrl,
                       ff_mode="none" if ff is None else "profile"), ""
    # the laws of ratetable.control.controllers: a reference view (controllers._Reference) and ff_mode
    samples = _profile_samples(ctrl.ref)
    ff_mode, lead, ff_lead = ctrl.ff_mode, ctrl.profile_lead, ctrl.ff_lead
    pi_rate = (kind, mode) == ("pi", "rate")
    needs_current = bool(getattr(ctrl, "needs_current", False)) and ctrl.ff is not None
    # the model ahead: ModelPIController always, the synchronised laws when ff_lead > 0
    model_ahead = ff_mode == "model" and (pi_rate or ff_lead > 0.0)

    def refs(t):
        phi, w, a, v = samples(t)
        z = np.zeros_like(w)
        if ff_mode == "profile" and (lead > 0.0 or pi_rate):
            v = samples(t + lead)[3]   # the profile's v_ff leads by profile_lead
        elif ff_mode != "profile":
            v = z
        w_l = a_l = z
        if model_ahead:
            _, w_l, a_l, _ = samples(t + ff_lead)
        return (w, z if phi is None else phi, v, z if a is None else a, w_l, z if a_l is None else a_l)

    angle = ctrl.angle_feedback if (not pi_rate or ff_mode == "model") else None
    return LawSpec(kind, mode, ctrl.feedback, angle, "i_motor" if kind == "lqr" else None, g,
                   ctrl.ff is not None if pi_rate else True, (not pi_rate) and ctrl.ref.kind == "profile", refs,
                   ctrl, ff_mode=ff_mode, needs_current=needs_current, ff_lead=ff_lead,
                   ff_model=ctrl.ff if ff_mode == "model" or needs_current else None), ""


def compiled_law(ctrl) -> tuple[LawSpec | None, str]:
    """The :class:`LawSpec` of a controller (its ``compiled_law()``), or ``(None, why it has none)``."""
    fn = getattr(ctrl, "compiled_law", None)
    if fn is None:
        return None, f"{type(ctrl).__name__} is not a built-in law"
    return fn()
