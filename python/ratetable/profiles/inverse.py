"""Inverse dynamics of the table model: the current and voltage a motion needs.

The table is differentially flat in its angle: given ``phi, w, a`` and the
jerk ``j``, the model fixes the current ``i`` and the command ``v``.  Both are
found from the model's own equations (no second copy of the physics):

* ``i`` solves ``accel(phi, w, i) = a`` (Newton; the model is affine in
  ``i``, so it converges in one step, the rest are a check);
* ``di/dt`` follows from ``j = da/dphi w + da/dw a + da/di di/dt``;
* ``v`` solves ``f_i(phi, w, i, v) = di/dt`` (Newton from the linearisation
  at ``v = 0``; the amplifier's smooth saturation is concave for ``v > 0``,
  so the iterates approach from inside and never overshoot).

A motion the amplifier cannot produce (needed armature voltage beyond the
smooth voltage limit's asymptote) gives NaN for ``v`` (``i`` is still
given), which callers report.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ratetable.profiles.ocp_cache import fast
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["InverseDynamics", "inverse_dynamics", "steady_state", "mapped"]

#: Newton iterations unrolled for the voltage.
_NEWTON_V = 40
#: Relative residual above which the inverse is reported as NaN.
_TOL = 1e-9


@dataclass(frozen=True)
class InverseDynamics:
    """Current ``i`` [A], current rate ``di`` [A/s] and command ``v`` [V], shape (n,)."""

    i: np.ndarray
    di: np.ndarray
    v: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return np.isfinite(self.v) & np.isfinite(self.i)


@functools.lru_cache(maxsize=4)
def _inverse_function(f_v: ca.Function, accel: ca.Function, n_p: int) -> ca.Function:
    phi, w, a, j = (ca.SX.sym(s) for s in ("phi", "w", "a", "j"))
    p = ca.SX.sym("p", n_p)
    i_sym = ca.SX.sym("i")
    x_sym = ca.vertcat(phi, w, i_sym)
    acc = accel(x_sym, p)
    r_i = ca.Function("r_i", [i_sym, phi, w, a, p], [acc - a, ca.jacobian(acc, i_sym)])
    # i: Newton from 0 (exact after one step when accel is affine in i)
    i = ca.SX(0)
    for _ in range(3):
        r, d = r_i(i, phi, w, a, p)
        i = i - r / d
    x = ca.vertcat(phi, w, i)
    acc_x = ca.substitute(acc, i_sym, i)
    # j = da/dphi * w + da/dw * a + da/di * di
    g = ca.Function("g", [x_sym, p], [ca.jacobian(acc, x_sym)])(x, p)
    di = (j - g[0] * w - g[1] * a) / g[2]
    v_sym = ca.SX.sym("v")
    fi = f_v(x, v_sym, p)[2]
    res_v = fi - di
    dres_v = ca.jacobian(fi, v_sym)

    def r_v(val):
        return ca.substitute(res_v, v_sym, val), ca.substitute(dres_v, v_sym, val)

    r0, d0 = r_v(ca.SX(0))
    v = -r0 / d0
    for _ in range(_NEWTON_V):
        r, d = r_v(v)
        v = v - r / d
    r_end, _ = r_v(v)
    scale = ca.fabs(di) + ca.fabs(r0) + 1.0
    bad_i = ca.fabs(acc_x - a) > _TOL * (ca.fabs(a) + 1.0)
    bad = ca.logic_or(ca.fabs(r_end) > _TOL * scale, bad_i)
    nan = ca.SX(np.nan)
    # the current is still reported when only the voltage is out of reach (callers name the limit)
    return ca.Function("inverse", [phi, w, a, j, p],
                       [ca.if_else(bad_i, nan, i), di, ca.if_else(bad, nan, v)],
                       ["phi", "w", "a", "j", "p"], ["i", "di", "v"])


#: Columns per mapped call: building ``fn.map(n)`` costs ~5 us per column (0.1 s at n = 21000, measured), so
#: longer evaluations run in chunks of this many through one cached map.
MAP_CHUNK = 1024


@functools.lru_cache(maxsize=128)
def _map_of(fn: ca.Function, n: int, shared: tuple[int, ...]) -> ca.Function:
    return fn.map(f"map{n}_{fn.name()}", "serial", n, list(shared), [])


def _map(fn: ca.Function, n: int, shared: tuple[int, ...] = ()) -> ca.Function:
    """``fn`` mapped over ``n`` columns, the inputs ``shared`` the same for every column (not repeated).

    The compiled twin's map once that is available (:func:`ratetable.profiles.ocp_cache.fast`: the same
    values).  A shared input (the parameter vector) is passed once instead of broadcast by the map,
    which copied it to every column: 3x the cost of the model's acceleration (measured, 1024 columns).
    """
    return _map_of(fast(fn), n, shared)


class _Chunked:
    """``fn`` over ``n`` columns, through cached maps of at most :data:`MAP_CHUNK` columns (same values)."""

    def __init__(self, fn: ca.Function, n: int):
        self.fn, self.n = fn, int(n)

    def _columns(self, a) -> bool:
        return np.ndim(a) == 2 and np.shape(a)[1] == self.n

    def _split(self, a, lo, hi, m):
        a = np.asarray(a, float) if not isinstance(a, (int, float)) else a
        if self._columns(a):
            part = a[:, lo:hi]
            return np.pad(part, ((0, 0), (0, m - part.shape[1])), mode="edge") if part.shape[1] < m else part
        return a

    def __call__(self, *args, **kwargs):
        # arguments without a column per evaluation are the same for all: shared, not mapped
        shared = tuple(sorted([k for k, a in enumerate(args) if not self._columns(a)]
                              + [self.fn.index_in(k) for k, a in kwargs.items() if not self._columns(a)]))
        if self.n <= MAP_CHUNK:
            return _map(self.fn, self.n, shared)(*args, **kwargs)
        F, m = _map(self.fn, MAP_CHUNK, shared), MAP_CHUNK
        parts = []
        for lo in range(0, self.n, m):
            hi = min(lo + m, self.n)
            out = F(*[self._split(a, lo, hi, m) for a in args],
                    **{k: self._split(a, lo, hi, m) for k, a in kwargs.items()})
            parts.append((out, hi - lo))
        first = parts[0][0]
        if isinstance(first, dict):
            return {k: np.hstack([np.asarray(o[k])[:, :w] for o, w in parts]) for k in first}
        if isinstance(first, (tuple, list)):
            return [np.hstack([np.asarray(o[i])[:, :w] for o, w in parts]) for i in range(len(first))]
        return np.hstack([np.asarray(o)[:, :w] for o, w in parts])


def mapped(fn: ca.Function, n: int):
    """``fn`` mapped over ``n`` columns (``fn.map(n, "serial")``, in cached chunks beyond :data:`MAP_CHUNK`).

    Called like the map: 2-D arguments with ``n`` columns are split, others broadcast.
    """
    return _Chunked(fn, n)


def inverse_dynamics(plant: SymbolicPlant, phi, w, a, j) -> InverseDynamics:
    """Current and voltage that produce the motion ``phi, w, a, j``.

    Parameters
    ----------
    plant : SymbolicPlant
    phi, w, a, j : array_like, broadcast to shape (n,)
        Angle [rad], rate [rad/s], acceleration [rad/s^2], jerk [rad/s^3].

    Returns
    -------
    InverseDynamics
        ``i`` [A], ``di`` [A/s], ``v`` [V]; NaN where the amplifier cannot
        deliver the voltage.
    """
    phi, w, a, j = np.broadcast_arrays(*(np.atleast_1d(np.asarray(z, float)) for z in (phi, w, a, j)))
    n = phi.size
    fn = mapped(_inverse_function(plant.f_v, plant.accel, len(plant.p)), n)
    # the parameter column is broadcast by the map
    i, di, v = fn(phi.ravel()[None, :], w.ravel()[None, :], a.ravel()[None, :], j.ravel()[None, :], plant.p)
    return InverseDynamics(np.asarray(i).ravel(), np.asarray(di).ravel(), np.asarray(v).ravel())


def steady_state(plant: SymbolicPlant, w, phi=0.0) -> InverseDynamics:
    """Current and voltage that hold rate ``w`` [rad/s] at angle ``phi`` [rad] (a = j = 0)."""
    return inverse_dynamics(plant, phi, w, 0.0, 0.0)
