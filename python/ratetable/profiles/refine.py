"""Node grids that resolve the friction flip at a zero crossing of the rate.

Between nodes a profile's ``v_ff`` is linear, so the motor current (and with
it the acceleration and the jerk) can follow only what that hold can shape.
The model's friction changes sign over ``|w| ~ w_eps`` (1e-3 rad/s for the
default table): at an acceleration ``a`` it flips in ``~ w_eps/|a|``, about
0.05-0.2 ms at tens of rad/s^2, much less than a uniform node spacing of
``~L/R``.  The friction's jerk ``f = (d accel/dw) a`` is then a pulse of
peak ``~ T_S a / (J w_eps)`` (over 1000 rad/s^3 at 20 rad/s^2) which the
current must cancel to keep the jerk limit, and nodes a pulse-width apart
cannot.

Density
-------
A hold of spacing ``h`` misses a smooth signal ``f`` by about
``h^2 |f''| / 8``; near the flip ``f'' ~ (d^3 accel/dw^3) a^3``.  The node
density that keeps that below ``eps`` [rad/s^3] is

    ``rho(t) = sqrt(|d^3 accel/dw^3| |a|^3 / (8 eps))``   [nodes/s],

differentiated from the model (nothing here knows the friction law).
:func:`graded_times` places nodes with density ``max(rho, rho_base)``;
:func:`graded_rows` does it for many intervals at once (numpy over all rows,
the same node times bit for bit: the compensation grades a hundred or more
intervals per profile).  Used
where a motion is prescribed and its ``v_ff`` is the model's inverse: the
sine's body and the compensated part of an OCP's motion
(:mod:`ratetable.profiles.flip`).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from ratetable.profiles.inverse import mapped
from ratetable.profiles.limits import Limits
from ratetable.profiles.profile import hermite
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["flip_density", "jerk_tolerance", "graded_times", "graded_rows", "floor_rows", "resolution", "sample_motion",
           "SAMPLES", "REFINE_JERK_FRACTION"]

#: Target of the missed jerk, as a fraction of a finite jerk limit.
REFINE_JERK_FRACTION = 0.01
#: Target of the acceleration missed over one base interval, as a fraction of a finite acceleration limit
#: (used when there is no jerk limit).
REFINE_ACCEL_FRACTION = 1e-4
#: Samples per interval at which the density is evaluated.
SAMPLES = 16


@functools.lru_cache(maxsize=8)
def _curvature_function(accel: ca.Function, n_p: int) -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", n_p)
    a = accel(x, p)
    d3 = ca.jacobian(ca.jacobian(ca.jacobian(a, x[1]), x[1]), x[1])
    return ca.Function("d3a_dw3", [x, p], [d3])


def jerk_tolerance(limits: Limits, h_base: float) -> float | None:
    """The jerk [rad/s^3] a grid may miss: 1 % of ``j_max``; else 1e-4 ``a_max`` per base interval; else None."""
    if math.isfinite(limits.j_max):
        return REFINE_JERK_FRACTION * limits.j_max
    if math.isfinite(limits.a_max):
        return REFINE_ACCEL_FRACTION * limits.a_max / h_base
    return None


def sample_motion(t, phi, w, a, n: int = SAMPLES):
    """The nodes' motion at ``n`` points per interval: ``w`` by the profile's Hermite, ``phi`` and ``a`` linearly."""
    t, phi, w, a = (np.asarray(z, float) for z in (t, phi, w, a))
    s = np.linspace(0.0, 1.0, n, endpoint=False)
    t0, t1 = t[:-1, None], t[1:, None]
    tq = t0 + (t1 - t0) * s
    wq = hermite(tq, t0, t1, w[:-1, None], w[1:, None], a[:-1, None], a[1:, None])
    aq = a[:-1, None] + (a[1:, None] - a[:-1, None]) * s
    pq = phi[:-1, None] + (phi[1:, None] - phi[:-1, None]) * s
    return (np.r_[tq.ravel(), t[-1]], np.r_[pq.ravel(), phi[-1]], np.r_[wq.ravel(), w[-1]], np.r_[aq.ravel(), a[-1]])


def flip_density(plant: SymbolicPlant, phi, w, a, eps: float) -> np.ndarray:
    """Node density [1/s] that resolves the friction flip to ``eps`` [rad/s^3] at the samples (see module)."""
    phi, w, a = np.broadcast_arrays(*(np.atleast_1d(np.asarray(z, float)) for z in (phi, w, a)))
    fn = mapped(_curvature_function(plant.accel, len(plant.p)), phi.size)
    # accel's w-derivatives do not depend on the current (the model is affine in it): i = 0 will do
    x = np.vstack([phi.ravel(), w.ravel(), np.zeros(phi.size)])
    d3 = np.abs(np.asarray(fn(x, plant.p)).ravel())
    return np.sqrt(d3 * np.abs(a.ravel()) ** 3 / (8.0 * eps))


def resolution(t_nodes, t_samples, rho) -> float:
    """Largest ``h_k rho(t)`` over the samples (``<= 1``: the grid resolves the density)."""
    t_nodes = np.asarray(t_nodes, float)
    k = np.clip(np.searchsorted(t_nodes, t_samples, side="right") - 1, 0, t_nodes.size - 2)
    return float(np.max(np.diff(t_nodes)[k] * rho))


def _equidistribute(ts, d, N: int) -> np.ndarray:
    cum = np.r_[0.0, np.cumsum(0.5 * (d[1:] + d[:-1]) * np.diff(ts))]
    cum *= N / cum[-1]
    tn = np.interp(np.arange(N + 1), cum, ts)
    tn[0], tn[-1] = ts[0], ts[-1]
    return tn


def _widened(ts, rho, widen: float) -> np.ndarray:
    if widen <= 0:
        return rho
    lo = np.searchsorted(ts, ts - widen, side="left")
    hi = np.searchsorted(ts, ts + widen, side="right")
    return np.array([rho[i:j].max() for i, j in zip(lo, hi)])


def _count(ts, d) -> float:
    return float(np.sum(0.5 * (d[1:] + d[:-1]) * np.diff(ts)))


def graded_times(t_samples, rho, rho_base: float, widen: float = 0.0) -> np.ndarray:
    """Node times on ``[t_0, t_end]`` with density ``max(rho, rho_base)`` [1/s] (as many as that needs)."""
    ts = np.asarray(t_samples, float)
    d = np.maximum(_widened(ts, np.asarray(rho, float), widen), rho_base)
    return _equidistribute(ts, d, max(1, math.ceil(_count(ts, d) - 1e-9)))


def graded_rows(t_samples, rho, rho_base) -> tuple[np.ndarray, np.ndarray]:
    """:func:`graded_times` of every row at once (``widen = 0``): the same node times, bit for bit.

    Parameters
    ----------
    t_samples, rho : (R, S) sample times [s] (increasing along each row) and densities [1/s].
    rho_base : (R,) base density per row [1/s].

    Returns
    -------
    (rows, times) : (M,) the row of each node and its time; each row's nodes in increasing order, ends
    included (the rows in order).
    """
    ts = np.asarray(t_samples, float)
    d = np.maximum(np.asarray(rho, float), np.asarray(rho_base, float)[:, None])
    inc = 0.5 * (d[:, 1:] + d[:, :-1]) * np.diff(ts, axis=1)
    # the count as _count's np.sum (pairwise), the cumulative as _equidistribute's np.cumsum (sequential)
    N = np.maximum(1, np.ceil(np.sum(inc, axis=1) - 1e-9).astype(int))
    cum = np.concatenate([np.zeros((ts.shape[0], 1)), np.cumsum(inc, axis=1)], axis=1)
    cum *= (N / cum[:, -1])[:, None]
    rows = np.repeat(np.arange(ts.shape[0]), N + 1)
    first = np.r_[0, np.cumsum(N + 1)[:-1]]
    m = (np.arange(rows.size) - first[rows]).astype(float)
    # np.interp(m, cum[r], ts[r]): j with cum[j] <= m < cum[j+1], the slope form of numpy's interp
    j = floor_rows(cum, rows, m)
    x0, x1 = cum[rows, j], cum[rows, j + 1]
    f0, f1 = ts[rows, j], ts[rows, j + 1]
    slope = (f1 - f0) / (x1 - x0)
    tn = np.where(x0 == m, f0, slope * (m - x0) + f0)
    tn[first] = ts[:, 0]
    tn[first + N] = ts[:, -1]
    return rows, tn


def floor_rows(table, rows, q) -> np.ndarray:
    """``clip(searchsorted(table[r], q, side="right") - 1, 0, S - 2)`` for each query ``q`` and its row ``r``.

    ``table`` (R, S) increasing along each row; a binary search of all queries at once.
    """
    lo, hi = np.zeros(rows.size, int), np.full(rows.size, table.shape[1] - 1)
    while np.any(hi - lo > 1):  # table[lo] <= q (or lo = 0), and q < table[hi] or hi the last sample
        mid = (lo + hi) // 2
        le = table[rows, mid] <= q
        lo, hi = np.where(le, mid, lo), np.where(le, hi, mid)
    return lo
