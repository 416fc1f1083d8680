"""A table controller over the network as a table source: ``[source] kind = "remote"`` (docs/protocol.md).

:class:`RemoteTable` drives a table (or ``ratetable emulate``) through :class:`ratetable.hardware.TableDriver`
in **host loop** (``[source] loop = "host"``): each period the loop reads the table's data frame, runs our
estimator and controller on it, and the command goes back in a command frame that answers the frame's
sequence number.  Lifecycle:

============ =================================================================================================
configured   construction: connected; ``*IDN?``, channels (``SYST:CHAN?``), properties (``SYST:PROP?``) and
             loop rate (``SYST:RATE?``) read
inactive     ``open(dt, n)``: the loop period checked against the table's; ``*RST`` (table at rest, t = 0,
             clock armed), ``*CLS``, the data stream opened and its handshake checked; frame 0 readable
active       ``activate()``: ``:MODE:HOST`` (the table's clock starts); ``read`` gives frame ``k`` (its
             sequence number and sample index checked), ``write(v)`` answers it with a command frame
stopped      ``stop()``: ``:STOP`` (the table's own controller brings it to rest), stream closed
closed       the command connection closed
============ =================================================================================================

Link faults (docs/protocol.md, "Stream faults"): each frame is checked by its CRC-32, its sequence number and
its sample index ``k``.  A frame failing its CRC, a duplicate (a ``seq`` seen before) and a frame arriving
after a later one (reordered) are discarded, counted and recorded as ``link`` events (the bad frame's bytes
in hex); a sample whose frame never came intact is a *missing period*: its row holds the table time and NaN
readings, :meth:`read` returns False and the loop neither estimates nor commands on it (no bad frame reaches
fusion).  A stream the table closes, or no frame within the timeout, raises
:class:`~ratetable.errors.DriverError` naming what happened; the loop ends the run ``failed`` with the frames
before it recorded.  A table with a watchdog (``SYST:WATCHDOG?`` > 0) gets a heartbeat every quarter of the
watchdog's time (counted in frames, i.e. table time).
"""

from __future__ import annotations

import math
import time
from array import array

import numpy as np

from ratetable.errors import ConfigError, DriverError
from ratetable.hardware import protocol as P
from ratetable.hardware.driver import FrameCrcError, TableDriver
from ratetable.source.base import Channel, FrameBlock, TableSource

__all__ = ["RemoteTable", "TIMEOUT_S"]

#: Seconds any call to the table may take at most (a reply, a frame).
TIMEOUT_S = 5.0
#: Late-command periods kept per run, as 8-byte integers (160 kB at most; their count is always exact).
MAX_LATE_KEPT = 20000
#: Table time [s] a free-running host loop may fall behind the table before the run stops.  A host behind
#: by ``lag`` answers frames that old, and the table applies the newest command it has, so the loop closes
#: over that delay; a host slower than the table falls ever further behind and the loop goes unstable (seen
#: at load 6 on 2 cores, --speed 2: a 1 deg/s hold on the gyro ran away to the table's 720 deg/s rate limit
#: within 10 s).  The lag of frame k is ``speed * t_recv(k) - t(k)`` less the least of that over the frames so
#: far (the frame that came soonest after the table sent it); a steady lag of a few periods, what a loaded
#: host makes, is no harm and does not count.
MAX_LAG_S = 0.5
#: Link events kept per run (their counts are always exact).
MAX_EVENTS_KEPT = 10000
#: Histogram of the host's time per period (frame received -> command sent): bins of this width [s] ...
HOST_BIN_S = 1e-5
#: ... up to this many bins (the last one holds everything longer).
HOST_BINS = 10000


class RemoteTable(TableSource):
    """A table controller at ``address`` (``"HOST:PORT"``) as a table source.

    Parameters
    ----------
    address : ``"HOST:PORT"`` of the table (or of ``ratetable emulate``).
    loop : ``"host"``: we close the rate loop; ``"table"``: the table's own controller flies ``profile``
        (uploaded at :meth:`open`, started at :meth:`activate`), we read, fuse and record.
    profile : table loop: rows ``(t, phi_ref, w_ref, a_ref, v_ff)`` [SI] (docs/profiles.md).
    timeout : seconds per call at most.
    max_lag_s : host loop, free-running: the run stops when the host falls this far [s of table time]
        behind the table (:data:`MAX_LAG_S`); None: never.
    """

    kind = "remote"
    command = Channel("v_cmd", "V", "Amplifier command voltage (sent in the host loop's command frames)", "input")

    def __init__(self, address: str, *, loop: str = "host", timeout: float = TIMEOUT_S, profile=None,
                 max_lag_s: float | None = MAX_LAG_S):
        super().__init__()
        if max_lag_s is not None and not (isinstance(max_lag_s, (int, float)) and math.isfinite(max_lag_s)
                                          and max_lag_s > 0):
            raise ConfigError(f"max_lag_s must be a number > 0 [s] or None, got {max_lag_s!r}")
        self.max_lag_s = None if max_lag_s is None else float(max_lag_s)
        if loop not in ("host", "table"):
            raise ConfigError(f"remote table loop must be 'host' or 'table', got {loop!r}")
        if loop == "table" and (profile is None or len(profile) < 2):
            raise ConfigError("remote table loop 'table': the profile to upload (rows t, phi_ref, w_ref, a_ref, "
                              "v_ff; at least 2) is needed")
        self.loop = loop
        self.profile = [tuple(float(x) for x in r) for r in profile] if profile is not None else None
        self.driver = TableDriver(address, timeout=timeout).open()
        self.address = self.driver.address
        try:
            self.idn = self.driver.idn()
            chans = self.driver.channels()
            try:
                self.channels = tuple(Channel(c["name"], c["unit"], c.get("description", ""),
                                              c.get("kind", "reading")) for c in chans)
            except (KeyError, TypeError, AttributeError, ConfigError) as exc:
                raise DriverError(f"{self.address}: SYST:CHAN? announces channels this driver cannot read "
                                  f"({type(exc).__name__}: {exc}): {str(chans)[:200]}") from None
            self._properties = {k: float(v) for k, v in self.driver.properties().items()}
            self.table_rate = self.driver.rate()
        except BaseException:
            self.driver.close()
            raise
        if any(c.kind == "input" for c in self.channels):
            self.driver.close()
            raise DriverError(f"{self.address}: the table announces input channels; a table streams readings "
                              f"(and truth) only")
        self.stream = None
        self.frames = self.late = 0
        self.late_periods = array("q")  # compact: a list of ints costs 36 B each
        self._late_chunk, self._late_first = 0, []  # late commands since the last chunk, the first 100 of them
        self._off_min, self.max_lag = math.inf, 0.0  # host lag behind the table [s of table time]
        self._speed = 0.0
        self.status_seen = 0
        self.link = _zero_link()
        self._events: list[dict] = []

    @property
    def properties(self):
        return dict(self._properties)

    def describe(self) -> dict:
        d = super().describe()
        d.update({"address": self.address, "idn": self.idn, "loop": self.loop, "table_rate_hz": self.table_rate,
                  "protocol": P.VERSION, "frames": self.frames, "late_commands": self.late,
                  "status_bits_seen": sorted(n for n, b in P.STATUS.items() if self.status_seen & b),
                  "link": dict(self.link)})
        if getattr(self, "stop_error", None):
            d["stop_error"] = self.stop_error
        if getattr(self, "_host_hist", None) is not None and self._host_hist.sum():
            d["host_period_s"] = self.host_times()
        if self.stream is not None:
            d.update({"lockstep": self.stream.info.get("lockstep"), "speed": self.stream.info.get("speed")})
            if self._speed:
                d["host_lag_max_s"] = self.max_lag
        return d

    # -- lifecycle -------------------------------------------------------------------------------------
    def _open(self, dt: float, n: int | None) -> None:
        if abs(dt * self.table_rate - 1.0) > 1e-9:
            raise ConfigError(f"loop period {dt!r} s ({1.0 / dt:g} Hz) differs from the table's loop rate "
                              f"{self.table_rate:g} Hz ({self.address}); set [loop] rate = {self.table_rate:g}")
        drv = self.driver
        drv.write("*RST")
        drv.write("*CLS")
        if self.stream is not None:
            self.stream.close()
        self.stream = drv.open_stream()
        got = [(c["name"], c["unit"]) for c in self.stream.channels]
        if got != [(c.name, c.unit) for c in self.channels]:
            raise DriverError(f"{self.address}: the stream's handshake announces channels {got}, the table said "
                              f"{[(c.name, c.unit) for c in self.channels]}")
        self._cur = None
        self._k = 0
        self._seq = None
        self._late_chunk, self._late_first = 0, []  # late commands since the last chunk, the first 100 of them
        self._off_min, self.max_lag = math.inf, 0.0  # host lag behind the table [s of table time]
        info = self.stream.info
        # the lag is watched in a free-running host loop only (lockstep waits for us; table loop: no commands)
        self._speed = (float(info.get("speed") or 0.0) if self.loop == "host" and not info.get("lockstep")
                       else 0.0)
        self.stop_error = None
        self._host_hist = np.zeros(HOST_BINS, np.int64)
        self.last_host_s = math.nan  # the host's time in the last period written (its cmd_late, if any, is in
        #                              the next frame, which a run that ends there never reads)
        self.frames = self.late = 0
        self.late_periods = array("q")  # compact: a list of ints costs 36 B each
        self.status_seen = 0
        self.link = _zero_link()
        self._events = []
        self._missing: dict[int, int] = {}   # seq -> sample of frames not (yet) received intact
        self._pending = None                 # a frame received ahead of its period (the ones before it lost)
        self._last_k = None
        if self.loop == "table":  # the profile the table's own controller flies (:PROF:START at activate)
            drv.write("PROF:CLEAR")
            for r in self.profile:
                drv.write("PROF:LOAD " + ",".join(repr(x) for x in r))
        wd = float(drv.query("SYST:WATCHDOG?"))
        self.watchdog_s = wd
        self._hb_every = max(1, int(wd / (4 * dt))) if wd > 0 else 0

    def _activate(self) -> None:
        if self.loop == "host":
            # the table's clock starts with :MODE:HOST and frame 0 is due dt / speed later: no error-queue
            # round trip after it (that took up to 3.5 ms on a loaded host, and made frame 0's command late);
            # a refusal is the reply itself, and a fault the table latches later is in every frame's status
            self.driver.write("MODE:HOST", check_errors=False)
        else:
            self.driver.write("PROF:START")

    # -- the link ------------------------------------------------------------------------------------
    def _event(self, what: str, f=None, **data) -> None:
        self.link[what] += 1
        if len(self._events) < MAX_EVENTS_KEPT:
            ev = {"kind": "link", "fault": what, "t": f.t if f is not None else self._k * self.dt, **data}
            if f is not None:
                ev.update(seq=f.seq, k=f.k)
            self._events.append(ev)

    def _next_frame(self):
        """The next intact frame that is new on this stream (CRC failures, duplicates and late frames are
        discarded and recorded); its ``seq`` gaps recorded as missing."""
        st = self.stream
        for _ in range(1 << 20):  # bounded: each try consumes a frame (or raises on the timeout)
            try:
                f = st.receive()
            except FrameCrcError as exc:
                self._event("crc", raw=exc.raw.hex(), after_seq=self._seq)
                continue
            if self._seq is not None:
                d = (f.seq - self._seq) & 0xFFFFFFFF
                if d == 0 or d >= 1 << 31:  # not after the newest: a late (reordered) or a repeated frame
                    if f.seq in self._missing:
                        del self._missing[f.seq]
                        self._event("reordered", f, newest_seq=self._seq)
                    else:
                        self._event("duplicate", f, newest_seq=self._seq)
                    continue
                if d > 1:
                    for j in range(max(1, d - 4096), d):  # a late frame can only fill a recent gap
                        self._missing[(self._seq + j) & 0xFFFFFFFF] = f.k - d + j
                    self.link["skipped"] += d - 1
                    self._event("gap", f, missing=d - 1, first_missing_seq=(self._seq + 1) & 0xFFFFFFFF)
                if len(self._missing) > 4096:  # old gaps no late frame will fill any more
                    for key in list(self._missing)[:2048]:
                        del self._missing[key]
            self._seq, self._last_k = f.seq, f.k
            return f
        raise DriverError(f"{self.address}: no intact new frame in {1 << 20} frames received")

    def _receive(self):
        try:
            return self._next_frame()
        except DriverError as exc:
            raise self._lost(exc) from None

    def _lost(self, exc: DriverError) -> DriverError:
        """The data stream failed: the error says where (the last good frame) and what the link saw."""
        faults = {k: v for k, v in self.link.items() if v}
        return DriverError(f"{exc} [data stream: last frame seq {self._seq}, sample {self._last_k}; "
                           f"{self.frames} frames received; link faults {faults or 'none'}]")

    def _read(self, block: FrameBlock, i: int) -> bool:
        f = self._cur
        if f is None:
            f = self._pending if self._pending is not None else self._receive()
            self._pending = None
            if f.k < self._k:
                raise DriverError(f"{self.address}: frame seq {f.seq} holds table sample {f.k}, sample {self._k} "
                                  f"was expected: the table went back in time (reset by another client?)")
            if f.k > self._k:  # this period's frame was lost: a missing period, the frame waits for its own
                self._pending = f
                self.link["missing_periods"] += 1
                row = block.data[i]
                row[0] = self._k * self.dt
                row[1:1 + len(f.values)] = math.nan
                self._k += 1
                return False
            if f.status & (P.STATUS["fault"] | P.STATUS["estop"] | P.STATUS["interlock"] | P.STATUS["watchdog"]):
                bits = [n for n in ("fault", "estop", "interlock", "watchdog") if f.has(n)]
                errs = self.driver.errors()
                raise DriverError(f"{self.address}: the table reports {', '.join(bits)} at t = {f.t:.6g} s "
                                  f"(sample {f.k}); its errors: {errs or 'none'}")
            self._seq = f.seq
            self._cur = f
            self._t_recv = time.perf_counter()
            if self._speed:  # free-running host loop: how far behind the table is the host?
                off = self._speed * self._t_recv - f.t
                self._off_min = min(self._off_min, off)
                lag = off - self._off_min
                if lag > self.max_lag:
                    self.max_lag = lag
                    if self.max_lag_s is not None and lag > self.max_lag_s:
                        raise DriverError(
                            f"{self.address}: the host loop fell behind the table by {lag:.3g} s of table time "
                            f"({lag / self.dt:.0f} periods, at sample {f.k}; limit {self.max_lag_s:g} s): the "
                            f"table was flying the host's answers to frames that old. The run stops and the "
                            f"table is stopped; run at a lower --speed, in lockstep, or on a less loaded host")
            self.frames += 1
            if f.status & P.STATUS["cmd_late"]:
                self.late += 1
                if len(self.late_periods) < MAX_LATE_KEPT:
                    self.late_periods.append(f.k - 1)
                self._late_chunk += 1
                if len(self._late_first) < 100:
                    self._late_first.append(f.k - 1)
            self.status_seen |= f.status
            if self._hb_every and f.k % self._hb_every == 0:
                r = self.driver.ask("SYST:HEARTBEAT")
                if r != P.OK:
                    raise DriverError(f"{self.address}: SYST:HEARTBEAT -> {r[:80]!r}")
        row = block.data[i]
        row[0] = f.t
        row[1:1 + len(f.values)] = f.values
        return True

    def _write(self, v_cmd: float) -> None:
        f = self._cur
        if f is None:
            raise DriverError(f"{self.address}: a command before the frame it answers was read")
        if self.loop == "table":
            if self.stream.info.get("lockstep"):  # a tick: the table's period may run (v_cmd not applied)
                flags = P.CMD_FLAGS["no_command"]
            else:
                flags = None
        elif not math.isfinite(v_cmd):
            raise DriverError(f"{self.address}: the controller gave a non-finite command {v_cmd!r} at t = {f.t!r} s")
        else:
            flags = 0
        # the host's time ends when the command is handed to the socket: the send wakes the table's reader,
        # and the OS may well run it (and others) before this process returns from the call; a clock read
        # after the send put that wait, which the command did not, into the host's time
        t_cmd = time.perf_counter()
        try:
            if flags is not None:
                self.stream.send_command(f.seq, 0.0 if flags else v_cmd, flags)
        except DriverError as exc:
            raise self._lost(exc) from None
        self.last_host_s = t_cmd - self._t_recv
        j = int(self.last_host_s / HOST_BIN_S)
        self._host_hist[j if j < HOST_BINS else HOST_BINS - 1] += 1
        self._cur = None
        self._k += 1

    def _stop(self) -> None:
        # after a failed period the link may be gone: the run's own error is the one to raise, so a failed
        # :STOP is kept in describe()["stop_error"] (and the run's metadata) instead of replacing it
        try:
            self.driver.write("STOP")
        except DriverError as exc:
            self.stop_error = str(exc)
        finally:
            if self.stream is not None:
                self.stream.close()

    def host_times(self) -> dict:
        """Host time per period (frame received -> its command handed to the socket) [s]: p50, p99, max (bin
        upper edges)."""
        h = self._host_hist
        c = np.cumsum(h)
        n = int(c[-1])
        q = {p: float((np.searchsorted(c, p / 100 * n) + 1) * HOST_BIN_S) for p in (50, 99)}
        return {"p50": q[50], "p99": q[99], "max": float((np.flatnonzero(h)[-1] + 1) * HOST_BIN_S), "n": n}

    def periods_over(self, seconds: float) -> int:
        """Periods of the last run whose host time (frame received -> command handed to the socket) exceeded
        ``seconds`` for certain (the histogram bins that start at or beyond it)."""
        j = int(math.ceil(seconds / HOST_BIN_S))
        return int(self._host_hist[j:].sum()) if j < HOST_BINS else 0

    def chunk_events(self, block: FrameBlock, rows: int) -> list[dict]:
        """The chunk's link events (one per fault), and a ``late_command`` event per chunk in which the table
        applied a command late (free-running host loop: the command of period k arrived after the period's
        deadline; the previous one was held)."""
        out, self._events = self._events, []
        if self._late_chunk:  # counted whatever MAX_LATE_KEPT keeps for the whole run
            first = self._late_first
            out.append({"kind": "late_command", "t": first[0] * self.dt, "samples": self._late_chunk,
                        "periods": first})
            self._late_chunk, self._late_first = 0, []
        return out

    def _close(self) -> None:
        if self.stream is not None:
            self.stream.close()
        self.driver.close()

    def __repr__(self) -> str:
        return f"RemoteTable({self.address}, {self.idn!r}, state={self.state})"


def _zero_link() -> dict:
    """Counts of the link's faults: frames failing their CRC, duplicated, reordered (arrived after a later
    one), seq gaps and the frames they skipped, periods without an intact frame."""
    return {"crc": 0, "duplicate": 0, "reordered": 0, "gap": 0, "skipped": 0, "missing_periods": 0}
