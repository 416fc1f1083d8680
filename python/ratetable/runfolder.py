"""The run folder as a stream: written while the run goes, readable after any end.

Every run (simulated, recorded, remote) writes its folder through a
:class:`RunRecorder`, created when the run starts:

=================  ==========================================================
``meta.json``      written first: resolved config, package and FMU versions
                   and hash, seeds, the source's description and its
                   channel list with units, the recorded columns
``frames.arrows``  the frames, the reference, the command and the estimate,
                   one Arrow IPC *stream* record batch per chunk (about one
                   second of table time), written as the run goes
``events.jsonl``   one JSON object per line: limit hits, gaps, faults, the
                   interrupt; appended as they happen
``status.json``    ``state``: ``running`` while the run goes, then
                   ``complete``, ``interrupted`` or ``failed``, with the rows
                   written, the rows planned and the final state; replaced
                   atomically (write, then rename)
=================  ==========================================================

Why Arrow IPC stream: columnar float64 with the schema (names, units as
field metadata) in the file itself; appendable batch by batch with no
footer, so a file cut short by a crash is readable up to its last complete
batch; read directly by pyarrow (``pyarrow.ipc.open_stream``) and from there
pandas and polars; writing a batch of 1000 rows costs about 0.1 µs per row,
against ~14 µs per row for a ``%.17g`` CSV line.  The CSV export
(``recording.csv``) is made at the end from the stream, in chunks.

A folder whose status says ``running`` but whose writer is gone (``kill -9``,
power loss) reads as ``incomplete``, never as complete; its frames are there
up to the last batch written (the writer hands each batch to the operating
system when it is full, so at most one chunk -- about a second -- is lost).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import numpy as np

from ratetable.errors import ConfigError, RateTableError

__all__ = ["RunRecorder", "RunFolder", "FRAMES", "META", "STATUS", "EVENTS", "STATES"]

FRAMES, META, STATUS, EVENTS = "frames.arrows", "meta.json", "status.json", "events.jsonl"
#: Final states of a run folder (``running`` while it is written; ``incomplete``: the writer died).
STATES = ("running", "complete", "interrupted", "failed", "incomplete")


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _write_atomic(path: Path, text: str, durable: bool = True) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (a reader never sees half a file);
    ``durable``: fsync first (the metadata and the final status; a progress update need not survive a
    power loss, and fsync costs milliseconds)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)


class RunRecorder:
    """Streaming writer of one run folder.

    Parameters
    ----------
    run_dir : the folder (created if missing; must not hold a previous run).
    meta : what is known before the run (config, versions, seeds, ...); JSON-serialisable.

    Use: :meth:`begin` with the columns once the source is open, :meth:`append`
    per chunk, :meth:`event` any time, :meth:`close` with the final state.
    """

    def __init__(self, run_dir: str | Path, meta: Mapping | None = None):
        self.dir = Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        if (self.dir / STATUS).exists():
            raise ConfigError(f"{self.dir}: already holds a run ({STATUS}); choose another folder")
        self.meta = dict(meta or {})
        self.rows = 0
        self.state = "new"
        self._writer = None
        self._events = None
        self._sink = None
        self._t_flush = time.monotonic()
        self._status({"state": "running", "pid": os.getpid(), "started": _now(), "rows": 0})

    # -- files ---------------------------------------------------------------------------
    def _status(self, d: dict, durable: bool = True) -> None:
        _write_atomic(self.dir / STATUS, json.dumps(_json_safe(d), indent=2) + "\n", durable)

    def begin(self, columns: Sequence[tuple[str, str]], info: Mapping | None = None) -> None:
        """Write ``meta.json`` (with ``info``, e.g. the source's description) and open the frame stream.

        ``columns`` is ``[(name, unit), ...]`` in the order :meth:`append` gives them.
        """
        import pyarrow as pa

        self.columns = [str(c) for c, _ in columns]
        units = {str(c): str(u) for c, u in columns}
        meta = dict(self.meta)
        meta.update(info or {})
        meta["columns"] = [{"name": c, "unit": units[c]} for c in self.columns]
        meta["format"] = {"frames": f"{FRAMES}: Arrow IPC stream, float64 columns, one batch per chunk",
                          "events": f"{EVENTS}: JSON lines", "status": STATUS}
        _write_atomic(self.dir / META, json.dumps(_json_safe(meta), indent=2) + "\n")
        self.meta = meta
        self._schema = pa.schema([pa.field(c, pa.float64(), metadata={"unit": units[c]}) for c in self.columns],
                                 metadata={"ratetable": "run frames"})
        self._sink = open(self.dir / FRAMES, "wb")
        self._writer = pa.ipc.new_stream(self._sink, self._schema)
        self._events = open(self.dir / EVENTS, "a")
        self.state = "running"

    def append(self, arrays: Sequence[np.ndarray]) -> None:
        """One chunk: ``arrays`` in :attr:`columns` order, equal lengths; handed to the OS at once."""
        import pyarrow as pa

        n = len(arrays[0])
        if n == 0:
            return
        batch = pa.RecordBatch.from_arrays([pa.array(np.ascontiguousarray(a, dtype=float)) for a in arrays],
                                           schema=self._schema)
        self._writer.write_batch(batch)
        self._sink.flush()
        self.rows += n
        now = time.monotonic()
        if now - self._t_flush >= 1.0:  # rows so far, for a reader while the run goes (cheap: once a second)
            self._t_flush = now
            self._status({"state": "running", "pid": os.getpid(), "rows": self.rows, "updated": _now()},
                         durable=False)

    def event(self, kind: str, t: float | None = None, **data) -> None:
        """Append one event (``kind``, table time ``t`` [s], any JSON data) and flush it."""
        if self._events is None:
            self._events = open(self.dir / EVENTS, "a")
        rec = {"kind": kind, "t": t, "wall": _now(), **data}
        self._events.write(json.dumps(_json_safe(rec)) + "\n")
        self._events.flush()

    def result(self) -> "RunFolder":
        """The folder, for reading back."""
        return RunFolder(self.dir)

    def close(self, state: str = "complete", **info) -> None:
        """End the stream and write the final status (``complete``, ``interrupted`` or ``failed``)."""
        if state not in STATES[1:4]:
            raise ConfigError(f"run state must be one of {STATES[1:4]}, got {state!r}")
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._sink is not None:
            self._sink.close()
            self._sink = None
        if self._events is not None:
            self._events.close()
            self._events = None
        self.state = state
        self._status({"state": state, "pid": os.getpid(), "rows": self.rows, "ended": _now(), **info})


@dataclass
class RunFolder:
    """Reader of a run folder written by :class:`RunRecorder` (complete or not)."""

    path: Path

    def __post_init__(self):
        self.path = Path(self.path)
        if not (self.path / META).is_file():
            raise ConfigError(f"{self.path}: not a run folder (no {META})")

    @property
    def meta(self) -> dict:
        return json.loads((self.path / META).read_text())

    @property
    def status(self) -> dict:
        p = self.path / STATUS
        return json.loads(p.read_text()) if p.is_file() else {"state": "incomplete"}

    @property
    def state(self) -> str:
        """``complete``, ``interrupted``, ``failed``, ``running`` (writer alive) or ``incomplete``."""
        st = self.status
        s = st.get("state", "incomplete")
        if s == "running":
            pid = st.get("pid")
            alive = pid == os.getpid()
            if isinstance(pid, int) and not alive:
                try:
                    os.kill(pid, 0)  # signal 0: does the writer still exist?
                    alive = True
                except OSError:
                    alive = False
            return "running" if alive else "incomplete"
        return s if s in STATES else "incomplete"

    @property
    def columns(self) -> list[str]:
        return [c["name"] for c in self.meta["columns"]]

    @property
    def units(self) -> dict[str, str]:
        return {c["name"]: c["unit"] for c in self.meta["columns"]}

    def batches(self) -> Iterator[dict[str, np.ndarray]]:
        """The frames chunk by chunk (``{column: array}``), up to the last complete batch."""
        import pyarrow as pa

        path = self.path / FRAMES
        if not path.is_file():
            return
        # a plain file, not a memory map: mapped pages would count as the reader's memory, growing with the run
        with pa.OSFile(str(path), "rb") as src:
            try:
                reader = pa.ipc.open_stream(src)
            except (pa.ArrowInvalid, OSError):
                return  # not even a schema written: no frames
            while True:
                try:
                    b = reader.read_next_batch()
                except StopIteration:
                    return
                except (pa.ArrowInvalid, OSError):
                    return  # a batch cut short by a crash: the frames end at the last complete one
                yield {name: b.column(j).to_numpy(zero_copy_only=False) for j, name in enumerate(b.schema.names)}

    @property
    def rows(self) -> int:
        """Frames readable now."""
        return sum(len(b["t"]) for b in self.batches())

    def events(self) -> list[dict]:
        p = self.path / EVENTS
        if not p.is_file():
            return []
        out = []
        for line in p.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line cut short by a crash
        return out

    def recording(self, columns: Sequence[str] | None = None):
        """All readable frames as a :class:`~ratetable.loop.recorder.Recording` (memory: the whole run)."""
        from ratetable.loop.recorder import Recording

        cols = list(columns) if columns is not None else self.columns
        parts: dict[str, list[np.ndarray]] = {c: [] for c in cols}
        for b in self.batches():
            for c in cols:
                parts[c].append(b[c])
        signals = {c: (np.concatenate(v) if v else np.empty(0)) for c, v in parts.items()}
        st = self.status
        meta = dict(self.meta.get("run", {}))
        meta.update({"state": self.state, "rows": len(signals[cols[0]]) if cols else 0})
        return Recording(signals, st.get("final_state", {}), meta, units={c: self.units.get(c, "?") for c in cols})

    def check_complete(self) -> None:
        """Raise unless the run ended normally and every planned frame is there."""
        st, state = self.status, self.state
        if state != "complete":
            raise RateTableError(f"{self.path}: the run is {state} ({self.rows} frames readable); "
                                 f"not a complete run")
        rows = self.rows
        if rows != st.get("rows") or (st.get("planned") is not None and rows != st["planned"]):
            raise RateTableError(f"{self.path}: {rows} frames readable but the status says {st.get('rows')} "
                                 f"written of {st.get('planned')} planned")
