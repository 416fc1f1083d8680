"""Rate references: piecewise-linear segment schedules and profile CSV files.

Both are callables ``w_ref(t) -> rad/s`` (SI inside; config files give
deg/s, converted by :mod:`ratetable.config`).  A profile also provides the
feedforward voltage ``v_ff(t)``.

Profile CSV (written by ``ratetable profile``; format and reader:
:mod:`ratetable.profiles.profile`, docs/profiles.md): comment lines starting
with ``#``, then the header ``t,phi_ref,w_ref,a_ref,v_ff`` (units s, rad,
rad/s, rad/s2, V), then rows with strictly increasing ``t``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ratetable.errors import ConfigError

__all__ = ["Segment", "SegmentSchedule", "ProfileReference"]


@dataclass(frozen=True)
class Segment:
    """One piece of a schedule.

    kind : ``"ramp"`` (linear from the previous rate to ``w_end``) or
        ``"hold"`` (constant ``w_end``; a step if it differs from the previous rate).
    duration : [s], > 0.
    w_end : rate at the end of the segment [rad/s].
    label : name used in reports.
    """

    kind: str
    duration: float
    w_end: float
    label: str = ""


class SegmentSchedule:
    """``w_ref(t)`` from consecutive segments starting at rate ``w_start`` [rad/s].

    After the last segment the final rate holds.
    """

    def __init__(self, segments: Sequence[Segment], w_start: float = 0.0):
        if not segments:
            raise ConfigError("a segment schedule needs at least one segment")
        self.segments = list(segments)
        self.w_start = float(w_start)
        t, w = 0.0, self.w_start
        # breakpoints (t_j, w_j) of the piecewise-linear reference; a step is
        # two breakpoints at the same time
        self._t = [0.0]
        self._w = [w]
        self.starts: list[float] = []
        for s in self.segments:
            if s.kind not in ("ramp", "hold"):
                raise ConfigError(f"segment kind must be 'ramp' or 'hold', got {s.kind!r}")
            if not (s.duration > 0 and math.isfinite(s.duration)):
                raise ConfigError(f"segment duration must be > 0 s, got {s.duration!r}")
            self.starts.append(t)
            if s.kind == "hold" and s.w_end != w:
                self._t.append(t)
                self._w.append(s.w_end)
            t += s.duration
            w = s.w_end
            self._t.append(t)
            self._w.append(w)
        self.duration = t

    def __call__(self, t: float) -> float:
        # right-continuous: at a step time the new value applies
        j = bisect.bisect_right(self._t, t)
        if j >= len(self._t):
            return self._w[-1]
        if j == 0:
            return self._w[0]
        t0, t1 = self._t[j - 1], self._t[j]
        w0, w1 = self._w[j - 1], self._w[j]
        # w = w0 + (w1 - w0) (t - t0) / (t1 - t0)
        return w0 + (w1 - w0) * (t - t0) / (t1 - t0)

    def rates(self, t: np.ndarray) -> np.ndarray:
        """``w_ref`` at each of the times ``t`` [s]: :meth:`__call__` vectorised, value for value."""
        t = np.asarray(t, dtype=float)
        T, W = np.asarray(self._t), np.asarray(self._w)
        j = np.searchsorted(T, t, side="right")  # bisect_right
        out = np.where(j >= len(T), W[-1], W[0])
        mid = (j > 0) & (j < len(T))
        jm = j[mid]
        t0, t1, w0, w1 = T[jm - 1], T[jm], W[jm - 1], W[jm]
        out[mid] = w0 + (w1 - w0) * (t[mid] - t0) / (t1 - t0)
        return out

    def segment_index(self, t: np.ndarray) -> np.ndarray:
        """Index of the segment containing each time (times past the end: last)."""
        idx = np.searchsorted(np.asarray(self.starts), np.asarray(t), side="right") - 1
        return np.clip(idx, 0, len(self.segments) - 1)

    @property
    def labels(self) -> list[str]:
        return [s.label or f"{i + 1}:{s.kind}" for i, s in enumerate(self.segments)]


class ProfileReference:
    """Reference angle, rate, acceleration and feed-forward of a profile, per loop step in plain floats.

    The interpolation of :class:`ratetable.profiles.Profile` (the CSV format's
    definition), value for value: ``phi_ref`` by cubic Hermite with slopes
    ``w_ref``, ``w_ref`` by cubic Hermite with slopes ``a_ref``, ``a_ref`` and
    ``v_ff`` linearly; before the first node the first values hold (the angle
    advancing at the first rate), after the last the rate and ``v_ff`` hold,
    ``a_ref`` is 0 and the angle advances at the last rate.  Without ``a_ref``
    the rate is linear between nodes (``a_ref`` its slope); without ``phi_ref``
    the node angles are the exact integral of that rate interpolant from 0.

    :meth:`sample` gives all four (what :mod:`ratetable.control.controllers`
    reads); ``__call__`` is ``w_ref(t)`` and :meth:`feedforward` ``v_ff(t)``.

    Parameters
    ----------
    t, w_ref, v_ff, a_ref, phi_ref : arrays of equal length [s], [rad/s], [V], [rad/s^2], [rad];
        ``t`` increasing.
    """

    def __init__(self, t, w_ref, v_ff=None, *, a_ref=None, phi_ref=None, source: str = ""):
        self.t = np.asarray(t, dtype=float)
        self.w_ref = np.asarray(w_ref, dtype=float)
        self.v_ff = np.zeros_like(self.t) if v_ff is None else np.asarray(v_ff, dtype=float)
        self.a_ref = None if a_ref is None else np.asarray(a_ref, dtype=float)
        phi = None if phi_ref is None else np.asarray(phi_ref, dtype=float)
        if not (self.t.shape == self.w_ref.shape == self.v_ff.shape) or any(
                x is not None and x.shape != self.t.shape for x in (self.a_ref, phi)):
            raise ConfigError(f"{source or 'profile'}: t, w_ref, v_ff (and a_ref, phi_ref) must have the same length")
        if phi is None:
            h = np.diff(self.t)
            # int_{t_j}^{t_j+1} w dt = h (w_j + w_j+1) / 2 [+ h^2 (a_j - a_j+1) / 12 for the Hermite rate]
            step = 0.5 * h * (self.w_ref[:-1] + self.w_ref[1:])
            if self.a_ref is not None:
                step += h * h * (self.a_ref[:-1] - self.a_ref[1:]) / 12.0
            phi = np.concatenate([[0.0], np.cumsum(step)])
        self.phi_ref = phi
        self.source = source
        self.duration = float(self.t[-1])
        self._tl, self._wl, self._vl = self.t.tolist(), self.w_ref.tolist(), self.v_ff.tolist()
        self._pl = self.phi_ref.tolist()
        self._al = None if self.a_ref is None else self.a_ref.tolist()
        from ratetable.profiles.profile import hermite  # the format's own interpolation (not at import: casadi)

        self._hermite = hermite

    @classmethod
    def from_csv(cls, path: str | Path) -> "ProfileReference":
        """Read a profile CSV with :meth:`ratetable.profiles.Profile.from_csv` (the one reader of the format)."""
        from ratetable.profiles.profile import Profile

        prof = Profile.from_csv(path)
        if prof.t[0] != 0.0:
            raise ConfigError(f"{path}: a run's profile must start at t = 0, starts at {float(prof.t[0])!r}")
        return cls(prof.t, prof.w_ref, prof.v_ff, a_ref=prof.a_ref, phi_ref=prof.phi_ref, source=str(path))

    def _segment(self, t: float) -> int:
        """Index j of the interval [t_j, t_j+1] holding t; -1 before the start, n-1 after the end."""
        return bisect.bisect_right(self._tl, t) - 1

    def sample(self, t: float) -> tuple[float, float, float, float]:
        """``(phi_ref, w_ref, a_ref, v_ff)`` at ``t`` [s] (rad, rad/s, rad/s^2, V)."""
        j = self._segment(t)
        tl, wl, pl, vl, al = self._tl, self._wl, self._pl, self._vl, self._al
        if j < 0:
            return pl[0] + wl[0] * (t - tl[0]), wl[0], (al[0] if al is not None else 0.0), vl[0]
        n = len(tl)
        if j >= n - 1:
            if t > tl[-1]:
                return pl[-1] + wl[-1] * (t - tl[-1]), wl[-1], 0.0, vl[-1]
            j = n - 2  # t at the last node: the end of the last interval (as Profile)
        t0, t1 = tl[j], tl[j + 1]
        s = (t - t0) / (t1 - t0)
        phi = self._hermite(t, t0, t1, pl[j], pl[j + 1], wl[j], wl[j + 1])
        if al is None:
            a = (wl[j + 1] - wl[j]) / (t1 - t0)
            w = (1 - s) * wl[j] + s * wl[j + 1]
        else:
            a = (1 - s) * al[j] + s * al[j + 1]
            w = self._hermite(t, t0, t1, wl[j], wl[j + 1], al[j], al[j + 1])
        return phi, w, a, (1 - s) * vl[j] + s * vl[j + 1]

    def samples(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample` at each of the times ``t`` [s], vectorised (the same expressions elementwise)."""
        t = np.asarray(t, dtype=float)
        tl, wl, pl, vl, al = self.t, self.w_ref, self.phi_ref, self.v_ff, self.a_ref
        n = len(tl)
        j = np.searchsorted(tl, t, side="right") - 1
        before, after = j < 0, (j >= n - 1) & (t > tl[-1])
        jj = np.clip(j, 0, n - 2)  # t at the last node: the end of the last interval
        t0, t1 = tl[jj], tl[jj + 1]
        s = (t - t0) / (t1 - t0)
        phi = self._hermite(t, t0, t1, pl[jj], pl[jj + 1], wl[jj], wl[jj + 1])
        if al is None:
            a = (wl[jj + 1] - wl[jj]) / (t1 - t0)
            w = (1 - s) * wl[jj] + s * wl[jj + 1]
        else:
            a = (1 - s) * al[jj] + s * al[jj + 1]
            w = self._hermite(t, t0, t1, wl[jj], wl[jj + 1], al[jj], al[jj + 1])
        v = (1 - s) * vl[jj] + s * vl[jj + 1]
        phi = np.where(before, pl[0] + wl[0] * (t - tl[0]), np.where(after, pl[-1] + wl[-1] * (t - tl[-1]), phi))
        w = np.where(before, wl[0], np.where(after, wl[-1], w))
        a = np.where(before, al[0] if al is not None else 0.0, np.where(after, 0.0, a))
        v = np.where(before, vl[0], np.where(after, vl[-1], v))
        return phi, w, a, v

    def __call__(self, t: float) -> float:
        """Reference rate w_ref(t) [rad/s]."""
        return self.sample(t)[1]

    def feedforward(self, t: float) -> float:
        """Feedforward voltage v_ff(t) [V]."""
        return self.sample(t)[3]
