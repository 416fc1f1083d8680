"""The symbolic plant for optimisation and linearisation, from the Modelica model.

:class:`SymbolicPlant` wraps the causalised CasADi model that the FMU is
built from (:func:`ratetable.compiler.build.table_model`) as CasADi
functions of states, inputs and parameter values.  Nothing here restates the
physics: every expression is taken from the model, and everything derived
(acceleration, jerk, inverse dynamics, Jacobians) is differentiated from it.

States ``x = [platform.phi, platform.w, motor.i]`` (rad, rad/s, A); the
design input is ``v_cmd`` [V]; the other model inputs (disturbance torque
and sensor noise) are zero for design.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ratetable.errors import ConfigError

__all__ = ["SymbolicPlant", "STATE_NAMES", "DESIGN_INPUT"]

#: State names of the table model, in the order this package relies on.
STATE_NAMES = ("platform.phi", "platform.w", "motor.i")
#: The input that profiles and controllers manipulate.
DESIGN_INPUT = "v_cmd"


@dataclass(frozen=True)
class SymbolicPlant:
    """CasADi functions of the table model at given parameter values.

    Build with :meth:`from_model`.  Functions take ``p`` explicitly so one
    compiled problem serves any parameter set; :attr:`p` holds the values of
    this instance.

    Attributes
    ----------
    f : casadi.Function
        ``f(x[3], u[nu], p[np]) -> xdot[3]`` (all model inputs).
    f_v : casadi.Function
        ``f_v(x[3], v, p) -> xdot[3]`` with the non-design inputs at zero.
    accel : casadi.Function
        ``accel(x, p) -> a`` [rad/s^2], the model's ``der(platform.w)``
        (does not depend on ``v_cmd``).
    jerk : casadi.Function
        ``jerk(x, v, p) -> j`` [rad/s^3] = ``d accel/dx . f_v(x, v, p)``.
    output : casadi.Function
        ``output(x, u, p) -> y`` for the FMU outputs (:attr:`outputs`).
    p : numpy.ndarray, shape (np,)
        Parameter values (model defaults with overrides applied).
    """

    model: object
    p: np.ndarray
    f: ca.Function = field(repr=False)
    f_v: ca.Function = field(repr=False)
    accel: ca.Function = field(repr=False)
    jerk: ca.Function = field(repr=False)
    output: ca.Function = field(repr=False)

    @classmethod
    def from_model(cls, params: Mapping[str, float] | None = None, model=None) -> "SymbolicPlant":
        """Symbolic plant of ``model`` (default: the bundled table model).

        Parameters
        ----------
        params : mapping name -> value, optional
            Overrides of the model's parameter defaults (FMU names, SI).
        model : CausalModel, optional
            Default :func:`ratetable.compiler.build.table_model`.
        """
        if model is None:
            from ratetable.compiler.build import table_model

            model = table_model()
        if tuple(model.x_names) != STATE_NAMES:
            raise ConfigError(f"table model states are {model.x_names}, expected {list(STATE_NAMES)}")
        if DESIGN_INPUT not in model.u_names:
            raise ConfigError(f"table model has no input {DESIGN_INPUT!r} (inputs {model.u_names})")
        x = ca.vertcat(*model.x)
        u = ca.vertcat(*model.u)
        p = ca.vertcat(*model.p)
        xdot = ca.vertcat(*model.xdot)
        y = ca.vertcat(*[model.variables[n] for n in model.outputs])
        if ca.depends_on(ca.vertcat(xdot, y), model.t):
            raise ConfigError("table model depends explicitly on time; SymbolicPlant assumes it does not")
        f = ca.Function("f", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
        # design input only: the other inputs at zero
        iv = model.u_names.index(DESIGN_INPUT)
        v = ca.SX.sym("v")
        u_v = ca.vertcat(*[v if k == iv else ca.SX(0) for k in range(len(model.u))])
        xdot_v = ca.substitute(xdot, u, u_v)
        f_v = ca.Function("f_v", [x, v, p], [xdot_v], ["x", "v", "p"], ["xdot"])
        a = xdot_v[1]
        if ca.depends_on(a, v):
            raise ConfigError("der(platform.w) depends on v_cmd directly; expected it through motor.i only")
        accel = ca.Function("accel", [x, p], [a], ["x", "p"], ["a"])
        # j = da/dt = (da/dx) xdot
        j = ca.mtimes(ca.jacobian(a, x), xdot_v)
        jerk = ca.Function("jerk", [x, v, p], [j], ["x", "v", "p"], ["j"])
        output = ca.Function("output", [x, u, p], [y], ["x", "u", "p"], ["y"])
        values = np.array(model.p_default, dtype=float)
        plant = cls(model, values, f, f_v, accel, jerk, output)
        return plant.with_params(params) if params else plant

    # --- names and values -----------------------------------------------------
    @property
    def x_names(self) -> list[str]:
        return list(self.model.x_names)

    @property
    def u_names(self) -> list[str]:
        return list(self.model.u_names)

    @property
    def p_names(self) -> list[str]:
        return list(self.model.p_names)

    @property
    def outputs(self) -> list[str]:
        return list(self.model.outputs)

    def param(self, name: str) -> float:
        """Value of parameter ``name`` (FMU name, SI)."""
        try:
            return float(self.p[self.p_names.index(name)])
        except ValueError:
            raise ConfigError(f"unknown model parameter {name!r}; known: {', '.join(self.p_names)}") from None

    def params(self) -> dict[str, float]:
        """All parameter values as a dict (FMU names)."""
        return {n: float(v) for n, v in zip(self.p_names, self.p)}

    def with_params(self, params: Mapping[str, float] | None) -> "SymbolicPlant":
        """A copy with some parameter values replaced (names and the Modelica source's ranges checked)."""
        from ratetable.ranges import check_values, model_ranges

        values = self.p.copy()
        names = self.p_names
        for k, val in (params or {}).items():
            if k not in names:
                raise ConfigError(f"unknown model parameter {k!r}; known: {', '.join(names)}")
            values[names.index(k)] = float(val)
        check_values(params or {}, model_ranges(self.model))
        return SymbolicPlant(self.model, values, self.f, self.f_v, self.accel, self.jerk, self.output)

    # --- numeric helpers --------------------------------------------------------
    def xdot(self, x, v) -> np.ndarray:
        """``f_v`` at numeric states ``x`` (3,) or (3, n) and voltage(s) ``v``."""
        x = np.asarray(x, float)
        if x.ndim == 1:
            return np.asarray(self.f_v(x, float(v), self.p)).ravel()
        n = x.shape[1]
        return np.asarray(self.f_v.map(n, "serial")(x, np.broadcast_to(np.asarray(v, float), (n,))[None, :],
                                          np.repeat(self.p[:, None], n, 1)))

    def state_jacobian(self) -> ca.Function:
        """``A(x, v, p) -> df_v/dx`` (3x3)."""
        x = ca.SX.sym("x", 3)
        v = ca.SX.sym("v")
        p = ca.SX.sym("p", len(self.p))
        e = self.f_v(x, v, p)
        return ca.Function("A", [x, v, p], [ca.jacobian(e, x), ca.jacobian(e, v)], ["x", "v", "p"], ["A", "B"])

    def stiffness(self, x, v) -> np.ndarray:
        """Largest eigenvalue modulus of ``df/dx`` [1/s] at each column of ``x`` (3, n)."""
        from ratetable.profiles.inverse import mapped

        x = np.atleast_2d(np.asarray(x, float))
        if x.shape[0] != 3:
            x = x.T
        n = x.shape[1]
        v = np.broadcast_to(np.asarray(v, float), (n,))[None, :]
        # the Jacobians of all columns in one mapped call (columns stacked: A is 3 x 3n), then one batched eigvals
        A = np.asarray(mapped(_state_jacobian(self.f_v, len(self.p)), n)(x, v, self.p)[0])
        A = A.reshape(3, n, 3).transpose(1, 0, 2)
        return np.max(np.abs(np.linalg.eigvals(A)), axis=1)


@functools.lru_cache(maxsize=8)
def _state_jacobian(f_v: ca.Function, n_p: int) -> ca.Function:
    """``A(x, v, p) -> (df_v/dx, df_v/dv)``, one function per model (so its maps are cached)."""
    x = ca.SX.sym("x", 3)
    v = ca.SX.sym("v")
    p = ca.SX.sym("p", n_p)
    e = f_v(x, v, p)
    return ca.Function("A", [x, v, p], [ca.jacobian(e, x), ca.jacobian(e, v)], ["x", "v", "p"], ["A", "B"])
