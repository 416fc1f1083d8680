"""Linearisation of the table model at an operating point, from the Modelica source.

The model is the causalised CasADi model that the FMU is generated from
(:func:`ratetable.compiler.build.table_model`); ``A, B, C, D`` are its exact
CasADi Jacobians, so nothing here restates the physics.

Operating point ``(w0, phi0)``: the rate ``w0`` [rad/s] is held (``der(w) =
der(i) = 0``) by the current ``i0`` and command ``v0`` that the model's own
equations require at angle ``phi0`` (Newton on the two residuals, using
their Jacobian); ``tau_dist`` and the sensor-noise inputs are 0.  The angle
is not an equilibrium when ``w0 != 0`` (``der(phi) = w0``): the
linearisation is the tangent model at the instant the table passes
``phi0``.  The only angle dependence of the dynamics is the cogging torque,
whose stiffness ``d tau_cog / d phi`` appears as ``A[1, 0]``.

Design models (:meth:`LinearPlant.design_model`) drop that stiffness: the
cogging torque varies with ``phi``, which sweeps through ``N_cog`` periods
per revolution, so a frozen value is not a property of the loop; it acts as
a (small, reported by :attr:`LinearPlant.cogging_stiffness`) disturbance,
compensated by the feed-forward.  With it removed, ``phi`` is a pure
integrator of ``w`` and the ``(w, i)`` block is the rate plant.

States ``x = (platform.phi, platform.w, motor.i)``; inputs ``u = (v_cmd,
tau_dist)``; outputs the FMU outputs (``phi, w, a, i_motor, enc_phi,
gyro_w, acc_t, acc_c``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca
import control as ct
import numpy as np

from ratetable.errors import ConfigError, SimulationError

__all__ = ["LinearPlant", "linearise", "model_functions", "STATE_NAMES", "INPUT_NAMES",
           "RATE_FEEDBACK", "ANGLE_FEEDBACK"]

STATE_NAMES = ("platform.phi", "platform.w", "motor.i")
#: Inputs kept in the linear model (the sensor-noise inputs enter only outputs, additively).
INPUT_NAMES = ("v_cmd", "tau_dist")
#: Rate feedback signals a designed controller may use, and the model output each stands for.
#: ``w_est`` (a fused rate estimate) is modelled as the true rate: an estimator without lag.
RATE_FEEDBACK = {"w": "w", "gyro_w": "gyro_w", "w_est": "w"}
#: Angle feedback signals (position-synchronised modes).  ``phi_est`` (an estimator's angle, the windowed
#: ML's: :meth:`ratetable.estimators.window.WindowRateEstimator.angle`) is modelled as the true angle.
ANGLE_FEEDBACK = {"phi": "phi", "enc_phi": "enc_phi", "phi_est": "phi"}


@dataclass(frozen=True)
class _ModelFunctions:
    """CasADi functions of one causalised model (see :func:`model_functions`)."""

    model: object
    f: ca.Function        # f(x, u, p) -> xdot, u = all model inputs
    h: ca.Function        # h(x, u, p) -> y (FMU outputs)
    var: ca.Function      # var(x, u, p) -> [bearing.tau, cogging.tau]
    p_default: np.ndarray
    outputs: tuple

    def params(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Parameter vector: model defaults with ``overrides`` (FMU names) applied; names and the Modelica
        source's ranges checked (ConfigError)."""
        from ratetable.ranges import check_values, model_ranges

        p = self.p_default.copy()
        names = list(self.model.p_names)
        for k, v in (overrides or {}).items():
            if k not in names:
                raise ConfigError(f"unknown model parameter {k!r}; known: {', '.join(names)}")
            p[names.index(k)] = float(v)
        check_values(overrides or {}, model_ranges(self.model))
        return p

    def u_vector(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        u = np.zeros(len(self.model.u_names))
        for k, v in (values or {}).items():
            u[list(self.model.u_names).index(k)] = float(v)
        return u


_FUNCS: dict[int, _ModelFunctions] = {}


def model_functions(model=None) -> _ModelFunctions:
    """CasADi functions ``f``, ``h`` and the friction/cogging torques of the table model.

    Parameters
    ----------
    model : CausalModel, optional
        Default :func:`ratetable.compiler.build.table_model` (the FMU's model).
    """
    if model is None:
        from ratetable.compiler.build import table_model

        model = table_model()
    got = _FUNCS.get(id(model))
    if got is not None and got.model is model:
        return got
    if tuple(model.x_names) != STATE_NAMES:
        raise ConfigError(f"table model states are {model.x_names}, expected {list(STATE_NAMES)}")
    for name in INPUT_NAMES:
        if name not in model.u_names:
            raise ConfigError(f"table model has no input {name!r} (inputs {model.u_names})")
    for name in ("bearing.tau", "cogging.tau"):
        if name not in model.variables:
            raise ConfigError(f"table model has no variable {name!r} (friction/cogging feed-forward)")
    x, u, p = ca.vertcat(*model.x), ca.vertcat(*model.u), ca.vertcat(*model.p)
    xdot = ca.vertcat(*model.xdot)
    y = ca.vertcat(*[model.variables[n] for n in model.outputs])
    if ca.depends_on(ca.vertcat(xdot, y), model.t):
        raise ConfigError("table model depends explicitly on time; the linearisation assumes it does not")
    f = ca.Function("f", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    h = ca.Function("h", [x, u, p], [y], ["x", "u", "p"], ["y"])
    torques = ca.vertcat(model.variables["bearing.tau"], model.variables["cogging.tau"])
    var = ca.Function("torques", [x, u, p], [torques], ["x", "u", "p"], ["tau"])
    mf = _ModelFunctions(model, f, h, var, np.array(model.p_default, dtype=float), tuple(model.outputs))
    _FUNCS[id(model)] = mf
    return mf


@dataclass(frozen=True)
class LinearPlant:
    """Tangent linear model ``dx = A dx + B du``, ``dy = C dx + D du`` at an operating point.

    Attributes
    ----------
    w0, phi0, i0, v0 : operating point: rate [rad/s], angle [rad], current [A], command [V].
    A : (3, 3); B : (3, 2) for ``(v_cmd, tau_dist)``; C : (8, 3); D : (8, 2).
    outputs : output names (rows of C, D).
    params : parameter values used (FMU names).
    """

    w0: float
    phi0: float
    i0: float
    v0: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    outputs: tuple
    params: dict = field(repr=False)

    @property
    def cogging_stiffness(self) -> float:
        """``J * A[1, 0]`` = d(total torque)/d(phi) at ``phi0`` [N.m/rad] (cogging only)."""
        return float(self.A[1, 0] * self.params["J"])

    def row(self, output: str) -> tuple[np.ndarray, np.ndarray]:
        """``(C_row, D_row)`` of one output."""
        if output not in self.outputs:
            raise ConfigError(f"unknown output {output!r}; outputs: {', '.join(self.outputs)}")
        k = self.outputs.index(output)
        return self.C[k], self.D[k]

    def ss(self) -> ct.StateSpace:
        """The full tangent model as a python-control state space (all outputs)."""
        return ct.ss(self.A, self.B, self.C, self.D, states=list(STATE_NAMES), inputs=list(INPUT_NAMES),
                     outputs=list(self.outputs), name="table")

    def design_model(self, outputs: Sequence[str] = ("w",), *, with_angle: bool = False,
                     disturbance: bool = False) -> ct.StateSpace:
        """Design plant from ``v_cmd`` (and ``tau_dist`` if ``disturbance``) to ``outputs``.

        The cogging stiffness ``A[1, 0]`` is removed (see module docstring).
        ``with_angle`` keeps the state ``phi`` (needed for angle outputs);
        otherwise the states are ``(w, i)``.  Feedback names of
        :data:`RATE_FEEDBACK` / :data:`ANGLE_FEEDBACK` are accepted as outputs.
        """
        names = [RATE_FEEDBACK.get(o, ANGLE_FEEDBACK.get(o, o)) for o in outputs]
        A = self.A.copy()
        A[:, 0] = 0.0
        rows = [self.row(n) for n in names]
        C = np.array([r[0] for r in rows])
        D = np.array([r[1] for r in rows])
        keep = [0, 1, 2] if with_angle else [1, 2]
        if not with_angle and np.any(C[:, 0] != 0.0):
            bad = [o for o, c in zip(outputs, C[:, 0]) if c != 0.0]
            raise ConfigError(f"outputs {bad} depend on the angle; use with_angle=True")
        ins = [0, 1] if disturbance else [0]
        return ct.ss(A[np.ix_(keep, keep)], self.B[np.ix_(keep, ins)], C[:, keep], D[:, ins],
                     states=[STATE_NAMES[k] for k in keep], inputs=[INPUT_NAMES[k] for k in ins],
                     outputs=list(outputs), name="table_design")


def _operating_point(mf: _ModelFunctions, p: np.ndarray, w0: float, phi0: float) -> tuple[float, float]:
    """``(i0, v0)`` with ``der(w) = der(i) = 0`` at ``(phi0, w0)`` (Newton on the model residuals)."""
    z = ca.SX.sym("z", 2)  # (i, v)
    nu = len(mf.model.u_names)
    iv = list(mf.model.u_names).index("v_cmd")
    u = ca.vertcat(*[z[1] if k == iv else ca.SX(0) for k in range(nu)])
    r = mf.f(ca.vertcat(phi0, w0, z[0]), u, p)[1:]
    F = ca.Function("r", [z], [r, ca.jacobian(r, z)])
    zk = np.zeros(2)
    for _ in range(50):
        rk, Jk = (np.asarray(a, float) for a in F(zk))
        rk = rk.ravel()
        try:
            step = np.linalg.solve(Jk, -rk)
        except np.linalg.LinAlgError:  # a saturated amplifier: the residual no longer moves with v
            break
        zk = zk + step
        if np.all(np.abs(step) <= 1e-13 * (1.0 + np.abs(zk))):
            break
    rk = np.asarray(F(zk)[0], float).ravel()
    if not (np.all(np.isfinite(zk)) and np.max(np.abs(rk)) < 1e-9):
        raise SimulationError(f"no steady state at w0 = {w0!r} rad/s, phi0 = {phi0!r} rad "
                              f"(residual {rk.tolist()}): the amplifier cannot hold this rate")
    return float(zk[0]), float(zk[1])


def linearise(w0: float = 0.0, phi0: float = 0.0, params: Mapping[str, float] | None = None,
              model=None) -> LinearPlant:
    """Linearise the table model at rate ``w0`` [rad/s] and angle ``phi0`` [rad].

    Parameters
    ----------
    w0, phi0 : operating point (rate held by the model's steady-state current and voltage).
    params : FMU parameter overrides (e.g. ``{"J": 0.6}``).
    model : CausalModel, optional (default: the bundled table model).

    Returns
    -------
    LinearPlant
    """
    for name, val in (("w0", w0), ("phi0", phi0)):
        if not math.isfinite(val):
            raise ConfigError(f"operating point {name} must be finite, got {val!r}")
    mf = model_functions(model)
    p = mf.params(params)
    i0, v0 = _operating_point(mf, p, float(w0), float(phi0))
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", len(mf.model.u_names))
    iu = [list(mf.model.u_names).index(n) for n in INPUT_NAMES]
    fx, hx = mf.f(x, u, p), mf.h(x, u, p)
    jac = ca.Function("tangent", [x, u], [ca.jacobian(fx, x), ca.jacobian(fx, u), ca.jacobian(hx, x), ca.jacobian(hx, u)])
    x0 = np.array([phi0, w0, i0], float)
    u0 = mf.u_vector({"v_cmd": v0})
    A, Bu, C, Du = (np.asarray(m, float) for m in jac(x0, u0))
    return LinearPlant(float(w0), float(phi0), i0, v0, A, Bu[:, iu], C, Du[:, iu], mf.outputs,
                       dict(zip(mf.model.p_names, map(float, p))))
