"""The emulated table controller: a simulated table (:class:`~ratetable.source.fmu_table.FmuTable`) with its own
clock, operating modes, limits and built-in rate/position controller.

This is what stands behind the emulator's sockets (:mod:`ratetable.emulator.server`): the command language
sets its mode, demands and limits; its clock thread runs the periods and hands each data frame to the open
streams.  The protocol is docs/protocol.md; this module implements it from that document and the constants of
:mod:`ratetable.hardware.protocol`, and shares no code with the driver.

One period ``k`` of the clock (``t_k = k dt``), after the frame of sample ``k`` was sent:

1. wait: free-running, until the period's deadline (``dt / speed`` of wall time after the previous one), and
   in HOST mode, when the command answering frame ``k`` is not there yet, on until it comes or ``dt / speed``
   after frame ``k`` went out (the *due time*: :meth:`EmulatedTable._host_due`); in lockstep, until the
   controlling stream's command frame that answers frame ``k`` (bounded while that stream is open:
   :data:`~ratetable.hardware.protocol.LOCKSTEP_TIMEOUT_S`, then a fault);
2. the command of the period: HOST mode, the newest command frame received by the due time (``cmd_late`` in
   the next frame's status if it does not answer frame ``k``); RATE/POS/profile, the built-in PI on the gyro
   reading toward the shaped demand; IDLE, estop or interlock open, 0 V;
3. ``FmuTable.write(v)`` integrates to ``t_{k+1}``; ``FmuTable.read`` samples frame ``k + 1``; limits are
   checked on it; it is sent to every open stream.

The clock is armed by ``*RST`` (the table at rest at ``t = 0``, frame 0 sampled, nothing integrated) and
starts with the first ``:MODE:...``/``:PROF:START``: a run is reproducible from ``*RST`` on.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

from ratetable.errors import ConfigError
from ratetable.hardware import protocol as P
from ratetable.loop.controllers import PIRateController
from ratetable.source.base import FrameBlock
from ratetable.units import DEG

__all__ = ["EmulatedTable", "TableError", "BLOCK_ROWS", "POS_GAIN", "MAX_WATCHDOG_S"]

#: Rows of the frame blocks the simulated table writes into (reused as the clock runs).
BLOCK_ROWS = 1024
#: Position mode: rate demand per angle error [1/s] (then the rate limit and the acceleration shaping).
POS_GAIN = 5.0
#: Largest |:DEMAND:POS| accepted [deg].
MAX_POS_DEG = 1.0e6
#: Table time one emulator session may run, at most [s] (the simulated table is opened for it).
MAX_TIME_S = 1.0e5
#: Longest watchdog time accepted [s of table time] (0: the watchdog is off).
MAX_WATCHDOG_S = 3600.0


class TableError(Exception):
    """A command the table refuses: ``code`` (:data:`~ratetable.hardware.protocol.ERRORS`) and a message."""

    def __init__(self, code: int, message: str):
        super().__init__(f"{code},{message}")
        self.code, self.message = code, message


class _Reference:
    """The built-in controller's rate reference: the demand shaped by the rate and acceleration limits."""

    def __init__(self) -> None:
        self.w = 0.0

    def __call__(self, t: float) -> float:
        return self.w


@dataclass
class _Profile:
    rows: list = field(default_factory=list)   # (t, phi_ref, w_ref, a_ref, v_ff) SI
    ref: object = None
    t0: float = 0.0


class EmulatedTable:
    """The table controller behind the emulator's sockets.

    Parameters
    ----------
    table : the simulated table (configured; the emulator owns and closes it).
    dt : the table's loop period [s].
    speed : table time per wall time (free-running).
    lockstep : each period waits for its command frame (the stream's controlling client).
    truth : stream the simulation's true motion too (channels of kind ``truth``); a real table has none.
    gains : ``kp``, ``ki``, ``v_limit``, ``t_track`` of the built-in PI (:class:`PIRateController`).
    """

    def __init__(self, table, dt: float, *, speed: float = 1.0, lockstep: bool = False, truth: bool = False,
                 gains: dict | None = None, max_time: float = MAX_TIME_S, watchdog: float = 0.0):
        if not (speed > 0 and math.isfinite(speed)):
            raise ConfigError(f"emulator --speed must be a positive number, got {speed!r}")
        self.table, self.dt, self.speed, self.lockstep = table, float(dt), float(speed), bool(lockstep)
        kinds = ("reading", "truth") if truth else ("reading",)
        self.channels = tuple(c for c in table.channels if c.kind in kinds)
        self._cols = [1 + i for i, c in enumerate(table.channels) if c.kind in kinds]
        props = table.properties
        self.properties = {k: float(props[k]) for k in ("r",) if k in props}
        self.n_max = int(round(max_time / self.dt))
        self._ref = _Reference()
        self.pi = PIRateController(self._ref, self.dt, feedback="gyro_w", **(gains or {}))
        self._ig, self._ip = table.names().index("gyro_w") + 1, table.names().index("enc_phi") + 1
        self.lock = threading.RLock()
        self.cond = threading.Condition(self.lock)
        self.streams: list = []          # open streams (server objects with send(frame_fields) and .controls)
        self.controller_stream = None    # the stream whose command frames drive the table
        self.shutdown = threading.Event()
        self.overruns = 0                # free-running periods that started after their deadline
        self.periods = 0
        self.interlock_open = False
        self.switches = None             # the fault switches (ratetable.emulator.faults), set by the server
        self.watchdog_s = self.check_watchdog(watchdog)
        self._thread = threading.Thread(target=self._clock, name="table-clock", daemon=True)
        self.reset()
        self._thread.start()

    # -- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """``*RST``: the table at rest at t = 0, frame 0 sampled, clock armed; limits, demands, profile,
        latched estop and faults cleared."""
        with self.lock:
            tb = self.table
            if tb.state in ("inactive", "active"):
                tb.stop()
            tb.open(self.dt, self.n_max)
            tb.activate()
            self.k = 0
            self.running = False
            self.mode = "IDLE"
            self.estop = self.fault = False
            self.fault_reason = ""
            self.rate_hit = self.acc_hit = False
            self.limit_rate = P.DEFAULT_LIMIT_RATE_DPS * DEG
            self.limit_acc = P.DEFAULT_LIMIT_ACC_DPS2 * DEG
            self.w_dem, self.phi_dem = 0.0, 0.0
            self.profile = _Profile()
            self.flying = False
            self.pi.reset()
            self._ref.w = 0.0
            self.cmd = None           # newest command frame of the controlling stream: (seq, ack, flags, v)
            self.cmd_t = 0.0          # its arrival (perf_counter) [s]
            self.cmd_before, self.cmd_before_t = None, 0.0   # the one before it, and its arrival
            self._due = math.inf      # free-running: wall time the current period was due (commands after it are late)
            self.applied_seq = 0xFFFFFFFF
            self.late = False
            self.n_late = 0
            self.v = 0.0
            self.faults: list[str] = []   # messages for the controlling client's error queue
            self.wd_tripped = False       # the watchdog fired (latched until *RST): status bit "watchdog"
            self.wd_trip_t = None         # table time it fired [s]
            self.parking = False          # after the watchdog's ramp to 0: hold the angle (POS) at rest
            self.t_heartbeat = self.t_command = 0.0   # table time of the last heartbeat / command frame
            self._block = FrameBlock(tb.channels, BLOCK_ROWS, k0=0)
            tb.read(self._block, 0)
            self.row = self._block.data[0]
            frame = self.frame()
            for s in self.streams:  # the new frame 0 at once (sequence numbers continue)
                s.send(*frame)
            self.cond.notify_all()

    def status(self) -> int:
        """The status word of the current frame (:data:`~ratetable.hardware.protocol.STATUS`)."""
        S = P.STATUS
        st = P.MODES.index(self.mode) << P.MODE_SHIFT
        st |= S["interlock"] * self.interlock_open | S["estop"] * self.estop | S["fault"] * self.fault
        st |= S["rate_limit"] * self.rate_hit | S["acc_limit"] * self.acc_hit | S["profile"] * self.flying
        st |= S["drive"] * self.drive_on | S["cmd_late"] * self.late | S["lockstep"] * self.lockstep
        st |= S["watchdog"] * self.wd_tripped
        return st

    @property
    def drive_on(self) -> bool:
        return self.mode != "IDLE" and not (self.estop or self.interlock_open)

    def frame(self) -> tuple:
        """``(k, t, status, cmd_seq, values)`` of the current frame."""
        r = self.row
        return self.k, float(r[0]), self.status(), self.applied_seq, [float(r[j]) for j in self._cols]

    def reading(self, name: str) -> float:
        return float(self.row[self.table.names().index(name) + 1])

    # -- commands (called by the server with the lock held) ----------------------------------------
    def set_mode(self, mode: str) -> None:
        if self.estop:
            raise TableError(-221, "Settings conflict; emergency stop latched, *RST clears it")
        if self.fault:
            raise TableError(-221, f"Settings conflict; fault latched ({self.fault_reason}), *RST clears it")
        if self.interlock_open:
            raise TableError(-221, "Settings conflict; interlock open, the drive cannot be enabled")
        if self.wd_tripped:
            raise TableError(-221, f"Settings conflict; the watchdog fired at t = {self.wd_trip_t:.6g} s, *RST "
                                   f"clears it")
        if mode != self.mode:
            if mode in ("RATE", "POS") and self.mode not in ("RATE", "POS"):
                self._bumpless()  # the demand set before stays: the reference slews to it at :LIMIT:ACC
            self.flying = False
        self.mode = mode
        self._start()

    def set_rate(self, w: float) -> None:
        if abs(w) > self.limit_rate:
            raise TableError(-222, f"Data out of range; {w / DEG:g} deg/s is beyond :LIMIT:RATE "
                                   f"{self.limit_rate / DEG:g} deg/s")
        self.w_dem = w

    def set_limits(self, rate: float | None = None, acc: float | None = None) -> None:
        if rate is not None:
            self.limit_rate = rate
        if acc is not None:
            self.limit_acc = acc

    def _bumpless(self) -> None:
        """Hand-over to the built-in controller: its reference starts at the measured rate and its integrator
        at the voltage applied last, so the command does not jump."""
        self._ref.w = self.reading("gyro_w")
        self.pi.reset()
        self.pi.integral = min(max(self.v, -self.pi.v_limit), self.pi.v_limit)

    def stop(self) -> None:
        """``:STOP``: the built-in controller ramps the table to rest at the acceleration limit (nothing to do
        while the drive is off: estop, fault or interlock)."""
        if self.estop or self.interlock_open or self.fault:
            return
        if self.mode not in ("RATE", "POS"):
            self._bumpless()
        self.mode, self.w_dem, self.flying = "RATE", 0.0, False
        self._start()

    def emergency_stop(self) -> None:
        self.estop = True
        self.flying = False

    def profile_start(self) -> None:
        from ratetable.loop.setpoint import ProfileReference

        rows = self.profile.rows
        if len(rows) < 2:
            raise TableError(-221, f"Settings conflict; a profile needs at least 2 rows, {len(rows)} loaded")
        cols = list(zip(*rows))
        self.profile.ref = ProfileReference(cols[0], cols[2], cols[4], a_ref=cols[3], phi_ref=cols[1],
                                            source="uploaded profile")
        self.set_mode("RATE")
        self.profile.t0 = self.k * self.dt
        self.flying = True

    # -- the watchdog ----------------------------------------------------------------------------
    @staticmethod
    def check_watchdog(seconds: float) -> float:
        if not (math.isfinite(seconds) and 0.0 <= seconds <= MAX_WATCHDOG_S):
            raise TableError(-222, f"Data out of range; watchdog {seconds!r} s outside [0, {MAX_WATCHDOG_S:g}] s "
                                   f"(0: off)")
        return float(seconds)

    def heartbeat(self) -> None:
        """``SYST:HEARTBEAT`` of the controlling session: the host is alive (table time)."""
        self.t_heartbeat = self.k * self.dt

    def _watchdog(self, t: float) -> None:
        """Fire when the controlling host gave no heartbeat, or (host loop) no command frame, for
        :attr:`watchdog_s` of table time: the table's controller ramps to rest at ``:LIMIT:ACC``, then holds
        the angle it reached (POS: the encoder has no bias, so the table comes to rest, not to the gyro's
        null); status bit ``watchdog`` and a ``-200`` entry say it."""
        wd = self.watchdog_s
        if t - self.t_heartbeat > wd:
            why = f"no heartbeat (SYST:HEARTBEAT) since t = {self.t_heartbeat:.6g} s"
        elif self.mode == "HOST" and t - self.t_command > wd:
            why = f"no command frame since t = {self.t_command:.6g} s"
        else:
            return
        self.wd_tripped, self.wd_trip_t = True, t
        self.faults.append(f"watchdog: {why} (watchdog {wd:g} s of table time) at t = {t:.6g} s; the table ramps "
                           f"down to rest under its own control")
        if self.mode not in ("RATE", "POS"):
            self._bumpless()
        self.mode, self.w_dem, self.flying, self.parking = "RATE", 0.0, False, True

    def _start(self) -> None:
        if not self.running:
            self.t_heartbeat = self.t_command = self.k * self.dt  # the watchdog counts from the start
            self.running = True
            self._deadline = time.perf_counter() + self.dt / self.speed
            self._t_step = time.monotonic()
            self.cond.notify_all()
            st = self.controller_stream
            if self.lockstep and st is not None and self.cmd is not None and self.cmd[1] == st.sent_seq:
                # the command answering the current frame came before the clock started: its period now
                if self._step():
                    frame = self.frame()
                    for s in self.streams:
                        s.send(*frame)

    def command_frame(self, stream, seq: int, ack: int, flags: int, v: float) -> None:
        """A command frame of ``stream`` (called by its reader thread).  In lockstep the frame that answers
        the current data frame runs the period at once, in this thread (no hand-over to the clock thread:
        the round trip is one thread shorter)."""
        with self.lock:
            if stream is not self.controller_stream:
                stream.refused += 1
                if stream.refused == 1:  # said once per stream: the queue is not flooded at the loop rate
                    stream.session.push(-203, f"{P.ERRORS[-203]}; command frames of {stream.session.name} are not "
                                              f"applied: only the controlling client's stream drives the table")
                return
            self.cmd_before, self.cmd_before_t = self.cmd, self.cmd_t
            self.cmd, self.cmd_t = (seq, ack, flags, v), time.perf_counter()
            self.t_command = self.k * self.dt
            if not (self.lockstep and self.running and ack == stream.sent_seq):
                self.cond.notify_all()
                return
            if not self._step():
                return
            frame = self.frame()
            streams = list(self.streams)
        for s in streams:
            s.send(*frame)

    def _step(self) -> bool:
        """One period under the lock; a failure trips the table (False)."""
        sw = self.switches
        if sw is not None and sw.stall_s and self.k == sw.stall_at:
            # the controller hangs: no period, no frame, no reply (the lock is held) for stall_s of wall time;
            # then its clock resumes from now (it does not catch up)
            sw.count("stall", -1, self.k)
            stall, sw.stall_s = sw.stall_s, 0.0
            time.sleep(stall)
            self._deadline = time.perf_counter()
        try:
            self._period()
        except Exception as exc:  # noqa: BLE001 - the table faults, reports it, keeps serving
            self._trip(f"simulation failed in period {self.k}: {type(exc).__name__}: {exc}")
            self.running = False
            return False
        self._t_step = time.monotonic()
        return True

    # -- the clock ----------------------------------------------------------------------------------
    def _clock(self) -> None:
        """Free-running: the periods on their deadlines (see :meth:`_host_due`).  Lockstep: the periods run
        in the stream's reader thread (:meth:`command_frame`); the clock only faults the table when none came
        for :data:`~ratetable.hardware.protocol.LOCKSTEP_TIMEOUT_S` while a controlling stream is open."""
        lock, cond = self.lock, self.cond
        while not self.shutdown.is_set():
            with lock:
                if not self.running:
                    cond.wait(0.1)
                    continue
                if self.lockstep:
                    if self.controller_stream is None:
                        # no host that could answer (its run ended, the stream closed): the table waits,
                        # frozen, for the next one, whose *RST and mode command restart the clock; no fault
                        self._t_step = time.monotonic()
                        cond.wait(0.1)
                        continue
                    idle = time.monotonic() - self._t_step
                    if idle > P.LOCKSTEP_TIMEOUT_S:
                        self._trip(f"lockstep: no command frame for frame {self.k} within "
                                   f"{P.LOCKSTEP_TIMEOUT_S:g} s")
                        self.running = False
                    else:
                        cond.wait(min(0.1, P.LOCKSTEP_TIMEOUT_S - idle + 1e-3))
                    continue
                now = time.perf_counter()
                while now < self._deadline and not self.shutdown.is_set() and self.running:
                    cond.wait(self._deadline - now)
                    now = time.perf_counter()
                if not self.running:
                    continue
                if now > self._deadline + self.dt / self.speed:
                    self.overruns += 1
                # past the deadline and the host has not answered yet: it still has dt / speed from the moment
                # its frame went out (command_frame wakes us when the answer comes)
                st = self.controller_stream
                self._due = max(self._deadline, st.t_sent + self.dt / self.speed) if st is not None else self._deadline
                until = self._host_due()
                while now < until and not self.shutdown.is_set() and self.running:
                    cond.wait(until - now)
                    now = time.perf_counter()
                    until = self._host_due()
                if not self.running:
                    continue
                self._deadline += self.dt / self.speed
                if not self._step():
                    continue
                frame = self.frame()
                streams = list(self.streams)
            for s in streams:  # outside the lock: a slow reader does not hold the commands up
                s.send(*frame)

    def _host_due(self) -> float:
        """Free-running HOST mode: the wall time (perf_counter) until which the period may wait for the
        command answering the current frame, ``dt / speed`` after that frame went out; 0 when there is none
        to wait for (another mode, no controlling stream, or the command is here).

        A period starts at its deadline, or, when the host's command is not there yet, as soon as it comes
        but at the latest ``dt / speed`` after the frame it answers went out: the host always gets its full
        ``dt / speed``, counted from its frame.  When this process ran late itself (the OS did not run the
        clock on time, or a fault switch held the frame in the link), the periods it owes do not run back to
        back with no time for the host (every command late whatever the host did): each runs as soon as its
        answer comes, so the clock catches up on its schedule at the host's pace.  Only periods whose command
        is missing move the schedule, by the table's own time per period at most."""
        st = self.controller_stream
        if self.mode != "HOST" or st is None:
            return 0.0
        cmd = self.cmd
        if cmd is not None and cmd[1] == st.sent_seq:
            return 0.0
        return st.t_sent + self.dt / self.speed

    def _command_at(self, due: float):
        """The newest command frame that had arrived by wall time ``due`` (the period's due time; lockstep:
        infinite), or None (then the voltage applied last is held).  A command that came after it is late
        even when this thread, itself late, runs the period after it came: the table decides at the due time,
        not when the OS gave it the CPU."""
        if self.cmd is not None and self.cmd_t <= due:
            return self.cmd
        if self.cmd_before is not None and self.cmd_before_t <= due:
            return self.cmd_before
        return None

    def _trip(self, message: str) -> None:
        self.fault = True
        self.fault_reason = message
        self.faults.append(message)

    def _period(self) -> None:
        tb, row, k, dt = self.table, self.row, self.k, self.dt
        t = k * dt
        stream = self.controller_stream
        if self.watchdog_s and not self.wd_tripped and self.drive_on:
            self._watchdog(t)
        if self.mode == "HOST":
            cmd = self._command_at(self._due)
            ok = cmd is not None and stream is not None and cmd[1] == stream.sent_seq
            if cmd is not None and not cmd[2] & P.CMD_FLAGS["no_command"]:
                self.v, self.applied_seq = cmd[3], cmd[0]
            self.late = not ok
            self.n_late += not ok
            v = self.v
        elif self.mode in ("RATE", "POS"):
            self.late = False
            v = self._builtin(t)
        else:
            self.late = False
            v = 0.0
        if not self.drive_on:
            v = 0.0
        self.v = v  # the voltage applied over this period (held in HOST mode until a command arrives)
        tb.write(v)
        self.k = k = k + 1
        self.periods += 1
        i = k - self._block.k0
        if i >= BLOCK_ROWS:
            self._block = FrameBlock(tb.channels, BLOCK_ROWS, k0=k)
            i = 0
        tb.read(self._block, i)
        self.row = row = self._block.data[i]
        w = float(row[self._ig])
        if abs(w) > self.limit_rate * 1.05 and not self.rate_hit:
            self.rate_hit = True
            if self.mode == "HOST":  # the table protects itself: its own controller takes over and stops
                self._trip(f"rate limit: |gyro_w| = {abs(w) / DEG:.6g} deg/s > :LIMIT:RATE "
                           f"{self.limit_rate / DEG:g} deg/s at t = {k * dt:.6g} s; the table stopped")
                self._bumpless()
                self.mode, self.w_dem = "RATE", 0.0
        elif abs(w) <= self.limit_rate:
            self.rate_hit = False

    def _builtin(self, t: float) -> float:
        """The table's own controller: demand -> limits -> shaped reference -> PI on the gyro reading."""
        ref, dt = self._ref, self.dt
        ff = 0.0
        if self.parking and ref.w == 0.0:  # the watchdog's ramp is down: hold the angle reached
            self.parking = False
            self.mode, self.phi_dem = "POS", float(self.row[self._ip])
        if self.flying:
            prof = self.profile.ref
            _, w_dem, _, ff = prof.sample(t - self.profile.t0)
            if t - self.profile.t0 > prof.duration:
                self.flying = False
                self.w_dem = w_dem
        elif self.mode == "POS":
            w_dem = POS_GAIN * (self.phi_dem - float(self.row[self._ip]))
        else:
            w_dem = self.w_dem
        w_dem = min(max(w_dem, -self.limit_rate), self.limit_rate)
        step = self.limit_acc * dt
        dw = w_dem - ref.w
        self.acc_hit = abs(dw) > step
        ref.w += min(max(dw, -step), step)
        frame = {"gyro_w": float(self.row[self._ig])}
        v = self.pi.update(t, frame) + ff
        return min(max(v, -self.pi.v_limit), self.pi.v_limit)

    def close(self) -> None:
        self.shutdown.set()
        with self.lock:
            self.cond.notify_all()
        self._thread.join(timeout=5.0)
        self.table.close()
