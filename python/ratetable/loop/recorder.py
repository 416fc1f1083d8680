"""The recording of one closed-loop run and its CSV format.

One row per sample ``k`` (``t_k = k dt``): the inputs applied (``v_cmd``,
``tau_dist`` held from ``t_k`` to ``t_{k+1}``; noise inputs set at ``t_k``), the
FMU outputs read at ``t_k`` after the noise inputs were set, the reference
and, if a rate estimator is in the loop, its estimate.  Units as the source
declared its channels (SI; accelerometer readings in g are dimensionless,
unit ``1``, as in the FMU), :data:`UNITS` for the columns of ratetable's own
table.  The state at the end of the last period
(``t_n``) is kept in :attr:`Recording.final_state`.

CSV: ``#`` comment lines (``# key: value`` metadata, then ``# units: ...``),
a header line, and one row per sample written with ``%.17g`` (round-trips
exactly).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ratetable.errors import ConfigError

__all__ = ["Recording", "MemorySink", "export_csv", "UNITS", "COLUMNS"]

#: Unit of every recorded column.
UNITS = {
    "t": "s", "w_ref": "rad/s", "v_cmd": "V", "tau_dist": "N.m",
    "n_enc": "rad", "n_gyro": "rad/s", "n_at": "1", "n_ac": "1",
    "phi": "rad", "w": "rad/s", "a": "rad/s2", "i_motor": "A",
    "enc_phi": "rad", "gyro_w": "rad/s", "acc_t": "1", "acc_c": "1",
    "w_est": "rad/s", "phi_est": "rad", "segment": "1",
}
#: Column order of the CSV (``w_est``, ``phi_est`` only when present).
COLUMNS = tuple(UNITS)


@dataclass
class Recording:
    """Recorded signals of one run.

    Attributes
    ----------
    signals : column name -> array of shape (n,).
    final_state : state names -> value at t_n = n dt (a simulated table's; empty otherwise).
    meta : source, rates, timings (JSON-serialisable).
    units : column name -> unit (default: :data:`UNITS`).
    """

    signals: dict[str, np.ndarray]
    final_state: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    def unit(self, name: str) -> str:
        """Unit of a column (declared, else :data:`UNITS`, else ``"?"``)."""
        return self.units.get(name) or UNITS.get(name, "?")

    def has(self, name: str) -> bool:
        """True when the recording has column ``name`` (e.g. the truth ``w``, only in simulations)."""
        return name in self.signals

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no recorded signal {name!r}; have {', '.join(self.signals)}") from None

    @property
    def t(self) -> np.ndarray:
        return self.signals["t"]

    def __len__(self) -> int:
        return len(self.signals["t"])

    @property
    def columns(self) -> list[str]:
        return [c for c in COLUMNS if c in self.signals] + [c for c in self.signals if c not in UNITS]

    def to_csv(self, path: str | Path) -> Path:
        """Write the CSV described in the module docstring."""
        path = Path(path)
        cols = self.columns
        data = np.column_stack([np.asarray(self.signals[c], dtype=float) for c in cols])
        head = ["ratetable closed-loop recording (one row per sample; see docs/closed_loop.md)"]
        head += [f"{k}: {json.dumps(v)}" for k, v in self.meta.items()]
        head.append("final_state: " + json.dumps(self.final_state))
        head.append("units: " + ",".join(self.unit(c) for c in cols))
        with open(path, "w") as fh:
            for h in head:
                fh.write(f"# {h}\n")
            fh.write(",".join(cols) + "\n")
            np.savetxt(fh, data, delimiter=",", fmt="%.17g")
        return path

    @classmethod
    def from_csv(cls, path: str | Path) -> "Recording":
        """Read a CSV written by :meth:`to_csv`."""
        path = Path(path)
        meta: dict = {}
        final: dict = {}
        units_line: list[str] = []
        header = None
        n_comment = 0
        with open(path) as fh:
            for line in fh:
                if line.startswith("#"):
                    n_comment += 1
                    body = line[1:].strip()
                    key, sep, val = body.partition(": ")
                    if sep and key == "final_state":
                        final = json.loads(val)
                    elif sep and key == "units":
                        units_line = val.split(",")
                    elif sep:
                        try:
                            meta[key] = json.loads(val)
                        except json.JSONDecodeError:
                            raise ConfigError(f"{path}:{n_comment}: metadata {key!r} is not JSON: {val!r}") from None
                    continue
                header = line.strip().split(",")
                break
        if header is None:
            raise ConfigError(f"{path}: no header line in the recording")
        try:
            data = np.loadtxt(path, delimiter=",", skiprows=n_comment + 1, ndmin=2)
        except ValueError as exc:  # a row cut short (the writer was killed) or not numbers
            raise ConfigError(f"{path}: not a complete recording: {str(exc)[:200]}") from None
        if data.shape[1] != len(header):
            raise ConfigError(f"{path}: {data.shape[1]} values per row but {len(header)} columns in the header")
        n_meta = meta.get("n_steps")
        if isinstance(n_meta, int) and data.shape[0] != n_meta:
            raise ConfigError(f"{path}: {data.shape[0]} rows but its metadata says n_steps: {n_meta}; the file is "
                              f"truncated (read the run folder's frames.arrows for what was recorded)")
        units = dict(zip(header, units_line)) if len(units_line) == len(header) else {}
        return cls({c: data[:, j] for j, c in enumerate(header)}, final, meta, units)


class MemorySink:
    """The loop's chunks kept in memory, as one :class:`Recording` (for library use and tests; a run
    folder, :class:`~ratetable.runfolder.RunRecorder`, keeps memory flat instead)."""

    def __init__(self) -> None:
        self._parts: list[list[np.ndarray]] = []
        self.state = "new"

    def begin(self, columns, info=None) -> None:
        self.columns = [c for c, _ in columns]
        self.units = {c: u for c, u in columns}
        self.info = dict(info or {})
        self.state = "running"

    def append(self, arrays) -> None:
        self._parts.append([np.array(a, dtype=float) for a in arrays])

    def event(self, kind: str, t=None, **data) -> None:
        self.info.setdefault("events", []).append({"kind": kind, "t": t, **data})

    def close(self, state: str = "complete", **info) -> None:
        self.state = state
        self._final = info.get("final_state", {})
        self._meta = dict(info.get("run", {}))

    def result(self) -> Recording:
        cols = self.columns
        signals = {c: (np.concatenate([p[j] for p in self._parts]) if self._parts else np.empty(0))
                   for j, c in enumerate(cols)}
        return Recording(signals, dict(self._final), dict(self._meta), units=dict(self.units))


def export_csv(folder, path: str | Path, *, columns=None, extra=None, progress=None) -> Path:
    """Write a run folder's frames as a ``recording.csv`` (format above), chunk by chunk.

    Parameters
    ----------
    folder : :class:`~ratetable.runfolder.RunFolder`.
    path : the CSV (written to ``<path>.part`` and renamed when complete, so a CSV is never half).
    extra : optional ``{name: (unit, function(batch) -> array)}`` columns (e.g. the segment index).
    progress : optional callable ``(rows_done)`` after each chunk.
    """
    path = Path(path)
    st = folder.status
    meta = dict(st.get("run", {}))
    units = folder.units
    cols = list(columns or folder.columns)
    extra = dict(extra or {})
    order = [c for c in COLUMNS if c in cols or c in extra] + [c for c in cols if c not in UNITS] \
        + [c for c in extra if c not in UNITS]
    head = ["ratetable closed-loop recording (one row per sample; see docs/closed_loop.md)"]
    head += [f"{k}: {json.dumps(v)}" for k, v in meta.items()]
    head.append("final_state: " + json.dumps(st.get("final_state", {})))
    head.append("units: " + ",".join(units.get(c) or (extra[c][0] if c in extra else UNITS.get(c, "?"))
                                      for c in order))
    tmp = path.with_name(path.name + ".part")
    done = 0
    with open(tmp, "w") as fh:
        for h in head:
            fh.write(f"# {h}\n")
        fh.write(",".join(order) + "\n")
        for b in folder.batches():
            for name, (_, fn) in extra.items():
                b[name] = fn(b)
            np.savetxt(fh, np.column_stack([b[c] for c in order]), delimiter=",", fmt="%.17g")
            done += len(b["t"])
            if progress is not None:
                progress(done)
    tmp.replace(path)
    return path
