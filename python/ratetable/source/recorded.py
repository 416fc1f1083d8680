"""A recorded run as a table source: the frames of a run folder, played back period by period.

:class:`RecordedTable` (``[source] kind = "recorded"``) reads the frames a
run recorded (:mod:`ratetable.runfolder`, also a folder cut short by a
crash, up to its last complete chunk) and hands them to the loop as the
live table did: the same channels, units and values, bit for bit.  Commands
are accepted and ignored: the motion is what was recorded.  So the same
config run on an FMU table and on its recording gives the same estimates
(``ratetable replay``; tests/source/test_recorded.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from ratetable.errors import ConfigError
from ratetable.runfolder import RunFolder
from ratetable.source.base import Channel, FrameBlock, TableSource

__all__ = ["RecordedTable"]


class RecordedTable(TableSource):
    """Frames of a run folder as a table source.

    Parameters
    ----------
    run_dir : a run folder written by a run (``meta.json``, ``frames.arrows``).
    """

    kind = "recorded"

    def __init__(self, run_dir: str | Path):
        super().__init__()
        self.folder = RunFolder(run_dir)
        meta = self.folder.meta
        src = meta.get("source") or {}
        chans = src.get("channels")
        if not chans:
            raise ConfigError(f"{self.folder.path}: meta.json declares no source channels to play back")
        cols = set(self.folder.columns)
        missing = [c["name"] for c in chans if c["name"] not in cols]
        if missing:
            raise ConfigError(f"{self.folder.path}: channels {missing} are declared but not recorded")
        self.channels = tuple(Channel(c["name"], c["unit"], c.get("description", ""), c["kind"]) for c in chans)
        self._props = {k: float(v) for k, v in (src.get("plant_parameters") or {}).items()}
        self._w0 = float(src.get("initial_rate", 0.0))
        self.rate_hz = float((meta.get("loop") or {}).get("rate_hz", 0.0))
        self.recorded_source = src.get("kind")
        self._it = None
        self._buf: dict[str, np.ndarray] = {}
        self._pos = 0
        self._k = 0

    @property
    def properties(self) -> Mapping[str, float]:
        """The recorded table's parameters (for a recorded simulation: the FMU's, draws included)."""
        return dict(self._props)

    @property
    def initial_rate(self) -> float:
        return self._w0

    def available(self) -> int:
        """Frames readable in the folder now."""
        return self.folder.rows

    def describe(self) -> dict:
        d = super().describe()
        d.update({"recording": str(self.folder.path), "recording_state": self.folder.state,
                  "recorded_source": self.recorded_source, "plant_parameters": self.properties,
                  "initial_rate": self._w0})
        return d

    def _open(self, dt: float, n: int | None) -> None:
        if self.rate_hz and abs(dt * self.rate_hz - 1.0) > 1e-9:
            raise ConfigError(f"{self.folder.path}: recorded at {self.rate_hz:g} Hz; the loop asks for "
                              f"{1.0 / dt:g} Hz")
        have = self.available()
        if n is not None and n > have:
            raise ConfigError(f"{self.folder.path}: {have} frames recorded ({self.folder.state}); the run asks for "
                              f"{n} (at most {have * dt:g} s)")
        self._names = ("t",) + self.names()
        self._it = self.folder.batches()
        self._buf = {}
        self._pos = 0
        self._k = 0
        self._bound = None
        self._leftover = (0, None)

    def _take(self, m: int) -> np.ndarray:
        """The next ``m`` recorded frames as rows ``(m, 1 + channels)``."""
        out = np.empty((m, len(self._names)))
        got = 0
        while got < m:
            if not self._buf or self._pos >= len(self._buf["t"]):
                try:
                    self._buf = next(self._it)
                except StopIteration:
                    raise ConfigError(f"{self.folder.path}: the recording ends after {self._k + got} frames") \
                        from None
                self._pos = 0
            take = min(m - got, len(self._buf["t"]) - self._pos)
            for j, c in enumerate(self._names):
                out[got:got + take, j] = self._buf[c][self._pos:self._pos + take]
            got += take
            self._pos += take
        return out

    def _read(self, block: FrameBlock, i: int) -> None:
        if block is not self._bound:
            if block.names != self._names:
                raise ConfigError("frame block was made for other channels than this recording's")
            if block.k0 != self._k:
                raise ConfigError(f"frame block starts at sample {block.k0}; the next recorded frame is {self._k}")
            m = min(block.rows, (self.n_planned or block.rows) - block.k0)
            # frames taken for the previous block but not used (it ended early) come first
            k_prev, rows_prev = self._leftover
            reuse = rows_prev[block.k0 - k_prev:] if rows_prev is not None and k_prev <= block.k0 \
                else np.empty((0, len(self._names)))
            reuse = reuse[:m]
            block.data[:len(reuse)] = reuse
            if m > len(reuse):
                block.data[len(reuse):m] = self._take(m - len(reuse))
            self._leftover = (block.k0, block.data[:m].copy())
            self._bound = block
        if block.k0 + i != self._k:
            raise ConfigError(f"row {i} of a block starting at sample {block.k0} is not the next frame {self._k}")

    def _write(self, v_cmd: float) -> None:
        self._k += 1  # the command is accepted; the motion is what was recorded

    def _stop(self) -> None:
        self._it = None
        self._buf = {}

    def __repr__(self) -> str:
        return f"RecordedTable({self.folder.path}, state={self.state})"
