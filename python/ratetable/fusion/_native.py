"""The compiled fusion kernels (data/fusion_kernel.c): built with gcc at first use, bound with ctypes.

Why C: the ML solve is a short sequential search per sample (screen ~10-250
points, ~16 Newton/crossing steps over 2-6 tables) and the posterior mean a
screen plus a 33-1025-point quadrature.  numpy spends most of its time on
per-call overhead and temporaries for such short, data-dependent work
(ML batch ~2e5 samples/s, streaming ~150 us per sample in plain Python; PM
~500 us); the same algorithms in C run in one or a few microseconds.

:class:`Kernel` holds one block's tables in the kernel's layout and calls
``rt_ml_solve`` / ``rt_pm_solve`` for a batch or for one sample (with
preallocated ctypes buffers: the streaming path pays one ctypes call).

The library is built and cached by :mod:`ratetable._native`, like the
plant's RK4 helper: ``<cache>/native/<hash>/librt_fusion.so``, keyed by the
SHA-256 of the source and the flags, written atomically.
"""

from __future__ import annotations

import ctypes
import functools
from importlib import resources

import numpy as np

from ratetable._native import build_shared_library
from ratetable.errors import FusionError

__all__ = ["RtTab", "RtOpts", "curvature_bounds", "RtPmOpts", "Kernel", "load_kernel", "gate_fast", "MAX_SENSORS", "MAX_GRID", "MAX_FINE"]

#: Capacities of the kernel (must match fusion_kernel.c).
MAX_SENSORS = 32
MAX_GRID = 4097
MAX_FINE = 4097
_CFLAGS = ("-O3", "-march=native", "-shared", "-fPIC", "-std=c99")


class RtTab(ctypes.Structure):
    """ctypes mirror of ``rt_tab``."""

    _fields_ = [("x0", ctypes.c_double), ("inv_d", ctypes.c_double), ("delta", ctypes.c_double),
                ("kmax", ctypes.c_int64), ("l", ctypes.c_void_p), ("d1", ctypes.c_void_p), ("d2", ctypes.c_void_p),
                ("st", ctypes.c_void_p), ("nb", ctypes.c_int64), ("ldd", ctypes.c_void_p),
                ("gmax", ctypes.c_double)]


class RtOpts(ctypes.Structure):
    """ctypes mirror of ``rt_opts`` (ML)."""

    _fields_ = [("flat_tol", ctypes.c_double), ("grid_spacing", ctypes.c_double), ("tie_margin", ctypes.c_double),
                ("half_chi2", ctypes.c_double), ("screen_slack", ctypes.c_double), ("max_grid", ctypes.c_int64),
                ("newton_steps", ctypes.c_int64), ("crossing_steps", ctypes.c_int64),
                ("flat_steps", ctypes.c_int64), ("interval", ctypes.c_int64), ("screen", ctypes.c_int64)]


#: Nodes per block of the curvature bound tables (must match BLK_SHIFT in fusion_kernel.c).
_BLK = 16
def curvature_bounds(table) -> tuple[np.ndarray, np.ndarray]:
    """The tables of ML's ``screen="bounds"``: ``(st, nodes)``.

    ``st``: sparse table of the maxima of ``table.d2`` over blocks of ``_BLK`` nodes;
    ``nodes``: ``l, d1, d2, 0`` interleaved, shape (K, 4) (one cache line per lookup).

    Row ``lev`` holds, at block ``j``, the maximum over blocks ``j .. j + 2**lev - 1`` (clipped at the
    end), so the maximum over any block range is the larger of two entries.  Built once per table
    (kept on the table: tables are shared between blocks).
    """
    hit = getattr(table, "_curvature_bounds", None)
    if hit is not None:
        return hit
    d2 = table.d2
    nb = -(-d2.size // _BLK)
    pad = np.full(nb * _BLK, -np.inf)
    pad[:d2.size] = d2
    rows = [pad.reshape(nb, _BLK).max(axis=1)]
    span = 1
    while 2 * span <= nb:
        prev = rows[-1]
        nxt = prev.copy()
        nxt[:nb - span] = np.maximum(prev[:nb - span], prev[span:])
        rows.append(nxt)
        span *= 2
    st = np.ascontiguousarray(np.stack(rows))
    nodes = np.zeros((d2.size, 4))
    nodes[:, 0], nodes[:, 1], nodes[:, 2] = table.l, table.d1, d2
    for a in (st, nodes):
        a.setflags(write=False)
    object.__setattr__(table, "_curvature_bounds", (st, nodes))  # a frozen dataclass: a cache, not a field
    return st, nodes


class RtPmOpts(ctypes.Structure):
    """ctypes mirror of ``rt_pm_opts`` (posterior mean)."""

    _fields_ = [("grid_spacing", ctypes.c_double), ("fine_spacing", ctypes.c_double), ("mass_drop", ctypes.c_double),
                ("max_grid", ctypes.c_int64), ("max_fine", ctypes.c_int64)]


@functools.lru_cache(maxsize=1)
def load_kernel() -> ctypes.CDLL:
    """The compiled kernels (built on first use), with argument types declared."""
    src = resources.files("ratetable").joinpath("data", "fusion_kernel.c").read_bytes()
    so = build_shared_library(src, "fusion_kernel.c", "librt_fusion.so", _CFLAGS, ("-lm",),
                              what="the fusion kernels", error=FusionError,
                              hint="; or build the estimator with backend='numpy'")
    lib = ctypes.CDLL(str(so))
    p = ctypes.c_void_p
    for fn in (lib.rt_ml_solve, lib.rt_pm_solve, lib.rt_ml_certified):
        fn.argtypes = [ctypes.c_int64, ctypes.c_int, p, p, p, p, p, p, p, p, p, p]
        fn.restype = ctypes.c_int
    lib.rt_ml_fuse_valid.argtypes = [ctypes.c_int64, ctypes.c_int] + [p] * 14
    lib.rt_ml_fuse_valid.restype = ctypes.c_int
    lib.rt_gate_fast.argtypes = [ctypes.c_int64, ctypes.c_int, p, p, p, p, p, p, p, p, p]
    lib.rt_gate_fast.restype = ctypes.c_int
    lib._so_path = str(so)
    return lib


@functools.lru_cache(maxsize=1)
def _one_gated():
    """``rt_one_gated`` through a :class:`ctypes.PyDLL` handle of the same library: a call of a few
    microseconds need not release and retake the GIL (a CDLL call does)."""
    fn = ctypes.PyDLL(load_kernel()._so_path).rt_one_gated
    fn.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 9
    fn.restype = ctypes.c_int
    return fn


def gate_fast(y, s, valid, a, b, mag):
    """C version of :func:`ratetable.fusion.gating.gate_batch`'s fast path.

    Returns ``(ok, lo, hi)``: rows where all valid readings share a point,
    and their search bracket (NaN elsewhere).
    """
    lib = load_kernel()
    m, n = y.shape
    y = np.ascontiguousarray(y, dtype=float)
    s = np.ascontiguousarray(s, dtype=float)
    v = np.ascontiguousarray(valid, dtype=np.int8)
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    mg = np.ascontiguousarray(mag, dtype=np.int8)
    ok = np.empty(m, np.int8)
    lo, hi = np.empty(m), np.empty(m)
    lib.rt_gate_fast(m, n, y.ctypes.data, s.ctypes.data, v.ctypes.data, a.ctypes.data, b.ctypes.data,
                     mg.ctypes.data, ok.ctypes.data, lo.ctypes.data, hi.ctypes.data)
    return ok.view(bool), lo, hi


class Kernel:
    """One block's tables in the kernel layout, and the calls.

    Parameters
    ----------
    block : FusionBlock
        Supplies ``tables``, ``_mag``, ``features`` and ``n``.
    entry : {"rt_ml_solve", "rt_pm_solve"}
    opts : ctypes.Structure
        ``RtOpts`` or ``RtPmOpts``.
    n_out : int
        Outputs per sample (4 for ML: w, lo, hi, loglik; 5 for PM: + sd).
    bounds : bool
        Build the tables' curvature bounds (:func:`curvature_bounds`, for ML's ``screen="bounds"``).
    """

    def __init__(self, block, entry: str, opts, n_out: int, bounds: bool = False) -> None:
        if block.n > MAX_SENSORS:
            raise FusionError(f"backend 'c' handles at most {MAX_SENSORS} sensors, got {block.n}; "
                              f"use backend='numpy'")
        lib = load_kernel()
        self._fn = getattr(lib, entry)
        n = self.n = block.n
        self.n_out = n_out
        tabs = (RtTab * n)()
        self._bounds = [curvature_bounds(t) for t in block.tables] if bounds else None
        for i, t in enumerate(block.tables):
            st, nodes = self._bounds[i] if bounds else (None, None)
            tabs[i] = RtTab(t.x0, t.inv_delta, t.delta, t.l.size - 1, t.l.ctypes.data, t.d1.ctypes.data,
                            t.d2.ctypes.data, None if st is None else st.ctypes.data,
                            0 if st is None else st.shape[1], None if nodes is None else nodes.ctypes.data,
                            float(t.d2.max()))
        self._tables = block.tables  # the node arrays must outlive the struct array
        self._tabs = tabs
        self._mag = np.ascontiguousarray(block._mag, dtype=np.int8)
        self._feat = np.ascontiguousarray(block.features, dtype=float)
        self._opts = opts
        vp = lambda a: ctypes.c_void_p(ctypes.addressof(a))  # noqa: E731
        self._head = (vp(tabs), ctypes.c_void_p(self._mag.ctypes.data), ctypes.c_void_p(self._feat.ctypes.data),
                      vp(opts))
        # one-sample buffers (ctypes arrays: list slice assignment is the cheap copy)
        self._y, self._s = (ctypes.c_double * n)(), (ctypes.c_double * n)()
        self._u = (ctypes.c_int8 * n)()
        self._b, self._o = (ctypes.c_double * 2)(), (ctypes.c_double * n_out)()
        self._one = (vp(self._y), vp(self._s), vp(self._u), vp(self._b),
                     ctypes.c_void_p(ctypes.addressof(self._b) + 8), vp(self._o))
        # the gated one-sample call (rt_one_gated): the gate's table bounds a, b and the buffers
        self._ga, self._gb = (ctypes.c_double * n)(*block._a_l), (ctypes.c_double * n)(*block._b_l)
        self._gated = (_one_gated(), {"rt_ml_solve": 0, "rt_pm_solve": 1}[entry], n, *self._head,
                       vp(self._ga), vp(self._gb), vp(self._y), vp(self._s), vp(self._o))

    def batch(self, y, s, used, lo, hi) -> np.ndarray:
        """Outputs, shape (n_out, N)."""
        m = y.shape[0]
        y = np.ascontiguousarray(y, dtype=float)
        s = np.ascontiguousarray(s, dtype=float)
        u = np.ascontiguousarray(used, dtype=np.int8)
        lo = np.ascontiguousarray(lo, dtype=float)
        hi = np.ascontiguousarray(hi, dtype=float)
        out = np.empty((self.n_out, m))
        self._fn(m, self.n, *self._head, y.ctypes.data, s.ctypes.data, u.ctypes.data, lo.ctypes.data,
                 hi.ctypes.data, out.ctypes.data)
        return out

    def fuse_valid(self, y, s, out, resid) -> np.ndarray:
        """ML rows whose readings are all valid: gate fast path, solve and residuals in one call
        (``rt_ml_fuse_valid``).  ``s``: the scales, or None (all 1).  Fills ``out`` (four arrays of N:
        w, lo, hi, loglik) and ``resid`` (N, n), all C-contiguous float, where the readings share a point;
        returns that mask (the other rows need the full gate)."""
        m = y.shape[0]
        y = np.ascontiguousarray(y, dtype=float)
        s = None if s is None else np.ascontiguousarray(s, dtype=float)
        for a in (*out, resid):
            if not (a.flags.c_contiguous and a.dtype == float and a.shape[0] == m):
                raise FusionError("fuse_valid needs C-contiguous float outputs of the chunk's length")
        ok = np.empty(m, np.int8)
        load_kernel().rt_ml_fuse_valid(m, self.n, *self._head, ctypes.c_void_p(ctypes.addressof(self._ga)),
                                       ctypes.c_void_p(ctypes.addressof(self._gb)), y.ctypes.data,
                                       None if s is None else s.ctypes.data, ok.ctypes.data,
                                       *(a.ctypes.data for a in out), resid.ctypes.data)
        return ok.view(bool)

    def certified(self, y, s, used, lo, hi) -> np.ndarray:
        """ML with ``screen="bounds"``: which samples the bounds solve (1.0), which fall back to the grid
        screen (0.0); NaN: no data."""
        m = y.shape[0]
        out = np.empty(m)
        args = [np.ascontiguousarray(a, dtype=t) for a, t in ((y, float), (s, float), (used, np.int8), (lo, float),
                                                               (hi, float))]
        load_kernel().rt_ml_certified(m, self.n, *self._head, *(a.ctypes.data for a in args), out.ctypes.data)
        return out

    def one_gated(self, y, s) -> tuple | None:
        """One sample whose readings (list of n floats, scales ``s``) are all valid: the fast gate and the
        solve in one call; the outputs, or None when the fast gate does not hold (gate in full then)."""
        self._y[:] = y
        self._s[:] = s
        g = self._gated
        if g[0](*g[1:]):
            return tuple(self._o)
        return None

    def one(self, y, s, used, lo: float, hi: float) -> tuple:
        """Outputs of one sample (lists of length n in)."""
        self._y[:] = y
        self._s[:] = s
        self._u[:] = used
        self._b[0] = lo
        self._b[1] = hi
        self._fn(1, self.n, *self._head, *self._one)
        return tuple(self._o)
