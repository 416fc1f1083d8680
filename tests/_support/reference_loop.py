"""An independent reference closed loop: hand-written ODE + hand-written PI + scipy.

Nothing here touches the FMU, the solvers of :mod:`ratetable.plant` or the
controller classes of :mod:`ratetable.loop`: the plant is
:mod:`_support.physics` (tests/_support/physics.py) (the equations typed from the Modelica
sources), the discrete PI with back-calculation anti-windup is written out
again below, and between samples ``scipy.integrate.solve_ivp`` (DOP853)
integrates at a tight tolerance with the command held.  The tests and
``bench/closed_loop.py`` measure the FMU loop against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
from scipy.integrate import solve_ivp


from _support import physics

__all__ = ["ReferenceResult", "reference_closed_loop"]


@dataclass
class ReferenceResult:
    """Reference trajectory: ``x[k]`` is the state at ``t[k] = k dt``, k = 0..n."""

    t: np.ndarray        # (n + 1,) [s]
    x: np.ndarray        # (n + 1, 3) phi [rad], w [rad/s], i [A]
    v_cmd: np.ndarray    # (n,) command held over period k [V]
    w_ref: np.ndarray    # (n,) [rad/s]


def reference_closed_loop(parameters: Mapping[str, float], w_ref: Callable[[float], float], *, dt: float,
                          n: int, kp: float, ki: float, v_limit: float, t_track: float,
                          feedback: str = "w", tau_dist: float = 0.0, rtol: float = 1e-10,
                          atol: float = 1e-14, x0=(0.0, 0.0, 0.0)) -> ReferenceResult:
    """Closed loop with the discrete PI, integrated by solve_ivp between samples.

    Parameters
    ----------
    parameters : FMU parameter values by FMU name.
    w_ref : rate reference [rad/s].
    dt, n : period [s] and number of periods.
    kp, ki, v_limit, t_track : PI gains [V/(rad/s)], [V/rad], clamp [V], tracking constant [s].
    feedback : ``"w"`` (true rate) or ``"gyro_w"`` (noise-free gyro equation).
    rtol, atol : solve_ivp tolerances.
    """
    p = dict(parameters)
    x = np.array(x0, dtype=float)
    ts = np.arange(n + 1) * dt
    xs = np.empty((n + 1, 3))
    xs[0] = x
    vs = np.empty(n)
    wr = np.empty(n)
    integ = 0.0
    for k in range(n):
        tk = k * dt
        u = {"v_cmd": 0.0, "tau_dist": tau_dist}
        y = physics.outputs(x, u, p)[feedback]
        r = w_ref(tk)
        # PI with back-calculation:  e = r - y;  v* = kp e + I;  v = sat(v*);  I += dt (ki e + (v - v*)/t_track)
        e = r - y
        v_star = kp * e + integ
        v = min(max(v_star, -v_limit), v_limit)
        integ = integ + dt * (ki * e + (v - v_star) / t_track)
        u["v_cmd"] = v
        sol = solve_ivp(lambda _t, z: physics.rhs(z, u, p), (tk, (k + 1) * dt), x, method="DOP853",
                        rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"reference solve_ivp failed in period {k}: {sol.message}")
        x = sol.y[:, -1]
        xs[k + 1] = x
        vs[k] = v
        wr[k] = r
    return ReferenceResult(ts, xs, vs, wr)
