"""The per-sample fusion in the loop: frames in, one fused rate per sample out.

:class:`FusedRateEstimator` is the streaming estimator ``"per-sample"``
(:mod:`ratetable.estimators.stream`: ``reset()``, ``update(frame) ->
Estimate``, ``batch(frames)``) that :class:`ratetable.loop.runner.LoopRunner`,
``replay`` and a hardware path drive.  It sees only the frame's reading
channels (the FMU's, a recording's, hardware's: the same object runs on all
of them) and per sample

1. asks each configured per-sensor estimator
   (:class:`~ratetable.estimators.base.SensorEstimator`: the encoder's
   differencing, a gyro, the tangential integration from the known initial
   rate ``w0``, the centripetal square root where its law holds, a second
   gyro...) for its estimate and the conditions of its law;
2. takes each law at its condition bin (below);
3. calls the chosen fusion block's streaming ``update`` (LSQ, ML or PM).

The sensors are data: which ones, and how many of a kind, is the list of
per-sensor estimators it is built with (``ratetable.compose`` builds it from
``[sensors]`` and ``[fusion]``).

Design decisions
----------------
* **Conditions from the previous fused estimate.**  The laws depend on the
  true rate (scale-factor and centripetal terms); the estimator uses the
  previous sample's fused rate (``w0`` at the first sample), never the truth.
* **Laws cached by condition bins, spread corrected by the block's scales.**
  Building a law costs ~30 us (the encoder's ~200 us), its log-density
  table for the fusion block ~14 ms, against a 1 ms loop period, so
  neither is built per sample.  Conditions are binned logarithmically:
  ``|w|`` (gyro, centripetal), the integration time and the rate change
  (tangential).  A *fine* bin (``BINS_PER_OCTAVE`` = 16 per factor 2; a
  condition is within 2.2 % of its bin centre) gives the law's standard
  deviation ``sd_fine``; the fusion block holds the law of the *coarse* bin
  (``COARSE`` = 4 fine bins, a factor 1.19) and each sample stretches it
  by the block's per-sample ``scale = sd_fine / sd_coarse``, so the spread
  is that of the fine bin and only the shape is the coarse bin's.  The
  encoder's law is keyed by the pair of angular-law sectors of its two
  readings.  A rate (change) whose term in a law is below 1 % of that law's
  noise std (the gyro's ``|w| sf_bound``, the tangential ``|dw| (sf + k +
  clk)``, the encoder's clock term) is binned as 0: the variance changes by
  < 1e-4 relative, and a slow ramp does not cross dozens of bins.  One fusion block per combination of the used sensors' coarse
  keys is cached (at most ``max_blocks``, oldest dropped; tables of equal
  laws are shared, :func:`ratetable.fusion.tables.table_for`).  Bins do not
  depend on the visit order, so a replay of a run gives bit-identical
  estimates.
* **Laws and blocks shared between runs** (:mod:`ratetable.fusion.online_cache`): the laws by the
  sensor estimator's value (built-in estimators only) in the process, the blocks in the thread; equal
  keys give equal laws and blocks, so sharing changes no estimate.
* **One C call per sample for the built-in sensors** (:mod:`ratetable.fusion.online_native`): the
  four built-in estimators' steps, the bins, the block lookup, the gate and the solve, the counts and
  the history in ``data/fused_step.c``, bit for bit the Python hot path's; a miss (a law or block not
  built yet) or a sample the fast gate cannot take comes back to Python and the same objects.  A user's
  estimator keeps the Python hot path (``native=False`` forces it).
* **Memory lives in the sensors' estimators and here, never in the cache.**
  The encoder's previous angle, the tangential integral and the previous
  fused rate are per-run state (``reset``; in C on the native path); the cached laws and fusion blocks
  are functions of their bin only (the per-sample blocks are stateless), so
  an estimator with memory built on this protocol is not cached per bin.
* **Negligible sensors are left out.**  A sensor whose law's standard
  deviation exceeds ``drop_ratio`` (default 100) times the smallest one's
  carries less than ``1/drop_ratio^2`` of the information; it is passed to
  the block as missing (the tangential estimate, whose bias grows with the
  integration time, ends this way a few tenths of a second into a run).
* **No NaN into the controller.**  When the block returns no estimate
  (all readings gated, or an ambiguous tie), the previous estimate is held
  and counted in :meth:`stats` (``held``); the sample's :class:`Estimate`
  has ``w`` the held value, the block's flags and ``"held"``.
* **Samples must be consecutive.**  Differencing and integration assume one
  call per period ``T0``: a frame whose ``t`` is not the previous ``t + T0``
  (relative 1e-6) is an error, not silently mis-scaled.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Mapping, Sequence

import numpy as np

from ratetable.defaults import FUSION_ONLINE as D
from ratetable.errors import ConfigError
from ratetable.estimators import suite_estimators
from ratetable.estimators.base import BINS_PER_OCTAVE, COARSE, Conditions, SensorEstimator
from ratetable.estimators.stream import StreamingEstimator
from ratetable.fusion import METHODS
from ratetable.fusion.base import _FLAG_TUPLES
from ratetable.fusion.model import Estimate, SensorModel, sensor_statuses
from ratetable.fusion.online_cache import (SHARED_BLOCKS, SHARED_LAWS, _hashable, _value_key,  # noqa: F401
                                           shared_block, shared_law, value_id)
from ratetable.fusion.online_native import native_steps

__all__ = ["FusedRateEstimator", "BINS_PER_OCTAVE", "COARSE"]

def _run_count(name: str, doc: str) -> property:
    """A read-only count of the run: ``self._<name>`` on the Python paths, the C context's on the native one."""
    attr = "_" + name

    def get(self) -> int:
        return getattr(self, attr) if self._nat is None else self._nat.counts()[name]

    return property(get, doc=doc)


class FusedRateEstimator(StreamingEstimator):
    """Per-sample fused rate from the raw sensor readings (``LoopRunner(estimator=...)``).

    Parameters
    ----------
    suite : ratetable.sensors.SensorSuite or sequence of SensorEstimator
        The sensors: a suite (its sample period ``T0`` = the loop period;
        the estimators of all its sensors are built at radius ``r`` with
        ``clk_bound``, :func:`ratetable.estimators.suite_estimators`), or the
        per-sensor estimators themselves (then ``T0`` is required and ``r``,
        ``clk_bound`` are theirs).
    method : {"lsq", "ml", "pm"}
        Fusion block (:data:`ratetable.fusion.METHODS`).
    r : float
        Radius of the accelerometers [m] (the FMU parameter ``r``).
    w0 : float
        Known rate at the first sample [rad/s] (the table at rest: 0); start of
        the tangential integration.
    sensors : sequence of str, optional
        Names of the estimates fused (default: all).
    gate : float
        The fusion block's gate (tail probability).
    drop_ratio : float
        Leave out a sensor whose law's std exceeds this times the smallest.
    clk_bound : float
        Bound of the reference clock's relative error [1] (encoder, tangential).
    max_blocks : int
        Fusion blocks kept in the cache.
    record : bool
        Keep per-sample ``w_est``, predicted std and flags (:meth:`history`).
    fusion_options : mapping, optional
        Extra keyword arguments of the fusion block (e.g. ``backend``).
    T0 : float, optional
        Sample period [s] (with a sequence of estimators).
    fast : bool
        The per-sample hot path (default): each sensor's
        :meth:`~ratetable.estimators.base.SensorEstimator.stepper`, law standard
        deviations and coarse keys cached per bin in plain dicts, the block's
        :meth:`~ratetable.fusion.base.FusionBlock.gate_solve` called directly.
        False: the reference path (``observe``, ``law_key``, the block's checked
        ``update``).  The two give the same estimates to the rounding of the
        encoder's ``dA0`` sum (tests/fusion/test_online_fast.py states the tolerance).
    native : bool
        With ``fast``: run each sample in one C call when every sensor estimator is a built-in one
        (:mod:`ratetable.fusion.online_native`: the same arithmetic as the Python hot path, bit for bit);
        False, or a user's estimator: the Python hot path.
    """

    def __init__(self, suite, *, method: str = D["method"], r: float = D["r"], w0: float = D["w0"],
                 sensors: Sequence[str] | None = None, gate: float = D["gate"], drop_ratio: float = D["drop_ratio"],
                 clk_bound: float = D["clk_bound"], max_blocks: int = D["max_blocks"], record: bool = True,
                 fusion_options: Mapping | None = None, T0: float | None = None, fast: bool = True,
                 native: bool = True):
        self._nat = None
        if method not in METHODS:
            raise ConfigError(f"fusion method {method!r} unknown; choose one of {sorted(METHODS)}")
        if isinstance(suite, (list, tuple)):
            if T0 is None:
                raise ConfigError("FusedRateEstimator over a list of sensor estimators needs T0 [s]")
            bad = [e for e in suite if not isinstance(e, SensorEstimator)]
            if bad:
                raise ConfigError(f"not a SensorEstimator: {bad[0]!r}")
            ests = {e.name: e for e in suite}
            if len(ests) != len(suite):
                raise ConfigError(f"sensor estimator names must be distinct, got {[e.name for e in suite]}")
            self.suite = None
        else:
            T0 = suite.T0
            ests = suite_estimators(suite, float(r), clk_bound=clk_bound)
            self.suite = suite
        names = list(ests) if sensors is None else list(sensors)
        bad = [s for s in names if s not in ests]
        if bad or not names:
            raise ConfigError(f"fusion sensors must be a non-empty subset of {list(ests)}, got {names!r}")
        if not (math.isfinite(drop_ratio) and drop_ratio > 1):
            raise ConfigError(f"drop_ratio must be a finite number > 1, got {drop_ratio!r}")
        if not (math.isfinite(w0)):
            raise ConfigError(f"initial rate w0 must be finite [rad/s], got {w0!r}")
        if not (isinstance(max_blocks, int) and max_blocks >= 1):
            raise ConfigError(f"max_blocks must be an integer >= 1, got {max_blocks!r}")
        self.method, self.r = method, float(r)
        self.T0 = float(T0)
        self.sensors = tuple(s for s in ests if s in names)
        self._ests = [ests[s] for s in self.sensors]
        self._by_name = {e.name: e for e in self._ests}
        for e in self._ests:
            if abs(e.T0 - self.T0) > 1e-12 * self.T0:
                raise ConfigError(f"sensor estimator {e.name!r} has T0 = {e.T0!r} s, not the period {self.T0!r} s")
        self.gate, self.drop_ratio, self.max_blocks = float(gate), float(drop_ratio), max_blocks
        self.record = bool(record)
        self.fusion_options = dict(fusion_options or {})
        self.w0_default = float(w0)
        self._laws: dict = {}  # (sensor, key, width) -> (SensorModel, sd)
        self._blocks: OrderedDict = OrderedDict()
        self.blocks_built = 0
        # value keys of the estimators and options, for the laws and blocks shared between runs (None: not shared)
        self._ekeys = {e.name: value_id(e) for e in self._ests}
        self._opts_key = _hashable(tuple(sorted(self.fusion_options.items())))
        self.fast = bool(fast)
        self._drop_notes: dict = {}
        # the hot path's per-sensor state: (name, step, fine key -> sd, fine key -> (coarse key, coarse sd))
        self._steps = [(e.name, e.stepper(), {}, {}, e) for e in self._ests]
        #: The C path (:class:`ratetable.fusion.online_native.NativeSteps`), or None: the Python paths.
        self._nat = native_steps(self) if self.fast and native else None
        if self._nat is not None:
            # the loop's per-sample call straight into the C path's closure (no dispatch frame per sample)
            self.update_rate = self._nat.rate
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, w0: float | None = None) -> None:
        """Forget the run: next frame is sample 0, at known rate ``w0`` (default: the constructor's)."""
        self.w0 = self.w0_default if w0 is None else float(w0)
        self._k = 0
        self._skipped = 0  # samples whose frame was lost (skip)
        self._t = math.nan
        self._w = self.w0
        self._cond = Conditions(self.T0, self.w0)
        for e in self._ests:
            e.start(self.w0)
        if self._nat is not None:
            self._nat.reset(self.w0)
        self.last = None  #: the last sample's :class:`~ratetable.fusion.Estimate`
        self._held = 0
        self._flag_counts: dict[str, int] = {}
        self._used_counts = dict.fromkeys(self.sensors, 0)
        self._hist: dict[str, list] = {"w_est": [], "sd_pred": [], "flags": []}

    @property
    def record(self) -> bool:
        """Keep the per-sample history (:meth:`history`); may be changed between samples."""
        return self._record

    @record.setter
    def record(self, v: bool) -> None:
        self._record = bool(v)
        if self._nat is not None:
            self._nat.set_record(self._record)

    # the run's counts (read-only): the Python paths' attributes, or the C context's on the native path
    k = _run_count("k", "Samples since :meth:`reset` (lost ones included).")
    held = _run_count("held", "Samples whose estimate was held (the block gave none).")
    skipped = _run_count("skipped", "Samples whose frame was lost (:meth:`skip`).")

    def channels_read(self) -> tuple:
        """Frame channels read by the fused sensors."""
        return tuple(c for e in self._ests for c in e.channels)

    # ------------------------------------------------------------------ laws
    def _law(self, name: str, key, width: int) -> tuple[SensorModel, float]:
        """Model and std of ``name``'s law at the centre of bin ``key`` (``width`` fine bins)."""
        hit = self._laws.get((name, key, width))
        if hit is not None:
            return hit
        return shared_law(self, name, key, width)

    def _block(self, key: tuple):
        blk = self._blocks.get(key)
        if blk is not None:
            self._blocks.move_to_end(key)
            return blk
        blk = self._make_block(key)
        self.blocks_built += 1
        self._blocks[key] = blk
        if len(self._blocks) > self.max_blocks:
            self._blocks.popitem(last=False)
        return blk

    def _make_block(self, key: tuple):
        """The fusion block of ``key`` (``((sensor, coarse key), ...)``): the thread's shared one, or built."""
        return shared_block(self, key)

    # ------------------------------------------------------------------ one sample
    def update(self, frame: Mapping[str, float]) -> Estimate:
        """Fused estimate of the sample in ``frame`` (its ``t`` [s] and reading channels)."""
        if self._nat is not None:
            return self._nat.update(frame)
        return self._update_fast(frame) if self.fast else self._update_reference(frame)

    def update_rate(self, frame: Mapping[str, float]) -> float:
        """``update(frame).w`` without building the :class:`Estimate` (statuses, residuals, notes): the
        loop's call (it records only the rate).  The same rate, counts and history as :meth:`update`;
        :attr:`last` is not set.  On the C path the instance's ``update_rate`` is the C path's own per-sample
        function (:attr:`~ratetable.fusion.online_native.NativeSteps.rate`), the same call without this method's
        dispatch."""
        if self._nat is not None:
            return self._nat.rate(frame)
        if not self.fast:
            return self._update_reference(frame).w
        return self._update_fast(frame, False)

    def _time(self, frame) -> float:
        k = self._k
        try:
            t = float(frame["t"])
        except KeyError:
            raise ConfigError("fused rate estimator: the frame has no time channel 't'") from None
        if k and not abs((t - self._t) - self.T0) <= 1e-6 * self.T0:
            self._time_error(k, t, self._t)
        return t

    def _time_error(self, k: int, t: float, t_prev: float):
        raise ConfigError(f"fused rate estimator: sample {k} at t = {t!r} s is not one period T0 = {self.T0!r} s "
                          f"after the previous one (t = {t_prev!r} s); readings must be consecutive "
                          f"(a new run: call reset())")

    def _update_fast(self, frame: Mapping[str, float], full: bool = True):
        """The hot path: the reference path's steps (same order, same numbers) without its generic checks."""
        k = self._k
        try:
            t = frame["t"]
        except KeyError:
            t = None
        if type(t) is not float or k and not abs((t - self._t) - self.T0) <= 1e-6 * self.T0:
            t = self._time(frame)  # not a float, or not one period on: the checked form (and its errors)
        c = self._cond
        c.k, c.w = k, self._w  # conditions: the previous fused estimate
        obs = []  # (name, y, fine sd, fine key, coarse cache, estimator) of the sensors with an estimate
        sd_min, sd_max = math.inf, 0.0
        finite = True
        for name, step, fine, coarse, e in self._steps:
            y, key = step(frame, c)
            if y is None:
                continue
            sd = fine.get(key)
            if sd is None:
                sd = fine[key] = self._law(name, key, 1)[1]
            obs.append((name, y, sd, key, coarse, e))
            if sd < sd_min:
                sd_min = sd
            if sd > sd_max:
                sd_max = sd
            if not -math.inf < y < math.inf:
                finite = False
        # leave out sensors with negligible information
        dropped = ()
        if len(obs) > 1:
            lim = self.drop_ratio * sd_min
            if sd_max > lim:
                dropped = [(o[0], o[2], lim) for o in obs if o[2] > lim]
                obs = [o for o in obs if o[2] <= lim]
        bkey, ys, scales = [], [], []
        for name, y, sd, key, coarse, e in obs:
            hit = coarse.get(key)
            if hit is None:
                ck = e.coarse_key(key)
                hit = coarse[key] = ((name, ck), self._law(name, ck, COARSE)[1])
            bkey.append(hit[0])
            ys.append(y)
            # the block's (coarse) law stretched to the fine bin's spread
            scales.append(sd / hit[1])
        bkey = tuple(bkey)
        blocks = self._blocks
        block = blocks.get(bkey)
        if block is None:
            block = self._block(bkey)
        else:
            blocks.move_to_end(bkey)
        if finite and not block._any_degraded:
            w, lo, hi, ll, used, fl = block.gate_solve_valid(ys, scales)
            bflags = _FLAG_TUPLES[fl]
            uses = used
            if full:
                aw = abs(w)
                st, res = {}, {}
                for o, u, mag in zip(obs, used, block._mag_l):
                    st[o[0]] = "used" if u else "gated"
                    res[o[0]] = o[1] - (aw if mag else w)
                method = block.method
        else:  # a missing (non-finite) reading or a degraded sensor: the block's checked update
            est = block.update(ys, scales)
            w, lo, hi, ll, bflags, st, res, method = (est.w, est.lo, est.hi, est.loglik, est.flags, est.status,
                                                      est.residual, est.method)
            uses = [st[o[0]] == "used" for o in obs]
        flags = bflags
        if not -math.inf < w < math.inf:
            w = self._w
            self._held += 1
            flags = flags + ("held",)
        if bflags:
            fc = self._flag_counts
            for f in bflags:
                fc[f] = fc.get(f, 0) + 1
        inv = 0.0
        uc = self._used_counts
        for o, u in zip(obs, uses):
            if u:
                uc[o[0]] += 1
                inv += 1.0 / (o[2] * o[2])
        if self.record:
            h = self._hist
            h["w_est"].append(w)
            h["sd_pred"].append(1.0 / math.sqrt(inv) if inv > 0 else math.nan)
            h["flags"].append(",".join(bflags) if bflags else "")
        self._w, self._t = w, t
        self._k = k + 1
        if not full:
            return w
        status, notes = sensor_statuses(self.sensors, st, dropped, self._drop_notes)
        out = Estimate._make(w, lo, hi, method, status, res, ll, flags, notes)
        self.last = out
        return out

    def _update_reference(self, frame: Mapping[str, float]) -> Estimate:
        """The reference path: each sensor's ``observe`` and ``law_key``, the block's checked ``update``."""
        t = self._time(frame)
        k = self._k
        c = self._cond
        c.k, c.w = k, self._w  # conditions: the previous fused estimate
        y: dict[str, float] = {}
        keys: list = []
        for e in self._ests:
            v = e.observe(frame, c)
            if v is not None:
                y[e.name] = v
                keys.append((e.name, e.law_key(c)))
        # leave out sensors with negligible information
        sds = [self._law(name, kk, 1)[1] for name, kk in keys]
        dropped = ()
        if len(keys) > 1:
            lim = self.drop_ratio * min(sds)
            kept = [(nk, sd) for nk, sd in zip(keys, sds) if sd <= lim]
            if len(kept) < len(keys):
                dropped = [(nk[0], sd, lim) for nk, sd in zip(keys, sds) if sd > lim]
            keys, sds = [nk for nk, _ in kept], [sd for _, sd in kept]
        ckeys = [(name, self._by_name[name].coarse_key(kk)) for name, kk in keys]
        # the block's (coarse) law stretched to the fine bin's spread
        scales = [sd / self._law(name, ck, COARSE)[1] for (name, ck), sd in zip(ckeys, sds)]
        block = self._block(tuple(ckeys))
        est = block.update([y[name] for name, _ in keys], scales)
        w = est.w
        flags = est.flags
        if not math.isfinite(w):
            w = self._w
            self._held += 1
            flags = flags + ("held",)
        for f in est.flags:
            self._flag_counts[f] = self._flag_counts.get(f, 0) + 1
        inv = 0.0
        st = est.status
        for (name, _), sd in zip(keys, sds):
            if st[name] == "used":
                self._used_counts[name] += 1
                inv += 1.0 / (sd * sd)
        if self.record:
            h = self._hist
            h["w_est"].append(w)
            h["sd_pred"].append(1.0 / math.sqrt(inv) if inv > 0 else math.nan)
            h["flags"].append(",".join(est.flags))
        self._w, self._t = w, t
        self._k = k + 1
        status, notes = sensor_statuses(self.sensors, st, dropped)
        out = Estimate._make(w, est.lo, est.hi, est.method, status, est.residual, est.loglik, flags, notes)
        self.last = out
        return out

    def skip(self, frame: Mapping[str, float]) -> None:
        """The frame of this sample was lost (``frame`` holds its ``t``; its readings are not used): each
        sensor's estimator advances past it (:meth:`~ratetable.estimators.base.SensorEstimator.skip`), the
        fused estimate is held."""
        if self._nat is not None:
            return self._nat.skip(frame)
        t = float(frame["t"])
        if self._k and not abs((t - self._t) - self.T0) <= 1e-6 * self.T0:
            raise ConfigError(f"fused rate estimator: lost sample {self._k} at t = {t!r} s is not one period "
                              f"T0 = {self.T0!r} s after the previous one (t = {self._t!r} s)")
        c = self._cond
        c.k, c.w = self._k, self._w
        for e in self._ests:
            e.skip(c)
        self._skipped += 1
        self._t = t
        self._k += 1

    # ------------------------------------------------------------------ diagnostics
    def history(self) -> dict[str, np.ndarray]:
        """Per-sample ``w_est`` [rad/s], ``sd_pred`` [rad/s] (inverse-variance std of the used sensors' laws) and
        ``flags`` (comma-joined names) since :meth:`reset` (``record=True``)."""
        if not self.record:
            raise ConfigError("FusedRateEstimator(record=False) keeps no history")
        if self._nat is not None:
            return self._nat.history()
        return {"w_est": np.array(self._hist["w_est"]), "sd_pred": np.array(self._hist["sd_pred"]),
                "flags": np.array(self._hist["flags"], dtype=object)}

    def stats(self) -> dict:
        """Counts since :meth:`reset`: samples, held estimates, flags, per-sensor samples used, blocks built."""
        if self._nat is not None:
            c = self._nat.counts()
            k, skipped, held, flags, used = c["k"], c["skipped"], c["held"], c["flags"], c["used"]
        else:
            k, skipped, held = self._k, self._skipped, self._held
            flags, used = dict(self._flag_counts), dict(self._used_counts)
        return {"method": self.method, "samples": k, "skipped": skipped, "held": held, "flags": flags,
                "used": used, "blocks_built": self.blocks_built, "laws": len(self._laws)}

    def __repr__(self) -> str:
        return f"FusedRateEstimator({self.method}, sensors={list(self.sensors)}, T0={self.T0!r})"
