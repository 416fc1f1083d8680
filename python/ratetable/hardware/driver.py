"""The table-controller driver: the command channel and the data stream of docs/protocol.md.

In the style of lab instrument drivers (PyVISA, QCoDeS): a resource opened in a context manager, an explicit
timeout on every call (nothing blocks forever), :meth:`TableDriver.query` / :meth:`TableDriver.write`, and
the table's error queue read after every command (``SYST:ERR?`` until ``0,"No error"``) so that an error is
raised at the command that caused it, with the table's code and message.

It implements the protocol from docs/protocol.md and the constants of :mod:`ratetable.hardware.protocol`;
it shares no code with the emulator.

Example::

    with TableDriver("127.0.0.1:5025", timeout=2.0) as tab:
        print(tab.idn())
        tab.write(":LIMIT:RATE 100")
        with tab.open_stream() as st:
            frame = st.receive()
"""

from __future__ import annotations

import json
import math
import socket
import struct
import time
import zlib
from dataclasses import dataclass

from ratetable.errors import ConfigError, DriverError
from ratetable.hardware import protocol as P

__all__ = ["TableDriver", "DataStream", "Frame", "parse_address", "TableReplyError", "FrameCrcError"]


class TableReplyError(DriverError):
    """The table answered a command with an error: ``code`` and ``message`` as the table gave them."""

    def __init__(self, command: str, code: int, message: str, address: str):
        super().__init__(f"{address}: {command!r} -> error {code}: {message}")
        self.command, self.code, self.message = command, code, message


class FrameCrcError(DriverError):
    """A data frame failed its CRC-32 (or its header): ``raw`` holds its bytes.  The stream stays in step
    (frames have a fixed size), so a caller may record it and read on."""

    def __init__(self, message: str, raw: bytes):
        super().__init__(message)
        self.raw = raw


def parse_address(address: str) -> tuple[str, int]:
    """``"HOST:PORT"`` -> ``(host, port)``; a clear ConfigError otherwise."""
    host, sep, port = str(address).rpartition(":")
    if not sep or not host:
        raise ConfigError(f"table address must be HOST:PORT, got {address!r}")
    try:
        p = int(port)
    except ValueError:
        raise ConfigError(f"table address {address!r}: port {port!r} is not a number") from None
    if not 0 < p < 65536:
        raise ConfigError(f"table address {address!r}: port must be 1..65535, got {p}")
    return host.strip("[]"), p


def _recv_exact(sock: socket.socket, n: int, deadline: float, what: str, address: str) -> bytes:
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise DriverError(f"{address}: no {what} within the timeout ({got} of {n} bytes received)")
        sock.settimeout(left)
        try:
            m = sock.recv_into(view[got:], n - got)
        except socket.timeout:
            raise DriverError(f"{address}: no {what} within the timeout ({got} of {n} bytes received)") from None
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise DriverError(f"{address}: the table closed the connection ({what}: {exc})") from None
        except OSError as exc:
            raise DriverError(f"{address}: connection failed while reading the {what}: {exc}") from None
        if m == 0:
            raise DriverError(f"{address}: the table closed the connection ({what}: {got} of {n} bytes received)")
        got += m
    return bytes(buf)


@dataclass(frozen=True)
class Frame:
    """One data frame as received (CRC, version and type checked)."""

    seq: int           # frame sequence number on this stream
    k: int             # table sample index
    t: float           # table time [s]
    status: int        # status word (protocol.STATUS)
    cmd_seq: int       # seq of the command frame the table applied over the previous period (0xFFFFFFFF: none)
    values: tuple      # channel values, handshake order

    def has(self, bit: str) -> bool:
        return bool(self.status & P.STATUS[bit])

    @property
    def mode(self) -> str:
        return P.MODES[(self.status & P.MODE_MASK) >> P.MODE_SHIFT]


class DataStream:
    """The data stream of a table: handshake, data frames in, command frames out.

    Made by :meth:`TableDriver.open_stream`.  :attr:`info` is the handshake (channels, rate, lockstep...).
    """

    def __init__(self, sock: socket.socket, address: str, timeout: float):
        self.sock, self.address, self.timeout = sock, address, timeout
        hs = struct.Struct(P.HANDSHAKE_HEADER)
        deadline = time.monotonic() + timeout
        head = _recv_exact(sock, hs.size, deadline, "stream handshake", address)
        if head[:2] != P.MAGIC:
            rest = head + self._line_rest(deadline)
            raise DriverError(f"{address}: the table refused the stream: {rest.decode('ascii', 'replace').strip()}")
        magic, ver, typ, length = hs.unpack(head)
        if ver != P.VERSION or typ != P.HANDSHAKE:
            raise DriverError(f"{address}: stream handshake has protocol version {ver}, type {typ}; this driver "
                              f"speaks version {P.VERSION} (type {P.HANDSHAKE})")
        if length > 1 << 20:
            raise DriverError(f"{address}: stream handshake announces {length} bytes of JSON (more than 1 MiB)")
        body = _recv_exact(sock, length + 4, deadline, "stream handshake", address)
        (crc,) = struct.unpack(P.CRC, body[-4:])
        if crc != zlib.crc32(head + body[:-4]):
            raise DriverError(f"{address}: stream handshake fails its CRC-32")
        try:
            self.info = json.loads(body[:-4].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DriverError(f"{address}: stream handshake is not JSON: {exc}") from None
        self.channels = self.info["channels"]
        n = len(self.channels)
        self._hdr = struct.Struct(P.DATA_HEADER)
        self._vals = struct.Struct("<" + P.DATA_VALUE * n)
        self._cmd = struct.Struct(P.COMMAND_FRAME)
        self.n = n
        self.size = self._hdr.size + self._vals.size + 4
        if self.info.get("frame_bytes") != self.size:
            raise DriverError(f"{address}: handshake says frames of {self.info.get('frame_bytes')} bytes; "
                              f"{n} channels make {self.size}")
        self.seq_out = 0
        self.last_seq: int | None = None

    def _line_rest(self, deadline: float) -> bytes:
        out = bytearray()
        self.sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            while not out.endswith(b"\n") and len(out) < 4096:
                b = self.sock.recv(4096)
                if not b:
                    break
                out += b
        except OSError:
            pass
        return bytes(out)

    def receive(self, timeout: float | None = None) -> Frame:
        """The next data frame (its CRC, version, type and channel count checked; DriverError otherwise)."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        raw = _recv_exact(self.sock, self.size, deadline, "data frame", self.address)
        (crc,) = struct.unpack_from(P.CRC, raw, self.size - 4)
        if crc != zlib.crc32(raw[:-4]):
            raise FrameCrcError(f"{self.address}: data frame after seq {self.last_seq} fails its CRC-32", raw)
        magic, ver, typ, seq, k, t, status, cmd_seq, n = self._hdr.unpack_from(raw)
        if magic != P.MAGIC or ver != P.VERSION or typ != P.DATA or n != self.n:
            raise FrameCrcError(f"{self.address}: bad data frame after seq {self.last_seq}: magic {magic!r}, version "
                              f"{ver}, type {typ}, {n} channels (expected {P.MAGIC!r}, {P.VERSION}, {P.DATA}, "
                              f"{self.n})", raw)
        self.last_seq = seq
        return Frame(seq, k, t, status, cmd_seq, self._vals.unpack_from(raw, self._hdr.size))

    def send_command(self, ack: int, v_cmd: float, flags: int = 0) -> int:
        """Send the command frame answering data frame ``ack``; returns its sequence number."""
        if not math.isfinite(v_cmd):
            raise DriverError(f"{self.address}: command {v_cmd!r} V is not finite (not sent)")
        seq = self.seq_out & 0xFFFFFFFF
        body = self._cmd.pack(P.MAGIC, P.VERSION, P.COMMAND, seq, ack & 0xFFFFFFFF, flags, v_cmd)
        self.sock.settimeout(self.timeout)
        try:
            self.sock.sendall(body + struct.pack(P.CRC, zlib.crc32(body)))
        except (ConnectionResetError, BrokenPipeError) as exc:
            raise DriverError(f"{self.address}: the table closed the connection (sending command frame {seq}: "
                              f"{exc})") from None
        except OSError as exc:
            raise DriverError(f"{self.address}: sending command frame {seq} failed: {exc}") from None
        self.seq_out += 1
        return seq

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self) -> "DataStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TableDriver:
    """A table controller at ``address`` (``"HOST:PORT"``), through the command channel of docs/protocol.md.

    Parameters
    ----------
    address : ``"HOST:PORT"``.
    timeout : seconds every call may wait for the table at most (connect, each reply, each frame).
    check_errors : read the error queue after every :meth:`write` and raise what it holds.
    """

    def __init__(self, address: str, timeout: float = 5.0, check_errors: bool = True):
        if not (timeout > 0 and math.isfinite(timeout)):
            raise ConfigError(f"driver timeout must be a positive number of seconds, got {timeout!r}")
        self.host, self.port = parse_address(address)
        self.address = f"{self.host}:{self.port}"
        self.timeout, self.check_errors = float(timeout), bool(check_errors)
        self.sock: socket.socket | None = None
        self._buf = bytearray()

    # -- resource ------------------------------------------------------------------------------------
    def open(self) -> "TableDriver":
        if self.sock is not None:
            return self
        try:
            self.sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except OSError as exc:
            raise DriverError(f"{self.address}: cannot connect to the table: {exc.strerror or exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None

    def __enter__(self) -> "TableDriver":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the command channel -----------------------------------------------------------------------------
    def _send(self, line: str) -> None:
        if self.sock is None:
            raise DriverError(f"{self.address}: the driver is not open")
        if "\n" in line or "\r" in line:
            raise DriverError(f"{self.address}: a command is one line, got {line!r}")
        self.sock.settimeout(self.timeout)
        try:
            self.sock.sendall(line.encode(P.ENCODING) + P.EOL)
        except UnicodeEncodeError:
            raise DriverError(f"{self.address}: command {line!r} is not ASCII") from None
        except OSError as exc:
            raise DriverError(f"{self.address}: sending {line!r} failed: {exc}") from None

    def _readline(self, command: str) -> str:
        deadline = time.monotonic() + self.timeout
        buf = self._buf
        while True:
            nl = buf.find(P.EOL)
            if nl >= 0:
                line = bytes(buf[:nl]).decode(P.ENCODING, "replace").rstrip("\r")
                del buf[:nl + 1]
                return line
            left = deadline - time.monotonic()
            if left <= 0:
                raise DriverError(f"{self.address}: no reply to {command!r} within {self.timeout:g} s")
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                raise DriverError(f"{self.address}: no reply to {command!r} within {self.timeout:g} s") from None
            except OSError as exc:
                raise DriverError(f"{self.address}: reading the reply to {command!r} failed: {exc}") from None
            if not data:
                raise DriverError(f"{self.address}: the table closed the connection (reply to {command!r})")
            buf += data
            if len(buf) > 1 << 24:
                raise DriverError(f"{self.address}: reply to {command!r} longer than 16 MiB without a line end")

    def ask(self, line: str) -> str:
        """Send one line and return the table's reply line as it is (no error handling: for tests and
        diagnostics)."""
        self._send(line)
        return self._readline(line)

    def _parse_error(self, command: str, reply: str) -> TableReplyError:
        body = reply[len(P.ERR):].strip()
        code, _, msg = body.partition(",")
        try:
            c = int(code)
        except ValueError:
            c = -100
        return TableReplyError(command, c, msg.strip().strip('"'), self.address)

    def query(self, command: str) -> str:
        """A query (``...?``): its reply; :class:`TableReplyError` if the table answers with an error."""
        reply = self.ask(command)
        if reply.startswith(P.ERR + " "):
            err = self._parse_error(command, reply)
            self._drain()  # the same entry is in the queue: take it out, the exception carries it
            raise err
        return reply

    def write(self, command: str, check_errors: bool | None = None) -> None:
        """A command: the table must answer ``OK``; then the error queue is read (``check_errors``: this
        call's choice, None the driver's)."""
        reply = self.ask(command)
        if reply.startswith(P.ERR + " "):
            err = self._parse_error(command, reply)
            self._drain()
            raise err
        if reply != P.OK:
            raise DriverError(f"{self.address}: {command!r} -> unexpected reply {reply[:80]!r} (expected {P.OK!r})")
        if self.check_errors if check_errors is None else check_errors:
            errs = self.errors()
            if errs:
                code, msg = errs[0]
                raise TableReplyError(command, code, msg + (f" (and {len(errs) - 1} more queued)" if len(errs) > 1
                                                            else ""), self.address)

    def errors(self) -> list[tuple[int, str]]:
        """Empty the table's error queue for this client: ``[(code, message), ...]`` oldest first."""
        out = []
        for _ in range(P.ERROR_QUEUE_LEN + 1):  # bounded: the queue holds at most ERROR_QUEUE_LEN
            r = self.ask("SYST:ERR?")
            if r == P.NO_ERROR:
                return out
            code, _, msg = r.partition(",")
            try:
                out.append((int(code), msg.strip('"')))
            except ValueError:
                raise DriverError(f"{self.address}: SYST:ERR? -> {r[:80]!r} is not 'code,\"message\"'") from None
        raise DriverError(f"{self.address}: the error queue did not empty after {P.ERROR_QUEUE_LEN + 1} reads")

    def _drain(self) -> None:
        try:
            self.errors()
        except DriverError:
            pass

    # -- conveniences --------------------------------------------------------------------------------
    def idn(self) -> str:
        return self.query("*IDN?")

    def channels(self) -> list[dict]:
        return self._json("SYST:CHAN?")

    def properties(self) -> dict:
        return self._json("SYST:PROP?")

    def rate(self) -> float:
        return float(self.query("SYST:RATE?"))

    def _json(self, q: str):
        r = self.query(q)
        try:
            return json.loads(r)
        except json.JSONDecodeError:
            raise DriverError(f"{self.address}: {q} -> {r[:80]!r} is not JSON") from None

    def open_stream(self) -> DataStream:
        """Open the data stream (a second connection to the same port; its handshake read and checked)."""
        token = self.query("STREAM:TOKEN?")
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except OSError as exc:
            raise DriverError(f"{self.address}: cannot open the data stream: {exc.strerror or exc}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            sock.sendall(f"{P.STREAM_HELLO} {token}".encode(P.ENCODING) + P.EOL)
            return DataStream(sock, self.address, self.timeout)
        except BaseException:
            sock.close()
            raise
