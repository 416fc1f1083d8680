"""Friction, cogging, back-EMF and inertia feed-forward from the model's own equations.

The feed-forward is the quasi-static inverse of the table model: the current
``i_ff`` that gives the acceleration ``a`` at rate ``w`` and angle ``phi``
(``der(platform.w) = a``; the model is affine in ``i``, so one Newton step
from ``i = 0`` is exact), and the command ``v_ff`` that holds that current
(``der(motor.i) = 0``; Newton through the amplifier's smooth saturation).
The electrical transient ``L di/dt`` is left to the feedback (it is ~1 ms).

Which torques are compensated is chosen by *zeroing the parameters* of the
others in the model, not by re-typing their formulas:

=========== ================================= ===========================
term        what it compensates                 parameters zeroed when off
=========== ================================= ===========================
friction    bearing friction ``bearing.tau``    ``c_v, T_C, T_S``
cogging     cogging ripple ``cogging.tau``      ``T_cog[1..3]``
backemf     back-EMF ``ke w``                   ``ke``
inertia     ``J a_ref``                         (``a = 0`` when off)
=========== ================================= ===========================

With every term off, ``i_ff = v_ff = 0``.  :meth:`ModelFeedForward.torque`
evaluates the model's friction and cogging torque expressions themselves
(``bearing.tau``, ``cogging.tau``), for reports and tests.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import casadi as ca
import numpy as np

from ratetable.control.linear import model_functions
from ratetable.errors import ConfigError

__all__ = ["ModelFeedForward", "FF_TERMS"]

#: Feed-forward terms and the model parameters zeroed when a term is off.
FF_TERMS = {
    "friction": ("c_v", "T_C", "T_S"),
    "cogging": ("T_cog[1]", "T_cog[2]", "T_cog[3]"),
    "backemf": ("ke",),
    "inertia": (),
}
_NEWTON_V = 6


class ModelFeedForward:
    """``(i_ff, v_ff) = ff(phi, w, a)`` from the table model (see module docstring).

    Parameters
    ----------
    terms : subset of :data:`FF_TERMS`.
    params : FMU parameter overrides of the plant the controller drives.
    model : CausalModel, optional (default: the bundled table model).
    """

    def __init__(self, terms: Iterable[str] = ("friction", "cogging", "backemf", "inertia"),
                 params: Mapping[str, float] | None = None, model=None):
        self.terms = tuple(terms)
        for t in self.terms:
            if t not in FF_TERMS:
                raise ConfigError(f"unknown feed-forward term {t!r}; terms: {', '.join(FF_TERMS)}")
        mf = model_functions(model)
        self._mf = mf
        p = mf.params(params)
        self.p = p.copy()
        names = list(mf.model.p_names)
        for term, zeroed in FF_TERMS.items():
            if term not in self.terms:
                for n in zeroed:
                    p[names.index(n)] = 0.0
        self.p_ff = p
        phi, w, a = ca.SX.sym("phi"), ca.SX.sym("w"), ca.SX.sym("a")
        i_s, v_s = ca.SX.sym("i"), ca.SX.sym("v")
        nu = len(mf.model.u_names)
        iv = list(mf.model.u_names).index("v_cmd")
        u = ca.vertcat(*[v_s if k == iv else ca.SX(0) for k in range(nu)])
        xdot = mf.f(ca.vertcat(phi, w, i_s), u, ca.DM(p))
        acc, di = xdot[1], xdot[2]
        d_acc = ca.jacobian(acc, i_s)
        if ca.depends_on(d_acc, i_s):
            raise ConfigError("der(platform.w) is not affine in motor.i; the feed-forward assumes it is")
        a_use = a if "inertia" in self.terms else ca.SX(0)
        # i_ff: acc(phi, w, i) = a, exact in one step (affine in i)
        acc0 = ca.substitute(acc, i_s, ca.SX(0))
        i_ff = (a_use - acc0) / d_acc
        # v_ff: di/dt(w, i_ff, v) = 0, Newton from v = 0
        g = ca.substitute(di, i_s, i_ff)
        dg = ca.jacobian(g, v_s)
        v = ca.SX(0)
        for _ in range(_NEWTON_V):
            v = v - ca.substitute(g, v_s, v) / ca.substitute(dg, v_s, v)
        res = ca.substitute(g, v_s, v) / ca.substitute(dg, v_s, ca.SX(0))
        self._fn = ca.Function("ff", [phi, w, a], [i_ff, v, res], ["phi", "w", "a"], ["i", "v", "res"])
        x = ca.SX.sym("x", 3)
        self._torque = ca.Function("tq", [x], [mf.var(x, ca.DM.zeros(nu), ca.DM(self.p))])

    def __call__(self, phi: float, w: float, a: float = 0.0) -> tuple[float, float]:
        """``(i_ff [A], v_ff [V])`` at angle ``phi`` [rad], rate ``w`` [rad/s], acceleration ``a`` [rad/s^2]."""
        i, v, res = self._fn(phi, w, a)
        i, v, res = float(i), float(v), float(res)
        # the residual is in volts of the unsaturated amplifier; beyond V_max Newton cannot converge
        if not (math.isfinite(v) and abs(res) < 1e-9 * (1.0 + abs(v))):
            raise ConfigError(f"feed-forward: the amplifier cannot hold w = {w!r} rad/s, a = {a!r} rad/s2 "
                              f"at phi = {phi!r} rad (voltage Newton residual {res!r} V)")
        return i, v

    def c_source(self) -> tuple[bytes, str, int]:
        """``(C source, function name, work size)`` of :meth:`__call__`'s CasADi function ``(phi, w, a) -> (i, v,
        res)`` generated as C (doubles, ``long long`` ints), for a compiled loop that checks ``res`` as
        :meth:`__call__` does (:mod:`ratetable.loop.compiled`)."""
        if self._fn.sz_iw():
            raise ConfigError(f"the feed-forward function needs {self._fn.sz_iw()} integer work entries; "
                              f"the compiled loop passes none")
        cg = ca.CodeGenerator("rt_ff", {"with_header": False, "casadi_real": "double", "casadi_int": "long long"})
        cg.add(self._fn)
        return cg.dump().encode(), self._fn.name(), int(self._fn.sz_w())

    def torque(self, phi, w) -> np.ndarray:
        """The model's ``(bearing.tau, cogging.tau)`` [N.m] at ``phi``, ``w`` (plant parameters)."""
        return np.asarray(self._torque(ca.vertcat(float(phi), float(w), 0.0)), float).ravel()
