"""Common machinery of the fusion estimators: input checks, status, gating.

Every estimator (:class:`~ratetable.fusion.lsq.LeastSquaresFusion`,
:class:`~ratetable.fusion.ml.MaximumLikelihoodFusion`,
:class:`~ratetable.fusion.posterior.PosteriorMeanFusion`) offers the same two
entry points and sees only rate readings, whatever produced them
(simulation or hardware):

* ``update(readings) -> Estimate``: one sample, streaming;
* ``fuse(readings) -> BatchEstimate``: ``N`` samples as an ``(N, n)`` array.

Before an estimator runs, each sample's readings are sorted into *used*,
*missing* (absent or non-finite; the sample's flags then hold ``missing``), *degraded* (sensor marked degraded) and
*gated* (inconsistent with the largest consistent group, see
:mod:`ratetable.fusion.gating`); only used readings are fused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ratetable.defaults import GATE
from ratetable.errors import FusionError
from ratetable.fusion.gating import gate_batch, gate_one
from ratetable.fusion.model import (
    DEGRADED,
    FLAG_AMBIGUOUS,
    FLAG_GATED,
    FLAG_MISSING,
    FLAG_NO_DATA,
    FLAG_NAMES,
    GATED,
    MISSING,
    STATUS_NAMES,
    USED,
    BatchEstimate,
    Estimate,
    SensorModel,
)
from ratetable.fusion.tables import table_for

__all__ = ["FusionBlock", "DEFAULT_GATE"]

#: Tail probability outside a law's plausible interval (the gate).
DEFAULT_GATE = GATE
#: Probability of the reported intervals.
LEVEL = 0.95
#: Flag bit set -> tuple of flag names (all 16 combinations, precomputed for the streaming path).
_FLAG_TUPLES = {f: tuple(nm for bit, nm in FLAG_NAMES.items() if f & bit) for f in range(16)}


class FusionBlock:
    """Base class: holds the sensor models, checks input, gates readings.

    Parameters
    ----------
    sensors : sequence of SensorModel
        The sensors, in the column order of batch readings.
    gate : float
        Tail probability of each law outside its plausible interval; a
        reading whose plausible region misses the consistent group's is gated.
    """

    method = "?"
    #: "c" when the subclass runs the compiled kernels (then the gate's fast path runs there too).
    backend = "numpy"
    #: Samples per internal batch (sized for the CPU cache).
    chunk = 16384

    def __init__(self, sensors: Sequence[SensorModel], *, gate: float = DEFAULT_GATE) -> None:
        sensors = tuple(sensors)
        if not sensors:
            raise FusionError("fusion block needs at least one sensor")
        for s in sensors:
            if not isinstance(s, SensorModel):
                raise FusionError(f"sensors must be SensorModel instances, got {s!r}")
        names = [s.name for s in sensors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise FusionError(f"duplicate sensor names: {dup}")
        self.sensors = sensors
        self.names = tuple(names)
        self.n = len(sensors)
        self.gate = float(gate)
        self.tables = []
        for s in sensors:
            try:
                self.tables.append(table_for(s.law, self.gate))
            except ArithmeticError as exc:  # e.g. sigma = 1e300: sigma**2 overflows
                raise FusionError(f"sensor {s.name!r}: law {s.law!r} is outside the floating-point range "
                                  f"({type(exc).__name__}: {exc}); state it in rad/s") from None
        self._a = np.array([t.lo for t in self.tables])
        self._b = np.array([t.hi for t in self.tables])
        self._mag = np.array([s.kind == "magnitude" for s in sensors])
        self._degraded = np.array([s.degraded for s in sensors])
        self._index = {n: i for i, n in enumerate(self.names)}
        self._a_l, self._b_l = self._a.tolist(), self._b.tolist()
        self._mag_l, self._deg_l = self._mag.tolist(), self._degraded.tolist()
        self._any_degraded = any(self._deg_l)
        self._all_valid = [True] * self.n  # gate_solve's `valid` when every reading is finite
        # gate_solve's flags when every reading is used: ambiguous when all sensors see only |w|
        self._flags_all_used = FLAG_AMBIGUOUS if all(self._mag_l) else 0
        #: A C-backend subclass's ``Kernel.one_gated`` (fast gate and solve in one call), else None.
        self._one_gated = None
        #: A C-backend subclass's batch of the same for chunks whose readings are all valid
        #: (``Kernel.fuse_valid``: no extra outputs), else None.
        self._fuse_valid = None
        #: Feature scale of each law [rad/s] (width of its sharpest detail).
        self.features = np.array([t.feature for t in self.tables])

    # ------------------------------------------------------------------ batch
    def fuse(self, readings: ArrayLike, scales: ArrayLike | None = None) -> BatchEstimate:
        """Fuse ``N`` samples.

        Parameters
        ----------
        readings : array_like, shape (N, n)
            Rate estimate of each sensor [rad/s], columns in ``self.names``
            order; NaN marks a missing reading.
        scales : array_like, shape (N, n) or (n,), optional
            Positive factors stretching each law for each sample (default 1).

        Returns
        -------
        BatchEstimate
        """
        y = np.asarray(readings, dtype=float)
        if y.ndim == 1 and self.n == 1:
            y = y[:, None]
        if y.ndim != 2 or y.shape[1] != self.n:
            raise FusionError(f"readings must have shape (N, {self.n}) for sensors {self.names}, got {y.shape}")
        # no scales: the compiled fast path takes s = None (all 1) and the ones are built only for the
        # chunks that need the full gate (an (N, n) array of ones costs a fresh page per 512 readings)
        s = None if scales is None and self._fuse_valid is not None else self._scales(scales, y.shape)
        if y.shape[0] <= self.chunk:
            return self._fuse_chunk(y, s)
        # chunks that stay in the CPU cache are several times faster than one big pass; each writes its
        # rows of the outputs (no concatenation)
        m = y.shape[0]
        out = BatchEstimate(np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(y.shape, np.int8),
                            np.empty(y.shape), np.empty(m, np.int8), self.names, self.method, {})
        for i in range(0, m, self.chunk):
            self._fuse_chunk(y[i:i + self.chunk], None if s is None else s[i:i + self.chunk], out, i)
        return out

    def _fuse_chunk(self, y: np.ndarray, s: np.ndarray | None, out: BatchEstimate | None = None,
                    at: int = 0) -> BatchEstimate:
        """Fuse one chunk; into rows ``at:at + len(y)`` of ``out`` when given (then ``out`` is returned).
        ``s`` None: every scale 1."""
        m = y.shape[0]
        if self._fuse_valid is None or self._any_degraded or m == 0 or not np.isfinite(y).all():
            return self._fuse_rows(y, np.ones(y.shape) if s is None else s, out, at)
        # the usual chunk: every reading valid; gate, solve and residuals in one compiled call, the rows
        # whose readings do not share a point through the full gate
        if out is None:
            out = BatchEstimate(np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(y.shape, np.int8),
                                np.empty(y.shape), np.empty(m, np.int8), self.names, self.method, {})
            at = 0
        rows = slice(at, at + m)
        ok = self._fuse_valid(y, s, (out.w[rows], out.lo[rows], out.hi[rows], out.loglik[rows]),
                              out.residual[rows])
        out.status[rows] = 0
        out.flags[rows] = self._flags_all_used
        if not ok.all():
            bad = np.flatnonzero(~ok)
            part = self._fuse_rows(y[bad], np.ones((bad.size, self.n)) if s is None else s[bad])
            idx = bad + at
            for name in ("w", "lo", "hi", "loglik", "status", "residual", "flags"):
                getattr(out, name)[idx] = getattr(part, name)
        return out

    def _fuse_rows(self, y: np.ndarray, s: np.ndarray, out: BatchEstimate | None = None,
                   at: int = 0) -> BatchEstimate:
        """:meth:`_fuse_chunk` for any rows (missing, degraded, inconsistent readings)."""
        m = y.shape[0]
        valid = np.isfinite(y)
        if self._degraded.any():
            valid[:, self._degraded] = False
        all_valid = bool(valid.all())
        yv = y if all_valid else np.where(valid, y, 0.0)
        used, amb, lo, hi = gate_batch(yv, s, valid, self._a, self._b, self._mag,
                                       native=self.backend == "c")
        rows = slice(at, at + m)
        # status codes: USED (0) unless missing, degraded or gated
        if out is None:
            status, flags = np.zeros(y.shape, np.int8), np.zeros(m, np.int8)
        else:
            status, flags = out.status[rows], out.flags[rows]
            status.fill(0)
            flags.fill(0)
        all_used = bool(used.all())
        if not all_valid:
            miss = ~np.isfinite(y)
            miss[:, self._degraded] = False
            status[miss] = MISSING
            status[:, self._degraded] = DEGRADED
            flags[miss.any(axis=1)] |= FLAG_MISSING
        if not all_used:
            gated = valid & ~used
            if gated.any():
                status[gated] = GATED
                flags[gated.any(axis=1)] |= FLAG_GATED
        flags[amb] |= FLAG_AMBIGUOUS
        if all_used:
            # the usual case: every reading used (no per-row reductions)
            if self._flags_all_used:
                flags |= self._flags_all_used
            solve = None if not amb.any() else ~amb
        else:
            any_used = used.any(axis=1)
            if self._mag.any():
                only_mag = any_used & ~np.any(used & ~self._mag[None, :], axis=1)
                flags[only_mag] |= FLAG_AMBIGUOUS
            solve = any_used & ~amb
            flags[~solve] |= np.where(amb[~solve], 0, FLAG_NO_DATA).astype(np.int8)
            if solve.all():
                solve = None
        extra = {}
        if solve is None:
            # the usual case: no row selection (fancy indexing would copy every (N, n) array)
            # unused readings (NaN, inf, gated) must not reach the solvers: 0 * NaN is NaN in masked sums
            yu = yv if all_used else np.where(used, y, 0.0)
            r = self._solve_batch(yu, s, used, lo, hi)
            w, wlo, whi, ll = (np.asarray(v, dtype=float) for v in r[:4])
            extra = dict(r[4]) if len(r) > 4 else {}
        else:
            nan = np.full(m, np.nan)
            w, wlo, whi, ll = nan.copy(), nan.copy(), nan.copy(), nan.copy()
            idx = np.flatnonzero(solve)
            if idx.size:
                yu = np.where(used[idx], y[idx], 0.0)
                r = self._solve_batch(yu, s[idx], used[idx], lo[idx], hi[idx])
                w[idx], wlo[idx], whi[idx], ll[idx] = r[:4]
                for k, v in (r[4] if len(r) > 4 else {}).items():
                    extra.setdefault(k, np.full(m, np.nan))[idx] = v
        if out is None:
            residual = np.empty(y.shape)
        else:
            residual = out.residual[rows]
            out.w[rows], out.lo[rows], out.hi[rows], out.loglik[rows] = w, wlo, whi, ll
            for k, v in extra.items():
                out.extra.setdefault(k, np.full(out.w.size, np.nan))[rows] = v
        # y - h(w): rate columns y - w, magnitude columns y - |w|
        np.subtract(y, w[:, None], out=residual)
        if self._mag.any():
            residual[:, self._mag] = y[:, self._mag] - np.abs(w)[:, None]
        if out is not None:
            return out
        return BatchEstimate(w, wlo, whi, ll, status, residual, flags, self.names, self.method, extra)

    def _scales(self, scales, shape) -> np.ndarray:
        if scales is None:
            return np.ones(shape)
        try:
            s = np.asarray(scales, dtype=float)
        except (TypeError, ValueError):
            raise FusionError(f"scales must be numbers, shape {shape} or ({self.n},), got {scales!r:.80}") from None
        if self.n == 1 and s.shape == (shape[0],):
            s = s[:, None]
        if s.shape not in (shape, (self.n,)):
            raise FusionError(f"scales must have shape {shape} (one per reading) or ({self.n},) (one per sensor "
                              f"{self.names}), got {s.shape}")
        s = np.broadcast_to(s, shape)
        bad = ~(np.isfinite(s) & (s > 0))
        if np.any(bad):
            r, c = np.argwhere(bad)[0]
            raise FusionError(f"scale of sensor {self.names[c]!r} in sample {r} must be finite and > 0, got {s[r, c]!r}")
        return np.ascontiguousarray(s)

    # ------------------------------------------------------------------ stream
    def update(self, readings: Mapping[str, float] | Sequence[float],
               scales: Mapping[str, float] | Sequence[float] | None = None) -> Estimate:
        """Fuse one sample.

        Parameters
        ----------
        readings : mapping of sensor name to rate [rad/s], or sequence of n rates
            Absent names, ``None`` and non-finite values are missing readings.
        scales : mapping or sequence, optional
            Per-sensor law scale factors for this sample (default 1).

        Returns
        -------
        Estimate
        """
        n = self.n
        if type(readings) is not list and isinstance(readings, Mapping):
            unknown = [k for k in readings if k not in self._index]
            if unknown:
                raise FusionError(f"unknown sensor(s) {unknown}; known: {list(self.names)}")
            y = [readings.get(name) for name in self.names]
        else:
            y = readings if type(readings) is list else list(readings)
            if len(y) != n:
                raise FusionError(f"expected {n} readings for sensors {self.names}, got {len(y)}")
        if scales is None:
            s = [1.0] * n
        else:
            if isinstance(scales, Mapping):
                unknown = [k for k in scales if k not in self._index]
                if unknown:
                    raise FusionError(f"scales for unknown sensor(s) {unknown}; known: {list(self.names)}")
                raw = [scales.get(name, 1.0) for name in self.names]
            else:
                raw = list(scales)
                if len(raw) != n:
                    raise FusionError(f"expected {n} scales for sensors {self.names}, got {len(raw)}")
            try:
                s = [float(v) for v in raw]
            except (TypeError, ValueError):
                raise FusionError(f"scales must be numbers, got {raw!r:.80}") from None
        status = [USED] * n
        yv = [0.0] * n
        valid = [False] * n
        flags = 0
        for i in range(n):
            v = y[i]
            if self._deg_l[i]:
                status[i] = DEGRADED
                continue
            try:
                v = float(v) if v is not None else math.nan
            except (TypeError, ValueError) as exc:
                raise FusionError(f"reading of sensor {self.names[i]!r} is not a number: {y[i]!r}") from exc
            if not math.isfinite(v):
                status[i] = MISSING
                flags |= FLAG_MISSING
                continue
            if not (math.isfinite(s[i]) and s[i] > 0):
                raise FusionError(f"scale of sensor {self.names[i]!r} must be finite and > 0, got {s[i]!r}")
            yv[i] = v
            valid[i] = True
        w, wlo, whi, ll, used, flags = self.gate_solve(yv, s, valid, flags)
        for i in range(n):
            if valid[i] and not used[i]:
                status[i] = GATED
        st = dict(zip(self.names, map(STATUS_NAMES.__getitem__, status)))
        aw = abs(w)
        res = {name: (yv[i] - (aw if self._mag_l[i] else w)) if status[i] != MISSING and status[i] != DEGRADED
               else math.nan for i, name in enumerate(self.names)}
        return Estimate._make(w, wlo, whi, self.method, st, res, ll, _FLAG_TUPLES[flags])

    def gate_solve(self, yv: list, s: list, valid: list, flags: int = 0) -> tuple:
        """Gate and solve one checked sample (the core of :meth:`update`, the streaming hot path).

        ``yv``, ``s``: lists of n finite readings [rad/s] (0.0 where not valid) and scales (finite, > 0);
        ``valid``: list of n bool.  Returns ``(w, lo, hi, loglik, used, flags)``: ``used`` a list of bool
        (valid and not used: gated), ``flags`` the bits of :data:`ratetable.fusion.model.FLAG_NAMES`
        added to ``flags``.  Nothing is checked here: :meth:`update` checks and calls it.
        """
        used, amb, lo, hi = gate_one(yv, s, valid, self._a_l, self._b_l, self._mag_l)
        for i in range(self.n):
            if valid[i] and not used[i]:
                flags |= FLAG_GATED
                break
        if amb:
            flags |= FLAG_AMBIGUOUS
        any_used = any(used)
        if any_used and not any(u and not m for u, m in zip(used, self._mag_l)):
            flags |= FLAG_AMBIGUOUS
        if any_used and not amb:
            w, wlo, whi, ll = self._solve_one(yv, s, used, lo, hi)
        else:
            if not amb:
                flags |= FLAG_NO_DATA
            w = wlo = whi = ll = math.nan
        return w, wlo, whi, ll, used, flags

    def gate_solve_valid(self, yv: list, s: list) -> tuple:
        """:meth:`gate_solve` of a sample whose n readings are all valid (finite); the same result.

        With the C backend the fast gate and the solve are one call (``rt_one_gated``: the same bracket
        and solve as ``gate_one``'s fast path and ``_solve_one``); readings that do not share a point go
        through :meth:`gate_solve`.
        """
        one = self._one_gated
        if one is not None:
            r = one(yv, s)
            if r is not None:
                return r[0], r[1], r[2], r[3], self._all_valid, self._flags_all_used
        return self.gate_solve(yv, s, self._all_valid, 0)

    # ------------------------------------------------------------------ hooks
    def _solve_batch(self, y, s, used, lo, hi):  # pragma: no cover - abstract
        """Return ``(w, lo, hi, loglik[, extra])`` for samples with >= 1 used reading."""
        raise NotImplementedError

    def _solve_one(self, y, s, used, lo, hi):
        """One sample; default: the batch solver on a 1-row batch."""
        r = self._solve_batch(np.array([y], float), np.array([s], float), np.array([used]),
                              np.array([lo]), np.array([hi]))
        return float(r[0][0]), float(r[1][0]), float(r[2][0]), float(r[3][0])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self.names)})"
