"""The per-sample fused estimate in one C call: :class:`FusedRateEstimator`'s path for built-in sensors.

Profile of the Python hot path (``_update_fast``, fused ML in the closed loop,
real sensors, 10 000 samples, cProfile): 1.8 s of the loop's 3.6 s in
``update_rate``, of which the compiled gate and solve (``rt_one_gated``) was
0.3 s; the rest was Python: the four per-sensor steppers (0.5 s, the encoder's
float ``dA0`` and sector search the largest), the fine and coarse bin dicts,
the block lookup, the drop rule and the bookkeeping (counts, history lists).

:class:`NativeSteps` moves all of that into ``data/fused_step.c`` (compiled
after ``data/fusion_kernel.c`` in one library, :func:`load_fused`): one
``rt_fz_step`` per sample holds the sensors' per-run memory (the encoder's
previous angle and sector, the tangential integral, the previous fused rate),
computes each built-in estimator's estimate and fine and coarse bin keys with
the Python steppers' arithmetic (the same IEEE operations in the same order:
``math`` and C share libm), looks the laws' standard deviations and the block
up in C hash tables, applies the drop rule, and runs the fast gate and the
solve of ``rt_one_gated``.  The result is the Python path's, bit for bit
(tests/fusion/test_online_native.py).

What C does not hold, Python still does, on the same objects as before:

* a **miss** (a law or a block not built yet): the step changes nothing and
  reports the sample's keys; Python builds them with ``_law`` / the block
  cache of :class:`FusedRateEstimator` (so the laws and blocks are shared with
  every other run, as before), registers them and repeats the step;
* the **slow** cases: a non-finite reading, a degraded sensor, a block without
  a compiled solve (a method's ``backend="numpy"``) or readings the fast gate
  cannot take: Python runs the block's ``gate_solve_valid`` / checked
  ``update`` on the step's readings and scales and ``rt_fz_commit`` ends the
  sample with its result.

A sensor estimator that is not one of the four built-in classes (a user's
subclass included), or more than ``FZ_MAXS`` sensors, keeps the Python hot path.
"""

from __future__ import annotations

import ctypes
import functools
import math
from importlib import resources
from operator import itemgetter

import numpy as np

from ratetable._native import build_shared_library
from ratetable.errors import ConfigError, FusionError
from ratetable.estimators.accelerometer import CentripetalRate, TangentialRate
from ratetable.estimators.base import COARSE
from ratetable.estimators.encoder import EncoderRate
from ratetable.estimators.gyro import GyroRate
from ratetable.fusion._native import _CFLAGS
from ratetable.fusion.base import _FLAG_TUPLES
from ratetable.fusion.lsq import LeastSquaresFusion
from ratetable.fusion.model import FLAG_NAMES, Estimate, sensor_statuses

__all__ = ["NativeSteps", "native_steps", "load_fused", "FZ_MAXS"]

#: Capacities of data/fused_step.c.
FZ_MAXS, FZ_MAXH, FZ_MAXSEC = 8, 16, 32
_NONE = -(2**63)
_KINDS = {GyroRate: 0, EncoderRate: 1, TangentialRate: 2, CentripetalRate: 3}
_DONE, _MISS_LAW, _MISS_BLOCK, _SLOW, _BAD_TIME, _FULL = range(6)
_BITS = {nm: bit for bit, nm in FLAG_NAMES.items()}
_HIST0 = 16384


@functools.lru_cache(maxsize=1)
def load_fused():
    """The fused-step library (fusion_kernel.c + fused_step.c, built on first use), argument types declared;
    the per-sample calls through a :class:`ctypes.PyDLL` handle (no GIL release for a few microseconds)."""
    data = resources.files("ratetable").joinpath("data")
    src = data.joinpath("fusion_kernel.c").read_bytes() + b"\n" + data.joinpath("fused_step.c").read_bytes()
    so = build_shared_library(src, "fused_step.c", "librt_fused.so", _CFLAGS + ("-ffp-contract=off",), ("-lm",),
                              what="the fused per-sample step", error=FusionError,
                              hint="; or FusedRateEstimator(native=False) (with fusion_options backend='numpy': "
                                   "no compiled code at all)")
    lib = ctypes.PyDLL(str(so))
    p, i64, d = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    lib.rt_fz_new.argtypes = [ctypes.c_int, p, p, p, p, p, p, p, d, d, ctypes.c_int, ctypes.c_int]
    lib.rt_fz_new.restype = p
    lib.rt_fz_free.argtypes = [p]
    lib.rt_fz_free.restype = None
    lib.rt_fz_reset.argtypes = [p, d]
    lib.rt_fz_reset.restype = None
    lib.rt_fz_history.argtypes = [p, p, p, p, i64]
    lib.rt_fz_history.restype = None
    lib.rt_fz_record.argtypes = [p, ctypes.c_int]
    lib.rt_fz_record.restype = None
    lib.rt_fz_put_laws.argtypes = [p, ctypes.c_int, p, p]
    lib.rt_fz_put_laws.restype = ctypes.c_int
    lib.rt_fz_put_block.argtypes = [p, ctypes.c_int, ctypes.c_int, ctypes.c_int, p, p, p, p, p, p, p, p, i64, p]
    lib.rt_fz_put_block.restype = i64
    lib.rt_fz_commit.argtypes = [p, d, ctypes.c_int, p]
    lib.rt_fz_commit.restype = d
    lib.rt_fz_step.argtypes = [p, p, p, p]
    lib.rt_fz_step.restype = ctypes.c_int
    # the per-sample call without argument conversion: its four pointers are made once, as c_void_p, by each
    # NativeSteps (with argtypes the ctypes call around the step took ~5.0k instructions, without ~2.5k)
    lib.rt_fz_step_raw = lib._FuncPtr(("rt_fz_step", lib))
    lib.rt_fz_step_raw.restype = ctypes.c_int
    lib.rt_fz_run.argtypes = [p, i64, ctypes.c_int, p, p, p, p]
    lib.rt_fz_run.restype = i64
    lib.rt_fz_skip.argtypes = [p, d]
    lib.rt_fz_skip.restype = ctypes.c_int
    lib.rt_fz_counts.argtypes = [p, p, p]
    lib.rt_fz_counts.restype = None
    return lib


def native_steps(est) -> "NativeSteps | None":
    """The C path of ``est`` (a :class:`FusedRateEstimator`), or None when one of its sensor estimators is not a
    built-in class (exactly: a subclass may change the arithmetic), the C capacities are exceeded, or the
    fusion block was asked for no compiled code (``fusion_options`` ``backend="numpy"``)."""
    if est.fusion_options.get("backend", "c") != "c":
        return None
    ests = est._ests
    if len(ests) > FZ_MAXS or any(type(e) not in _KINDS for e in ests):
        return None
    for e in ests:
        if type(e) is EncoderRate and (len(e.grade.harmonics_A) > FZ_MAXH or len(e._sectors) > FZ_MAXSEC
                                       or len(e.grade.harmonics_A) != len(e.grade.harmonics_B)):
            return None
    return NativeSteps(est)


def _key_c(kind: int, key) -> tuple:
    """A Python bin key as the C step's three int64 (None: ``_NONE``)."""
    n = lambda b: _NONE if b is None else b  # noqa: E731
    if kind == 1:
        return (key[0], key[1], n(key[2]))
    if kind == 2:
        return (n(key[0]), n(key[1]), 0)
    return (n(key), 0, 0)


def _key_py(kind: int, k0: int, k1: int, k2: int):
    """The C step's key as the Python stepper's."""
    n = lambda b: None if b == _NONE else b  # noqa: E731
    if kind == 1:
        return (k0, k1, n(k2))
    if kind == 2:
        return (n(k0), n(k1))
    return n(k0)


class NativeSteps:
    """One :class:`FusedRateEstimator`'s run state and caches in C (``rt_fz``), and its per-sample calls.

    The estimator delegates ``reset``, ``update``, ``update_rate``, ``skip``, ``history`` and the counts of
    ``stats`` to it; it builds laws and blocks through the estimator (``_law``, ``_make_block``).
    """

    def __init__(self, est) -> None:
        self.est = est
        lib = self.lib = load_fused()
        ests = est._ests
        n = self.n = len(ests)
        chans = ["t"]
        for e in ests:
            if e.channel not in chans:
                chans.append(e.channel)
        self.channels = tuple(chans)
        self._get = itemgetter(*chans)
        kinds = (ctypes.c_int * n)(*(_KINDS[type(e)] for e in ests))
        self.kinds = list(kinds)
        ch = (ctypes.c_int * n)(*(chans.index(e.channel) for e in ests))
        params = np.zeros((n, 8))
        A, B = np.zeros((n, FZ_MAXH)), np.zeros((n, FZ_MAXH))
        lo, hi = np.zeros((n, FZ_MAXSEC)), np.zeros((n, FZ_MAXSEC))
        for i, e in enumerate(ests):
            if type(e) is GyroRate:
                params[i, :3] = (e.b_hat, e.M_hat, e.rate_floor)
            elif type(e) is EncoderRate:
                g = e.grade
                nh = len(g.harmonics_A)
                corr = e.correct_systematic and nh > 0
                secs = e._sel.sectors
                params[i, :5] = (e.period, e.rate_floor, 1.0 if corr else 0.0, nh, len(secs))
                A[i, :nh] = [float(v) for v in g.harmonics_A]
                B[i, :nh] = [float(v) for v in g.harmonics_B]
                lo[i, :len(secs)] = [s.lo for s in secs]
                hi[i, :len(secs)] = [s.hi for s in secs]
            elif type(e) is TangentialRate:
                params[i, :2] = (e._ct, e.rate_floor)
            else:
                params[i, :2] = (e._wmin, e.c)
        self._keep = (params, A, B, lo, hi)
        ctx = lib.rt_fz_new(n, kinds, ch, params.ctypes.data, A.ctypes.data, B.ctypes.data, lo.ctypes.data,
                            hi.ctypes.data, est.T0, est.drop_ratio, COARSE, int(est.record))
        if not ctx:
            raise FusionError("fused step: could not allocate its context (out of memory)")
        self.ctx = ctypes.c_void_p(ctx)
        self._free = lib.rt_fz_free
        self._vals = (ctypes.c_double * len(chans))()
        self._out = (ctypes.c_double * (8 + 3 * FZ_MAXS))()
        self._info = (ctypes.c_int64 * (3 + 5 * FZ_MAXS))()
        self._used = (ctypes.c_int8 * FZ_MAXS)()
        self._ic = (ctypes.c_int64 * (8 + n))()
        self._dc = (ctypes.c_double * 2)()
        vp = lambda a: ctypes.c_void_p(ctypes.addressof(a))  # noqa: E731
        self._step = functools.partial(lib.rt_fz_step_raw, self.ctx, vp(self._vals), vp(self._out), vp(self._info))
        self._blocks: dict = {}  # slot -> (Python key, block): keeps the block's kernel tables alive
        self._hist_alloc(_HIST0)
        # the laws registered in C, (sensor index, width, Python key), and the buffers of one rt_fz_put_laws
        self._reg: set = set()
        self._lk = (ctypes.c_int64 * (5 * 2 * FZ_MAXS))()
        self._lsd = (ctypes.c_double * (2 * FZ_MAXS))()
        #: ``update_rate``: the fused rate of the sample in ``frame`` (held when the block gives none); a
        #: closure over the buffers and the C call (the estimator's ``update_rate`` is this function itself)
        self.rate = self._rate_fn()

    def __del__(self):
        ctx = getattr(self, "ctx", None)
        if ctx is not None and ctx.value:
            self._free(ctx)

    # ------------------------------------------------------------------ state
    def reset(self, w0: float) -> None:
        self.lib.rt_fz_reset(self.ctx, w0)

    def set_record(self, on: bool) -> None:
        self.lib.rt_fz_record(self.ctx, int(on))

    def _hist_alloc(self, cap: int, keep: int = 0) -> None:
        w, sd, fl = np.empty(cap), np.empty(cap), np.empty(cap, np.int8)
        if keep:
            w[:keep], sd[:keep], fl[:keep] = self._hw[:keep], self._hsd[:keep], self._hfl[:keep]
        self._hw, self._hsd, self._hfl = w, sd, fl
        self.lib.rt_fz_history(self.ctx, w.ctypes.data, sd.ctypes.data, fl.ctypes.data, cap)

    def counts(self) -> dict:
        """k, held, skipped, flag counts by name, history length, used counts; w and t of the last sample."""
        self.lib.rt_fz_counts(self.ctx, self._ic, self._dc)
        ic = list(self._ic)
        flags = {nm: ic[3 + j] for j, nm in enumerate(FLAG_NAMES.values()) if ic[3 + j]}
        return {"k": ic[0], "held": ic[1], "skipped": ic[2], "flags": flags, "h_len": ic[7],
                "used": dict(zip(self.est.sensors, ic[8:8 + self.n])), "w": self._dc[0], "t": self._dc[1]}

    def history(self) -> dict:
        m = self.counts()["h_len"]
        names = [",".join(_FLAG_TUPLES[f]) for f in range(16)]
        return {"w_est": self._hw[:m].copy(), "sd_pred": self._hsd[:m].copy(),
                "flags": np.array([names[f] for f in self._hfl[:m].tolist()], dtype=object)}

    # ------------------------------------------------------------------ one sample
    def _load(self, frame) -> None:
        try:
            v = self._get(frame)
        except KeyError:
            self._missing(frame)
            raise
        try:
            self._vals[:] = v
        except TypeError:
            self._vals[:] = [float(x) for x in v]

    def _missing(self, frame) -> None:
        if "t" not in frame:
            raise ConfigError("fused rate estimator: the frame has no time channel 't'")
        for e in self.est._ests:
            e._read(frame, e.channel)  # raises the error naming the channel

    def _rate_fn(self):
        """The per-sample call of :attr:`rate`: :meth:`_load`, the step and :meth:`_resolve` inline (one Python
        frame per sample: the loop's whole Python cost of the estimate)."""
        get, vals, step, out, resolve, missing = self._get, self._vals, self._step, self._out, self._resolve, \
            self._missing

        def rate(frame) -> float:
            try:
                v = get(frame)
            except KeyError:
                missing(frame)
                raise
            try:
                vals[:] = v
            except TypeError:
                vals[:] = [float(x) for x in v]
            r = step()
            if r:
                return resolve(r, frame)[0]
            return out[0]

        return rate

    def _resolve(self, r: int, frame) -> tuple:
        """Act on a step that returned ``r`` until the sample is done; ``(w, raw)``: the committed rate and,
        for a slow sample, the block's ``(w, lo, hi, loglik, flags, status, residual, method)`` (else None)."""
        for _ in range(4):
            if r == _MISS_LAW:
                self._put_laws()
            elif r == _MISS_BLOCK:
                self._put_block()
            elif r == _SLOW:
                return self._slow()
            elif r == _BAD_TIME:
                c = self.counts()
                self.est._time_error(c["k"], float(self._vals[0]), c["t"])
            elif r == _FULL:
                cap = self._hw.size
                self._hist_alloc(2 * cap, cap)
            else:
                raise FusionError(f"fused step: unknown return {r!r}")
            r = self._step()
            if not r:
                return self._out[0], None
        raise FusionError(f"fused step: the sample at t = {self._vals[0]!r} s is still not done after its laws "
                          f"and block were registered (step returned {r}); a C/Python key mismatch")

    def _obs(self) -> list:
        """(sensor index, Python fine key) of the pending sample's sensors with an estimate."""
        info = self._info
        out = []
        for o in range(info[0]):
            i = info[3 + o]
            j = 3 + 2 * FZ_MAXS + 3 * o
            out.append((i, _key_py(self.kinds[i], info[j], info[j + 1], info[j + 2])))
        return out

    def _kept(self) -> list:
        info = self._info
        obs = self._obs()
        return [obs[info[3 + FZ_MAXS + j]] for j in range(info[1])]

    def _put_laws(self) -> None:
        """Register the pending sample's laws that C does not hold yet (fine and coarse), in one call.  Every
        law goes through the estimator's ``_law`` once (its count in ``stats()["laws"]``, as the Python path)."""
        est, reg, kinds, lk, lsd = self.est, self._reg, self.kinds, self._lk, self._lsd
        new = []
        for i, key in self._obs():
            e = est._ests[i]
            for k, width in ((key, 1), (e.coarse_key(key), COARSE)):
                rk = (i, width, k)
                if rk in reg:
                    continue
                q = len(new)
                lk[5 * q:5 * q + 5] = (i, width, *_key_c(kinds[i], k))
                lsd[q] = est._law(e.name, k, width)[1]
                new.append(rk)
        if new:
            if self.lib.rt_fz_put_laws(self.ctx, len(new), lk, lsd):
                raise FusionError("fused step: out of memory registering a law")
            reg.update(new)

    def _put_block(self) -> None:
        est = self.est
        key = tuple((est._ests[i].name, est._ests[i].coarse_key(k)) for i, k in self._kept())
        blk = est._make_block(key)
        est.blocks_built += 1
        kern = getattr(blk, "_kernel", None) if blk._one_gated is not None else None
        keep = None
        if kern is not None:
            g = kern._gated  # (fn, which, n, tabs, mag, feat, opts, a, b, y, s, out)
            which, ptrs, lsq = g[1], g[3:9], (None, None)
        elif type(blk) is LeastSquaresFusion:  # its _solve_one in C (fz_lsq), the gate's bounds
            keep = [np.ascontiguousarray(v, dtype=t) for v, t in ((blk._mag, np.int8), (blk._a, float),
                                                                  (blk._b, float), (blk._mu, float),
                                                                  (blk._var, float))]
            mag, a, b, mu, var = (v.ctypes.data for v in keep)
            which, ptrs, lsq = 2, (None, mag, None, None, a, b), (mu, var)
        else:
            which, ptrs, lsq = -1, (None,) * 6, (None, None)
        ev = ctypes.c_int64(-1)
        slot = self.lib.rt_fz_put_block(self.ctx, which, int(blk._any_degraded), blk.n, *ptrs, *lsq, est.max_blocks,
                                        ctypes.byref(ev))
        if slot < 0:
            raise FusionError("fused step: out of memory registering a block")
        if ev.value >= 0:
            del self._blocks[ev.value]
        self._blocks[slot] = (key, blk, keep)

    def _slow(self) -> tuple:
        """The sample the C step hands back: the block's Python path on its readings, then the commit."""
        info, out = self._info, self._out
        nk = info[1]
        blk = self._blocks[info[2]][1]
        ys, scales = list(out[8:8 + nk]), list(out[8 + FZ_MAXS:8 + FZ_MAXS + nk])
        # a non-finite reading (of any sensor, a dropped one too) takes the checked update, as _update_fast
        if out[6] and not blk._any_degraded:
            w, lo, hi, ll, used, fl = blk.gate_solve_valid(ys, scales)
            raw = (w, lo, hi, ll, fl, None, None, blk.method)
        else:  # a missing (non-finite) reading or a degraded sensor: the block's checked update
            e = blk.update(ys, scales)
            fl = 0
            for f in e.flags:
                fl |= _BITS[f]
            used = [e.status[nm] == "used" for nm in blk.names]
            w = e.w
            raw = (e.w, e.lo, e.hi, e.loglik, fl, e.status, e.residual, e.method)
        self._used[:nk] = [1 if u else 0 for u in used]
        return self.lib.rt_fz_commit(self.ctx, w, fl, self._used), raw

    def update(self, frame) -> Estimate:
        """``update``: the sample's :class:`Estimate` (statuses, residuals, notes as the Python hot path)."""
        self._load(frame)
        r = self._step()
        raw = None
        if r:
            w, raw = self._resolve(r, frame)
        else:
            w = self._out[0]
        est, out = self.est, self._out
        obs, kept = self._obs(), self._kept()
        names = [est._ests[i].name for i, _ in kept]
        if raw is None:  # the C solve: every kept reading used
            wr, lo, hi, ll, fl = out[1], out[2], out[3], out[4], int(out[5])
            st, res = None, None
            method = self._blocks[self._info[2]][1].method
        else:
            wr, lo, hi, ll, fl, st, res, method = raw
        if st is None:
            blk = self._blocks[self._info[2]][1]
            aw = abs(wr)
            used = list(self._used[:len(kept)]) if raw is not None else [1] * len(kept)
            st, res = {}, {}
            for j, (nm, mag) in enumerate(zip(names, blk._mag_l)):
                st[nm] = "used" if used[j] else "gated"
                y = out[8 + j]
                res[nm] = y - (aw if mag else wr)
        bflags = _FLAG_TUPLES[fl]
        flags = bflags if math.isfinite(wr) else bflags + ("held",)
        # the observed sensors the block does not hold were dropped (law sd > drop_ratio x the smallest, out[7])
        dropped = [(est._ests[i].name, out[8 + 2 * FZ_MAXS + o], out[7]) for o, (i, _) in enumerate(obs)
                   if est._ests[i].name not in st] if len(st) < len(est.sensors) else ()
        status, notes = sensor_statuses(est.sensors, st, dropped, est._drop_notes)
        e = Estimate._make(w, lo, hi, method, status, res, ll, flags, notes)
        est.last = e
        return e

    def skip(self, frame) -> None:
        t = float(frame["t"])
        if self.lib.rt_fz_skip(self.ctx, t):
            c = self.counts()
            raise ConfigError(f"fused rate estimator: lost sample {c['k']} at t = {t!r} s is not one period "
                              f"T0 = {self.est.T0!r} s after the previous one (t = {c['t']!r} s)")
