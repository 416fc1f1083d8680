"""The emulator's TCP server: connections, control, and the data streams of docs/protocol.md (the command
language: :mod:`ratetable.emulator.session`).

One listening socket (127.0.0.1 unless told otherwise).  A connection whose first line is
``:STREAM <token>`` becomes a data stream (binary frames out, command frames in); any other connection is a
command session (text lines in, one reply line per line out).  Each connection has its own thread; the table's
clock (:class:`~ratetable.emulator.table.EmulatedTable`) has another.

Sessions: the first command session holds control of the table until it disconnects or sends
``:SYST:RELEASE``; then the next session that sends a controlling command takes it.  A session without control
may query; its controlling commands are refused (-203) with who holds control.  Each session has its own error
queue.  No input closes a connection: a malformed, out-of-range or refused command gets ``ERR <code>,"..."``
and the same entry in the session's queue.
"""

from __future__ import annotations

import json
import math
import socket
import struct
import threading
import time
import zlib

from ratetable.emulator.faults import FaultSettings, StreamFaults
from ratetable.emulator.session import RECV, Session
from ratetable.emulator.table import EmulatedTable
from ratetable.hardware import protocol as P

__all__ = ["EmulatorServer", "Stream"]

#: Send buffer asked for a stream socket [bytes] (the kernel may grant less: net.core.wmem_max).
STREAM_SNDBUF = 1 << 22


class Stream:
    """One data-stream connection: the handshake, data frames out, command frames in."""

    def __init__(self, server: "EmulatorServer", conn: socket.socket, session: Session):
        self.server, self.conn, self.session = server, conn, session
        self.table = server.table
        self.seq = 0          # seq of the next data frame
        self.sent_seq = -1    # seq of the last data frame sent
        self.t_sent = 0.0     # wall time (perf_counter) the table handed that frame to the link [s]
        self.alive = True
        self.bad_frames = 0
        self.refused = 0      # command frames not applied: this stream's session does not hold control
        self._send_lock = threading.Lock()
        chans = self.table.channels
        self.n = len(chans)
        self._hdr = struct.Struct(P.DATA_HEADER)
        self._vals = struct.Struct("<" + P.DATA_VALUE * self.n)
        self._crc = struct.Struct(P.CRC)
        self._cmd = struct.Struct(P.COMMAND_FRAME)
        self.faults = StreamFaults(server.faults)

    def handshake(self) -> bytes:
        t = self.table
        info = {"protocol": P.VERSION, "idn": self.session.do_idn(), "rate_hz": 1.0 / t.dt, "dt": t.dt,
                "lockstep": t.lockstep, "speed": t.speed, "properties": t.properties,
                "channels": [c.as_dict() for c in t.channels],
                "frame_bytes": self._hdr.size + self._vals.size + self._crc.size,
                "control": self.server.controller is self.session}
        body = json.dumps(info).encode()
        head = struct.pack(P.HANDSHAKE_HEADER, P.MAGIC, P.VERSION, P.HANDSHAKE, len(body)) + body
        return head + struct.pack(P.CRC, zlib.crc32(head))

    def send(self, k, t, status, cmd_seq, values) -> None:
        """Every data frame of this stream goes out here, through the fault switches
        (:mod:`ratetable.emulator.faults`)."""
        if not self.alive:
            return
        # the clock thread sends outside the table's lock, *RST under it: one frame at a time per socket
        with self._send_lock:
            body = self._hdr.pack(P.MAGIC, P.VERSION, P.DATA, self.seq & 0xFFFFFFFF, k, t, status,
                                  cmd_seq & 0xFFFFFFFF, self.n) + self._vals.pack(*values)
            data = body + self._crc.pack(zlib.crc32(body))
            self.sent_seq = self.seq & 0xFFFFFFFF
            self.t_sent = time.perf_counter()  # before the fault switches: a delay is the link's, not the table's
            self.seq += 1
            out, close = self.faults.apply(data, self.sent_seq, k)
            try:
                for d in out:
                    self.conn.sendall(d)
            except OSError:
                self.alive = False
            if close:  # the link goes down: the reader thread sees it and the stream ends
                self.alive = False
                try:
                    self.conn.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def serve(self, buf: bytearray) -> None:
        """Read command frames until the connection closes."""
        size = self._cmd.size + self._crc.size
        conn = self.conn
        while self.alive and not self.server.closing.is_set():
            while len(buf) >= size:
                frame = bytes(buf[:size])
                del buf[:size]
                magic, ver, typ, seq, ack, flags, v = self._cmd.unpack_from(frame)
                (crc,) = self._crc.unpack_from(frame, self._cmd.size)
                if magic != P.MAGIC or ver != P.VERSION or typ != P.COMMAND or crc != zlib.crc32(frame[:-4]) \
                        or not math.isfinite(v):
                    self.bad_frames += 1  # counted; a bad frame is never applied (fixed size: the stream stays in step)
                    with self.table.lock:
                        self.session.push(-200, f"{P.ERRORS[-200]}; bad command frame (magic {magic!r}, version "
                                                f"{ver}, type {typ}, crc ok {crc == zlib.crc32(frame[:-4])})")
                    continue
                self.table.command_frame(self, seq, ack, flags, v)
            try:
                data = conn.recv(RECV)
            except socket.timeout:
                continue
            except OSError:
                break
            if not data:
                break
            buf += data
        self.alive = False


class EmulatorServer:
    """The emulator: a listening socket, its sessions and streams, the emulated table.

    Parameters
    ----------
    table : the emulated table (:class:`EmulatedTable`).
    host, port : where to listen (port 0: any free port; :attr:`port` is the one bound).
    """

    def __init__(self, table: EmulatedTable, host: str = "127.0.0.1", port: int = P.DEFAULT_PORT,
                 faults: FaultSettings | None = None):
        self.table = table
        self.faults = faults if faults is not None else FaultSettings()
        table.switches = self.faults
        self.closing = threading.Event()
        self.sock = socket.create_server((host, port))
        self.sock.settimeout(0.2)
        self.host, self.port = self.sock.getsockname()[:2]
        self.serial = f"EMU-{self.port}"
        self.controller: Session | None = None
        self.sessions: list[Session] = []
        self.heartbeats = 0
        self._n = 0
        self._threads: list[threading.Thread] = []

    def bind_stream(self) -> None:
        """The controlling session's stream (if open) drives the table."""
        t = self.table
        t.controller_stream = next((s for s in t.streams if s.alive and s.session is self.controller), None)

    def serve_forever(self) -> None:
        while not self.closing.is_set():
            try:
                conn, addr = self.sock.accept()
            except socket.timeout:
                continue
            except OSError:
                break
            conn.settimeout(0.5)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            th = threading.Thread(target=self._connection, args=(conn, addr), daemon=True)
            th.start()
            self._threads = [x for x in self._threads if x.is_alive()] + [th]

    def _connection(self, conn: socket.socket, addr) -> None:
        try:
            self._serve_connection(conn, addr)
        except OSError:  # the client went away (ConnectionError included): nothing to answer
            pass

    def _serve_connection(self, conn: socket.socket, addr) -> None:
        buf = bytearray()
        try:
            first = self._first_line(conn, buf)
            if first is not None and first.strip().upper().startswith(P.STREAM_HELLO.encode() + b" "):
                self._stream(conn, first, buf)
                return
            with self.table.lock:
                self._n += 1
                s = Session(self, conn, addr, self._n)
                self.sessions.append(s)
                if self.controller is None:
                    self.controller = s
                    self.bind_stream()
            try:
                s.serve(first, buf)
            finally:
                with self.table.lock:
                    self.sessions.remove(s)
                    if self.controller is s:
                        self.controller = None
                        self.bind_stream()
                        self._host_lost(f"{s.name} disconnected")
        finally:
            conn.close()

    def _first_line(self, conn, buf: bytearray) -> bytes | None:
        """The first line (None: a first line longer than MAX_LINE, left in ``buf`` for the session)."""
        while not self.closing.is_set():
            nl = buf.find(P.EOL)
            if nl >= 0:
                line = bytes(buf[:nl])
                del buf[:nl + 1]
                return line
            if len(buf) > P.MAX_LINE:
                return None
            try:
                data = conn.recv(RECV)
            except socket.timeout:
                continue
            if not data:
                raise ConnectionError("closed")
            buf += data
        raise ConnectionError("server closing")

    def _stream(self, conn, first: bytes, buf: bytearray) -> None:
        token = first.strip().split(b" ", 1)[1].strip().decode(P.ENCODING, "replace")
        with self.table.lock:
            session = next((s for s in self.sessions if s.token == token), None)
        if session is None:
            msg = f'{P.ERR} -224,"Illegal parameter value; unknown stream token {token[:20]!r} (:STREAM:TOKEN? ' \
                  f'on a command connection gives one)"'
            conn.sendall(msg.encode() + P.EOL)
            return
        # frames queue in the kernel for a client that reads late; one that stops reading until the buffer is
        # full holds the clock up to the socket timeout (0.5 s) and is then dropped
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, STREAM_SNDBUF)
        st = Stream(self, conn, session)
        with self.table.lock:
            conn.sendall(st.handshake())
            st.send(*self.table.frame())  # the current frame at once: after *RST, frame 0
            self.table.streams.append(st)
            self.bind_stream()
        try:
            st.serve(buf)
        finally:
            with self.table.lock:
                was = self.table.controller_stream is st
                self.table.streams.remove(st)
                self.bind_stream()
                if was:
                    self._host_lost(f"the data stream of {session.name} closed")

    def _host_lost(self, why: str) -> None:
        """The host loop lost its host (the controlling session or its stream went away): the table's own
        controller brings it to rest, as on :STOP (the watchdog covers a host that hangs)."""
        t = self.table
        if t.mode == "HOST":
            t.stop()
            t.faults.append(f"host loop ended: {why}; the table stops under its own control")

    def close(self) -> None:
        self.closing.set()
        try:
            self.sock.close()
        finally:
            self.table.close()
