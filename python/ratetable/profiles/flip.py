"""The friction flip at a zero crossing of the rate: a smoothed model to optimise, the real one to replay.

Why
---
The model's friction changes sign over ``|w| ~ w_eps`` (1e-3 rad/s for the
default table; the Stribeck term over ``w_S`` = 1e-2 rad/s): at tens of
rad/s^2 it flips in about 0.1 ms, much less than the OCP's node spacing
(``~L/R`` = 1 ms).  Its jerk ``(d accel/dw) a`` is then a pulse of over
1000 rad/s^3 which the current must cancel to keep a jerk limit of a few
hundred, and a ``v_ff`` that is linear between nodes 1 ms apart cannot.
Re-solving the OCP on grids refined to a few microseconds at the flip
worked for some profiles, but IPOPT then stalled on others (500
iterations: the sharp ``tanh`` makes the refined problem degenerate), and
every solve was several times slower.

How
---
1. The OCP is solved on its uniform grid on a *smoothed* copy of the model
   (:func:`smoothed_plant`): every low-speed friction scale (:data:`LOW_SPEED_SCALES`)
   is raised to ``w_min = FLIP_INTERVALS * (L/R) * a_top``, so that even at
   the largest acceleration ``a_top`` the smoothed flip takes
   :data:`FLIP_INTERVALS` intervals, which the grid resolves.  Its limits
   are the request's (the real current is the smoothed one plus the two
   frictions' difference; when that breaks the current limit the caller
   solves again with the limit lowered by the largest difference,
   :func:`tightened`).
2. The motion the OCP found is the motion to fly.  Where the two models'
   accelerations or jerks differ (:func:`region`), the motion is integrated
   accurately on the smoothed model with the OCP's voltage (classical RK4,
   32 steps per interval, all intervals at once in one compiled function,
   :func:`_motion`: within 4e-10 of an rtol 1e-12 CVODES run per interval,
   the method before: 0.26 s per min-jerk request at load 1.7 against
   0.02-0.05 s at load 3-5.5), sampled on nodes graded where the
   *real* friction flips (:func:`ratetable.profiles.refine.flip_density`,
   :func:`~ratetable.profiles.refine.graded_rows`: every interval at once),
   and its feed-forward is the *real* model's inverse dynamics
   (:mod:`ratetable.profiles.inverse`): the voltage that makes the real
   table follow it (:func:`compensate`).  Elsewhere the two models agree and
   the OCP's nodes and voltage are kept.

So the real table's motion is the OCP's motion, whose current,
acceleration and jerk the OCP constrained, and nothing is re-solved.  The
voltage and current of the compensated part are checked against the limits.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ratetable.profiles.errors import InfeasibleProfileError
from ratetable.profiles.inverse import inverse_current, inverse_dynamics, mapped
from ratetable.profiles.limits import Limits, angle_grid
from ratetable.profiles.refine import flip_density, floor_rows, graded_rows
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["LOW_SPEED_SCALES", "FLIP_INTERVALS", "Smoothing", "smoothed_plant", "tightened", "real_current",
           "region", "compensate"]

#: Model parameters that set the rate scale of the low-speed friction (Coulomb sign, Stribeck).
LOW_SPEED_SCALES = ("w_eps", "w_S")
#: Intervals of L/R that the smoothed flip takes at the largest acceleration.
FLIP_INTERVALS = 4.0
#: The models count as equal where their accelerations differ by less than this fraction of the
#: acceleration scale and their jerks by less than this fraction of the jerk scale.
EQUAL_FRACTION = 1e-6
#: Nodes per OCP interval in the compensated part, besides those the real flip needs.
BASE_NODES = 4
#: The real flip's jerk missed by the linear hold of v_ff, as a fraction of the jerk scale.
FLIP_JERK_FRACTION = 2e-3
#: Samples per OCP interval at which the compensated motion is first evaluated.
SAMPLES = 128


@dataclass(frozen=True)
class Smoothing:
    """The smoothed model, its floor ``w_min`` [rad/s] on the low-speed scales, and the current margin [A]."""

    plant: SymbolicPlant
    w_min: float
    di_max: float


def _a_top(plant: SymbolicPlant, limits: Limits) -> float:
    """The largest acceleration a profile may have [rad/s^2]: ``a_max``, else the current-limited one at rest."""
    if math.isfinite(limits.a_max):
        return limits.a_max
    ph = angle_grid(256)
    x = np.vstack([ph, np.zeros(ph.size), np.full(ph.size, limits.i_max)])
    return float(np.max(np.abs(np.asarray(mapped(plant.accel, ph.size)(x, plant.p)))))


#: smoothed_plant results by (model, parameter values, limits): a few 1e5-point evaluations each.
_CACHE: dict[tuple, Smoothing | None] = {}


def smoothed_plant(plant: SymbolicPlant, limits: Limits) -> Smoothing | None:
    """The model the OCP is solved on near zero rate, or None when the model has no low-speed scale."""
    key = (id(plant.model), plant.p.tobytes(), tuple(limits.values()))
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = _smoothed_plant(plant, limits)
    return _CACHE[key]


def _smoothed_plant(plant: SymbolicPlant, limits: Limits) -> Smoothing | None:
    names = [n for n in LOW_SPEED_SCALES if n in plant.p_names]
    if not names:
        return None
    tau_e = plant.param("L") / plant.param("R")
    w_min = FLIP_INTERVALS * tau_e * _a_top(plant, limits)
    # two significant digits: one smoothed model (one cached problem) per limit set
    w_min = float(f"{w_min:.2g}")
    over = {n: max(plant.param(n), w_min) for n in names}
    if all(over[n] == plant.param(n) for n in names):
        return None
    smooth = plant.with_params(over)
    # the current the frictions differ by, over rates and angles (the model is affine in the current)
    ph = angle_grid(16)
    wp = np.geomspace(1e-6, 10 * w_min, 2000)  # both scales resolved: the real flip's and the smoothed one's
    ws = np.r_[-wp[::-1], 0.0, wp]
    W, PH = np.meshgrid(ws, ph, indexing="ij")
    n = W.size
    x = np.vstack([PH.ravel(), W.ravel(), np.zeros(n)])
    d_a = np.asarray(mapped(plant.accel, n)(x, plant.p)) - np.asarray(mapped(smooth.accel, n)(x, smooth.p))
    x[2] = 1.0
    da_di = np.asarray(mapped(plant.accel, n)(x, plant.p)).ravel() - np.asarray(mapped(plant.accel, n)(
        np.vstack([PH.ravel(), W.ravel(), np.zeros(n)]), plant.p)).ravel()
    di_max = float(np.max(np.abs(d_a.ravel() / da_di)))
    return Smoothing(smooth, w_min, di_max)


def real_current(plant: SymbolicPlant, x, a) -> np.ndarray:
    """The real model's current [A] that gives acceleration ``a`` at the angles and rates of ``x`` (3, n)."""
    return inverse_current(plant, x[0], x[1], a)


def tightened(limits: Limits, smoothing: Smoothing) -> Limits:
    """``limits`` for the smoothed OCP: the current limit less the frictions' current difference."""
    return Limits(limits.v_max, limits.i_max - smoothing.di_max, limits.a_max, limits.j_max, limits.w_max)


def _scales(limits: Limits, a, j):
    a_s = limits.a_max if math.isfinite(limits.a_max) else max(float(np.max(np.abs(a))), 1e-9)
    j_s = limits.j_max if math.isfinite(limits.j_max) else max(float(np.max(np.abs(j))), 1e-9)
    return a_s, j_s


def region(plant: SymbolicPlant, smooth: SymbolicPlant, limits: Limits, x, v) -> np.ndarray:
    """Intervals (bool, (N,)) where the two models differ at either end or a neighbour's (states ``x`` (3, N+1))."""
    return _region(plant, smooth, limits, x, v)[0]


def _region(plant: SymbolicPlant, smooth: SymbolicPlant, limits: Limits, x, v):
    """:func:`region`, and the smoothed model's acceleration and jerk at the nodes it evaluated."""
    n = x.shape[1]
    P, S = plant.p, smooth.p  # shared by every column
    a_r = np.asarray(mapped(plant.accel, n)(x, P)).ravel()
    a_s = np.asarray(mapped(smooth.accel, n)(x, S)).ravel()
    j_r = np.asarray(mapped(plant.jerk, n)(x, v[None, :], P)).ravel()
    j_s = np.asarray(mapped(smooth.jerk, n)(x, v[None, :], S)).ravel()
    sa, sj = _scales(limits, a_s, j_s)
    node = (np.abs(a_r - a_s) > EQUAL_FRACTION * sa) | (np.abs(j_r - j_s) > EQUAL_FRACTION * sj)
    iv = node[:-1] | node[1:]
    out = iv.copy()
    out[1:] |= iv[:-1]
    out[:-1] |= iv[1:]
    return out, a_s, j_s


#: Samples per RK4 step of the compensated motion: the samples between step ends are the cubic Hermite
#: through the ends' states and derivatives.  Measured against an rtol 1e-12 CVODES run (the bench's
#: motions, relative to each state's scale): 1 sample per step 3e-11, 2: 4.5e-11, 4: 4e-10, 8: 7e-9.
SAMPLES_PER_STEP = 4
#: RK4 steps per call of the block function (:func:`_block_function`).
BLOCK = 16


@functools.lru_cache(maxsize=8)
def _block_function(f_v: ca.Function, n_p: int) -> ca.Function:
    """:data:`BLOCK` classical RK4 steps of ``h / steps`` under the linear voltage, from normalised time ``s0``.

    ``(x0, v0, v1, h, s0, p) -> (x_end, X, F)``: ``X`` (3, BLOCK) the states at the steps' ends, ``F``
    (3, BLOCK) the derivatives at their starts (each step's first stage); ``steps = SAMPLES /
    SAMPLES_PER_STEP`` per interval.
    """
    x0 = ca.SX.sym("x0", 3)
    v0, v1, h, s0 = (ca.SX.sym(n) for n in ("v0", "v1", "h", "s0"))
    p = ca.SX.sym("p", n_p)
    ds = SAMPLES_PER_STEP / SAMPLES
    hs = h * ds

    def f(xx, s):
        return f_v(xx, v0 + (v1 - v0) * s, p)

    x, xs, fs = x0, [], []
    for m in range(BLOCK):
        s = s0 + m * ds
        # k1 = f(x, s); k2 = f(x + hs/2 k1, s + ds/2); k3 = f(x + hs/2 k2, s + ds/2); k4 = f(x + hs k3, s + ds)
        k1 = f(x, s)
        k2 = f(x + 0.5 * hs * k1, s + 0.5 * ds)
        k3 = f(x + 0.5 * hs * k2, s + 0.5 * ds)
        k4 = f(x + hs * k3, s + ds)
        x = x + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        xs.append(x)
        fs.append(k1)
    return ca.Function("rk4_block", [x0, v0, v1, h, s0, p], [x, ca.horzcat(*xs), ca.horzcat(*fs)],
                       ["x0", "v0", "v1", "h", "s0", "p"], ["x_end", "X", "F"], {"cse": True})


def _motion(smooth: SymbolicPlant, t, x, v, idx):
    """The smoothed model's motion over the intervals ``idx`` under the OCP's linear ``v``.

    Each interval is integrated from its start node by ``SAMPLES / SAMPLES_PER_STEP`` classical RK4
    steps (all intervals at once, :data:`BLOCK` steps per call of one compiled function), and
    sampled at :data:`SAMPLES` + 1 points (the cubic Hermite through the steps' ends between them);
    the difference of its end from the next node (the OCP's own step error) is spread linearly over
    the interval.  Returns the sample times (n, SAMPLES+1), states (3, n, SAMPLES+1) and their time
    derivatives (same shape: the model's at the steps' ends, the Hermite's between, plus the slope of
    the spread correction).

    The states differ from one CVODES run per interval at rtol 1e-12 (the method before: ~1.4 ms per
    interval, ~100 steps each, mostly the integrator's per-step overhead) by at most 4e-10 of their
    scale on the bench's motions; the spread correction is 1e-8 to 2e-4 of it
    (tests/profiles/test_flip.py).
    """
    n = idx.size
    h = t[idx + 1] - t[idx]
    steps = SAMPLES // SAMPLES_PER_STEP
    blk = _block_function(smooth.f_v, len(smooth.p))
    Xk = np.empty((3, n, steps + 1))
    Fk = np.empty((3, n, steps + 1))
    Xk[:, :, 0] = xb = x[:, idx]
    F = mapped(blk, n)
    for b in range(steps // BLOCK):
        xb, Xb, Fb = F(xb, v[None, idx], v[None, idx + 1], h[None, :], b * BLOCK / steps, smooth.p)
        lo = b * BLOCK
        Xk[:, :, lo + 1:lo + BLOCK + 1] = Xb.reshape(3, n, BLOCK)
        Fk[:, :, lo:lo + BLOCK] = Fb.reshape(3, n, BLOCK)
    Fk[:, :, -1] = mapped(smooth.f_v, n)(xb, v[None, idx + 1], smooth.p)
    # the samples: Hermite cubic on each step (exactly the step's end values at th = 0)
    th = np.arange(SAMPLES_PER_STEP) / SAMPLES_PER_STEP
    hs = (h / steps)[None, :, None, None]
    x0, x1 = Xk[:, :, :-1, None], Xk[:, :, 1:, None]
    f0, f1 = hs * Fk[:, :, :-1, None], hs * Fk[:, :, 1:, None]
    X = np.empty((3, n, SAMPLES + 1))
    D = np.empty((3, n, SAMPLES + 1))
    X[:, :, :-1] = ((2 * th**3 - 3 * th**2 + 1) * x0 + (th**3 - 2 * th**2 + th) * f0 + (-2 * th**3 + 3 * th**2) * x1
                    + (th**3 - th**2) * f1).reshape(3, n, SAMPLES)
    D[:, :, :-1] = (((6 * th**2 - 6 * th) * x0 + (3 * th**2 - 4 * th + 1) * f0 + (-6 * th**2 + 6 * th) * x1
                     + (3 * th**2 - 2 * th) * f1) / hs).reshape(3, n, SAMPLES)
    X[:, :, -1], D[:, :, -1] = Xk[:, :, -1], Fk[:, :, -1]
    sgrid = np.linspace(0.0, 1.0, SAMPLES + 1)
    err = x[:, idx + 1] - X[:, :, -1]
    X += err[:, :, None] * sgrid[None, None, :]
    D += (err / h[None, :])[:, :, None]
    ts = t[idx, None] + h[:, None] * sgrid[None, :]
    return ts, X, D


def _hermite(tq, t0, t1, x0, x1, d0, d1):
    """Cubic Hermite between two samples (value and slope at each), at times ``tq``."""
    h = t1 - t0
    s = (tq - t0) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * x0 + h10 * h * d0 + h01 * x1 + h11 * h * d1


def _eval(fn: ca.Function, *args):
    """``fn`` over the columns of ``args`` (2-D, same column count; 1-D and scalars broadcast) as (rows, n)."""
    n = max(np.shape(a)[-1] for a in args if np.ndim(a) == 2)
    return np.asarray(mapped(fn, n)(*args))  # padded to few map sizes inside


def compensate(plant: SymbolicPlant, smoothing: Smoothing, limits: Limits, t, x, v, what: str):
    """Nodes and feed-forward that make the real ``plant`` follow the smoothed OCP's motion (see module).

    Parameters
    ----------
    t : (N+1,) node times [s]; x : (3, N+1) OCP states on the smoothed model; v : (N+1,) node voltages [V].

    Returns
    -------
    (t, phi, w, a, v_ff, peaks) : the new node arrays and the compensated part's peak current and
    voltage (``{'current': ..., 'voltage': ...}``, 0 when nothing was compensated).

    Raises
    ------
    InfeasibleProfileError
        When the real table's voltage along the compensated part exceeds the voltage limit.  Its
        current there is reported (``peaks``), not checked: at the nodes it is the smoothed one plus
        the frictions' difference (the caller's check, :func:`real_current`), between them it differs
        from the limit by the OCP's discretisation, as anywhere else.
    """
    smooth = smoothing.plant
    t, v = np.asarray(t, float), np.asarray(v, float)
    x = np.asarray(x, float)
    # the smoothed model's acceleration and jerk at the nodes: the region test's own evaluations
    mask, a_nodes, j_nodes = _region(plant, smooth, limits, x, v)
    peaks = {"current": 0.0, "voltage": 0.0}
    if not mask.any():
        return t, x[0], x[1], a_nodes, v, peaks
    a_sc, j_sc = _scales(limits, a_nodes, j_nodes)
    eps = FLIP_JERK_FRACTION * j_sc
    idx = np.flatnonzero(mask)
    ts, xs, dxs = _motion(smooth, t, x, v, idx)
    n_r, n_s = ts.shape
    # the acceleration along the motion: the slope of its rate
    rho = flip_density(plant, xs[0].ravel(), xs[1].ravel(), dxs[1].ravel(), eps).reshape(n_r, n_s)
    # new nodes of every compensated interval at once (graded_times row by row, the same times)
    rows, tn = graded_rows(ts, rho, BASE_NODES / (t[idx + 1] - t[idx]))
    inner = np.ones(tn.size, bool)
    ends = np.flatnonzero(np.diff(rows, prepend=-1, append=n_r))
    inner[ends[:-1]] = inner[ends[1:] - 1] = False
    rows, tn = rows[inner], tn[inner]
    # the samples around each new node, and the Hermite cubic through them
    j = floor_rows(ts, rows, tn)
    x_new = _hermite(tn, ts[rows, j], ts[rows, j + 1], xs[:, rows, j], xs[:, rows, j + 1], dxs[:, rows, j],
                     dxs[:, rows, j + 1])
    k = idx[rows]
    v_new = v[k] + (v[k + 1] - v[k]) * (tn - t[k]) / (t[k + 1] - t[k])
    # the nodes in time order: node k, then the new nodes of interval k
    order = np.argsort(np.r_[np.arange(t.size, dtype=float), k + 0.5], kind="stable")
    tt = np.r_[t, tn][order]
    xx = np.hstack([x, x_new])[:, order]
    v_ocp = np.r_[v, v_new][order]
    aa = _eval(smooth.accel, xx, smooth.p).ravel()
    jj = _eval(smooth.jerk, xx, v_ocp[None, :], smooth.p).ravel()
    # the real model's inverse on the compensated intervals (ends included); the OCP's voltage elsewhere
    k_of = np.clip(np.searchsorted(t, tt, side="right") - 1, 0, t.size - 2)
    inside = mask[k_of] | np.isin(tt, t[1:][mask])
    inv = inverse_dynamics(plant, xx[0, inside], xx[1, inside], aa[inside], jj[inside])
    if not np.all(inv.ok):
        k = int(np.flatnonzero(~inv.ok)[0])
        raise InfeasibleProfileError(f"{what}: compensating the friction flip needs more voltage than the "
                                     f"amplifier can give at t = {tt[inside][k]:.6g} s (binding: voltage)", ["voltage"])
    vv = v_ocp.copy()
    vv[inside] = inv.v
    peaks = {"current": float(np.max(np.abs(inv.i))), "voltage": float(np.max(np.abs(inv.v)))}
    if peaks["voltage"] > limits.v_max * (1 + 1e-6):
        raise InfeasibleProfileError(
            f"{what}: compensating the friction flip at zero rate needs {peaks['voltage']:.6g} V against the "
            f"{limits.describe('voltage')} (binding: voltage)", ["voltage"])
    return tt, xx[0], xx[1], aa, vv, peaks
