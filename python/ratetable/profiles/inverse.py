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

The Newton iterations for ``v`` run column by column until an iterate
repeats one of the :data:`_CYCLE` before it exactly (a fixed point, or a
cycle in the last bits: the map is deterministic, so every later iterate,
the :data:`_NEWTON_V`-th included, is then known) or :data:`_NEWTON_V` of
them have run (:func:`inverse_dynamics`): the values of the fully unrolled
function (:func:`_inverse_function`, kept as the reference; equal bit for
bit, tests/profiles/test_maps.py), with most columns done after 2-3
iterations instead of 40 (1.7x faster over 800 columns measured: the start,
the current's Newton and its rate, is now most of the cost).  Below
:data:`UNROLLED_BELOW` columns the unrolled function runs itself (one call),
and it finishes the slow tail once fewer columns than that are left (columns
near the amplifier's asymptote, which used all 40 iterations one call each).

Evaluation
----------
:func:`mapped` evaluates a function over many columns through CasADi's
function buffers (``Function.buffer``): numpy arrays in and out, no
``DM`` conversion (``np.asarray(DM)`` builds a Python list of the values,
which cost more than the evaluation itself for the model's acceleration).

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

__all__ = ["InverseDynamics", "inverse_dynamics", "inverse_current", "steady_state", "mapped"]

#: Newton iterations unrolled for the voltage.
_NEWTON_V = 40
#: Below this many columns inverse_dynamics calls the unrolled function once (the same values): the
#: iterations' calls cost ~0.3-1 ms each at load 5, the unrolled function ~16 us per column.
UNROLLED_BELOW = 128
#: Longest cycle of the Newton iterates (in their last bits) detected before all _NEWTON_V are run.
_CYCLE = 8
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


def _inverse_setup(f_v: ca.Function, accel: ca.Function, n_p: int):
    """The inverse's symbols and expressions shared by :func:`_inverse_function` and :func:`_inverse_parts`
    (the same graph, so their values agree bit for bit): ``(phi, w, a, j, p, i, acc_x, di, v_sym, res_v,
    dres_v)`` -- the current ``i`` (Newton from 0), the acceleration it gives ``acc_x``, its rate ``di``, and
    the voltage residual ``res_v(v_sym)`` with its derivative."""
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
    return phi, w, a, j, p, i, acc_x, di, v_sym, fi - di, ca.jacobian(fi, v_sym)


@functools.lru_cache(maxsize=4)
def _inverse_function(f_v: ca.Function, accel: ca.Function, n_p: int) -> ca.Function:
    phi, w, a, j, p, i, acc_x, di, v_sym, res_v, dres_v = _inverse_setup(f_v, accel, n_p)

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


@functools.lru_cache(maxsize=4)
def _inverse_parts(f_v: ca.Function, accel: ca.Function, n_p: int) -> tuple[ca.Function, ca.Function, ca.Function]:
    """:func:`_inverse_function` in three pieces, the same expressions: ``start``, one Newton ``step`` for
    ``v``, and the ``end`` (the residual check).

    * ``start(phi, w, a, j, p) -> (i, di, v0, scale, bad_i, i_out)``: the current (NaN in ``i_out`` where it
      does not reproduce ``a``), its rate and the first voltage iterate;
    * ``step(v, phi, w, i, di, p) -> v - r/r'``;
    * ``end(v, phi, w, i, di, scale, bad_i, p) -> v`` or NaN where the residual is above the tolerance.
    """
    phi, w, a, j, p, i, acc_x, di, v_sym, res_v, dres_v = _inverse_setup(f_v, accel, n_p)
    r0, d0 = ca.substitute(res_v, v_sym, ca.SX(0)), ca.substitute(dres_v, v_sym, ca.SX(0))
    scale = ca.fabs(di) + ca.fabs(r0) + 1.0
    bad_i = ca.fabs(acc_x - a) > _TOL * (ca.fabs(a) + 1.0)
    nan = ca.SX(np.nan)
    start = ca.Function("inverse_start", [phi, w, a, j, p], [i, di, -r0 / d0, scale, bad_i, ca.if_else(bad_i, nan, i)],
                        ["phi", "w", "a", "j", "p"], ["i", "di", "v0", "scale", "bad_i", "i_out"])
    # the same residual as a function of the current and its rate given as numbers
    i_in, di_in = ca.SX.sym("i_in"), ca.SX.sym("di_in")
    fi_in = f_v(ca.vertcat(phi, w, i_in), v_sym, p)[2]
    res_in, dres_in = fi_in - di_in, ca.jacobian(fi_in, v_sym)
    step = ca.Function("inverse_step", [v_sym, phi, w, i_in, di_in, p], [v_sym - res_in / dres_in],
                       ["v", "phi", "w", "i", "di", "p"], ["v_next"])
    sc_in, bad_in = ca.SX.sym("scale"), ca.SX.sym("bad_i")
    bad = ca.logic_or(ca.fabs(res_in) > _TOL * sc_in, bad_in)
    end = ca.Function("inverse_end", [v_sym, phi, w, i_in, di_in, sc_in, bad_in, p], [ca.if_else(bad, nan, v_sym)],
                      ["v", "phi", "w", "i", "di", "scale", "bad_i", "p"], ["v_out"])
    return start, step, end


#: Columns per mapped call: building ``fn.map(n)`` costs ~5 us per column (0.1 s at n = 21000, measured), so
#: longer evaluations run in chunks of this many through one cached map.
MAP_CHUNK = 1024


@functools.lru_cache(maxsize=1024)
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
        if not kwargs and len(args) == self.fn.n_in() and _bufferable(self.fn):
            return self._buffered(args, shared)
        if self.n == 0:
            return _map(self.fn, 0, shared)(*args, **kwargs)
        m = _padded_size(min(self.n, MAP_CHUNK))
        F = _map(self.fn, m, shared)
        parts = []
        for lo in range(0, self.n, m):
            hi = min(lo + m, self.n)
            out = F(*[self._split(a, lo, hi, m) for a in args],
                    **{k: self._split(a, lo, hi, m) for k, a in kwargs.items()})
            parts.append((out, hi - lo))
        first, fn = parts[0][0], self.fn
        # an output of c columns per evaluation holds c * m columns; the first c * w are the real ones
        if isinstance(first, dict):
            return {k: np.hstack([np.asarray(o[k])[:, :w * fn.size2_out(k)] for o, w in parts]) for k in first}
        if isinstance(first, (tuple, list)):
            return [np.hstack([np.asarray(o[i])[:, :w * fn.size2_out(i)] for o, w in parts])
                    for i in range(len(first))]
        return np.hstack([np.asarray(o)[:, :w * fn.size2_out(0)] for o, w in parts])

    def _buffered(self, args, shared):
        """The same maps evaluated through function buffers: numpy in and out (one array per output).

        Each mapped input and each output has one block of ``m`` columns, reused by every chunk: the chunk's
        columns are copied in (the last one repeated into the padding) and the real ones copied out.
        """
        fn, n = self.fn, self.n
        m = _padded_size(min(n, MAP_CHUNK))
        F = _map(fn, m, shared)
        nnz_in, size_in, size_out = _shapes(fn)
        outs = [np.empty((r, n * c)) for r, c in size_out]
        if n == 0:
            return outs[0] if len(outs) == 1 else tuple(outs)
        buf, ev = F.buffer()
        blocks = []  # (input, its block): the block's rows are the map's columns, C order = the map's order
        for k, a in enumerate(args):
            a = np.asarray(a, float)
            if k in shared:
                if a.size != nnz_in[k]:
                    a = np.broadcast_to(a, size_in[k])
                a = np.ascontiguousarray(np.ravel(a, order="F"))
                buf.set_arg(k, memoryview(a))
                blocks.append((a, a))
            else:
                blk = np.empty((m, a.shape[0]))
                buf.set_arg(k, memoryview(blk))
                blocks.append((a, blk))
        res = [np.empty((m * c, r)) for r, c in size_out]
        for k, r in enumerate(res):
            buf.set_res(k, memoryview(r))
        mapped_in = [(a, blk) for k, (a, blk) in enumerate(blocks) if k not in shared]
        for lo in range(0, n, m):
            hi = min(lo + m, n)
            w = hi - lo
            for a, blk in mapped_in:
                blk[:w] = a[:, lo:hi].T
                if w < m:
                    blk[w:] = a[:, hi - 1]
            ev()
            for k, (r, c) in enumerate(size_out):
                outs[k][:, lo * c:hi * c] = res[k][:w * c].T
        return outs[0] if len(outs) == 1 else tuple(outs)


@functools.lru_cache(maxsize=256)
def _shapes(fn: ca.Function):
    """Nonzeros and shapes of ``fn``'s inputs, shapes of its outputs (SWIG calls, so looked up once)."""
    return ([fn.nnz_in(k) for k in range(fn.n_in())], [fn.size_in(k) for k in range(fn.n_in())],
            [fn.size_out(k) for k in range(fn.n_out())])


@functools.lru_cache(maxsize=256)
def _bufferable(fn: ca.Function) -> bool:
    """Dense inputs and outputs: the buffers hold the nonzeros, which are then all the values."""
    return (all(fn.sparsity_in(k).is_dense() for k in range(fn.n_in()))
            and all(fn.sparsity_out(k).is_dense() for k in range(fn.n_out())))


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
        deliver the voltage.  The values of :func:`_inverse_function` (the
        Newton iterations for ``v`` stop where an iterate repeats, see the module).
    """
    phi, w, a, j = (z.ravel() for z in np.broadcast_arrays(*(np.atleast_1d(np.asarray(z, float))
                                                             for z in (phi, w, a, j))))
    n = phi.size
    if n < UNROLLED_BELOW:
        # few columns: one call of the unrolled function costs less than the calls of the iterations
        fn = mapped(_inverse_function(plant.f_v, plant.accel, len(plant.p)), n)
        i, di, v = fn(phi[None, :], w[None, :], a[None, :], j[None, :], plant.p)
        return InverseDynamics(np.asarray(i).ravel(), np.asarray(di).ravel(), np.asarray(v).ravel())
    start, step, end = _inverse_parts(plant.f_v, plant.accel, len(plant.p))
    i, di, v, scale, bad_i, i_out = (o.ravel() for o in mapped(start, n)(
        phi[None, :], w[None, :], a[None, :], j[None, :], plant.p))
    # v_k for k = 1.._NEWTON_V, column by column: a column stops when an iterate repeats one of the
    # _CYCLE before it (a fixed point, or a cycle whose iterate number _NEWTON_V is then known)
    hist = [v.copy()]
    active = np.arange(n)
    for it in range(1, _NEWTON_V + 1):
        k = active
        nxt = mapped(step, k.size)(v[k][None, :], phi[k][None, :], w[k][None, :], i[k][None, :], di[k][None, :],
                                   plant.p).ravel()  # padded to few map sizes inside
        v[k] = nxt
        hist.append(v.copy())
        done = np.isnan(nxt) & np.isnan(hist[it - 1][k])  # NaN stays NaN
        for period in range(1, min(_CYCLE, it) + 1):
            now = ~done & (nxt == hist[it - period][k])
            if now.any():
                # periodic from it - period on: v_N = v_(it - period + (N - it) mod period)
                v[k[now]] = hist[it - period + (_NEWTON_V - it) % period][k[now]]
                done |= now
        active = k[~done]
        if not active.size:
            break
        if active.size < UNROLLED_BELOW:
            # the slow tail (columns near the amplifier's asymptote converge over all the iterations): one
            # call of the unrolled function for them, not one call per iteration (its v: the same values,
            # NaN already where the residual check fails, which ``end`` below keeps)
            k = active
            fn = mapped(_inverse_function(plant.f_v, plant.accel, len(plant.p)), k.size)
            v[k] = np.asarray(fn(phi[k][None, :], w[k][None, :], a[k][None, :], j[k][None, :], plant.p)[2]).ravel()
            break
    v = mapped(end, n)(v[None, :], phi[None, :], w[None, :], i[None, :], di[None, :], scale[None, :],
                       bad_i[None, :], plant.p).ravel()
    return InverseDynamics(i_out, di, v)


def inverse_current(plant: SymbolicPlant, phi, w, a) -> np.ndarray:
    """The current [A] that gives acceleration ``a`` at ``phi, w`` (:func:`inverse_dynamics`' ``i``, without ``v``)."""
    phi, w, a = (z.ravel() for z in np.broadcast_arrays(*(np.atleast_1d(np.asarray(z, float)) for z in (phi, w, a))))
    start = _inverse_parts(plant.f_v, plant.accel, len(plant.p))[0]
    return mapped(start, phi.size)(phi[None, :], w[None, :], a[None, :], np.zeros((1, phi.size)), plant.p)[5].ravel()


def _padded_size(n: int) -> int:
    """``n`` rounded up to 16 times a power of two (at most :data:`MAP_CHUNK`, then its multiples): few map sizes.

    Every mapped evaluation pads its columns to this size (:class:`_Chunked`), so each map is built once per
    size.  Building one costs 1.5-3 ms, its evaluation 0.4-0.6 ms whether over 100 or 500 columns (the
    inverse's start, measured): evaluations of varying length (the closed forms' chunks, the Newton
    iterations' shrinking column sets) had built ~900 maps in 60 requests, and padding costs little.
    """
    if n >= MAP_CHUNK:
        return MAP_CHUNK * -(-n // MAP_CHUNK)
    m = 16
    while m < n:
        m *= 2
    return m


def steady_state(plant: SymbolicPlant, w, phi=0.0) -> InverseDynamics:
    """Current and voltage that hold rate ``w`` [rad/s] at angle ``phi`` [rad] (a = j = 0)."""
    return inverse_dynamics(plant, phi, w, 0.0, 0.0)
