"""The table-source interface: what the loop talks to, simulated or real.

A **table source** is the one object the loop (:mod:`ratetable.loop.runner`)
drives, modelled on ros2_control's hardware interface: the same calls per
period, whatever is behind them (an FMU and its solver, a recording, a
socket to a table controller).

Lifecycle
---------
::

    configured --open(dt, n)--> inactive --activate()--> active --stop()--> stopped
                                   ^                                           |
                                   +-------------------open(dt, n)-------------+

* **configured**: constructed; knows its transport, nothing is running.
* **inactive**: :meth:`TableSource.read` gives frames, nothing moves
  (:meth:`~TableSource.write` is refused with :class:`~ratetable.errors.
  LifecycleError`).  A simulated table is reset to its initial state here and
  draws its per-run sensor errors.
* **active**: commands are accepted; each :meth:`~TableSource.write` holds
  the command over one period and moves the table to the next sample.
* **stopped**: the run is over; :meth:`~TableSource.describe` says what it
  was.  :meth:`~TableSource.close` releases the transport.

Frames
------
A frame is one timestamped row of **named channels**, each with its unit,
declared once per run by the source (:attr:`TableSource.channels`, written
into the run's metadata).  Channels have a *kind*:

* ``"reading"`` — what the table's sensors report (``enc_phi``, ``gyro_w``,
  ``acc_t``, ``acc_c``, ``i_motor`` for ratetable's table); the estimators
  and controllers work from these;
* ``"truth"`` — the true motion (``phi``, ``w``, ``a``): only a simulated
  table has it; summaries and plots use it when present and do without it;
* ``"input"`` — what a simulation applied besides the command (the virtual
  sensors' random errors, the disturbance torque), recorded so that a run is
  reproducible; never fed to estimators or controllers.

Readings and truth come first in a frame, inputs last, so the loop hands its
controller the leading part of a row without copying the rest.

Frames are written in place into a :class:`FrameBlock` (consecutive samples,
one row each, column 0 the time [s]), so that a fast source (the FMU with
the C integrator) writes straight into the recording: ``read(block, i)``
writes sample ``block.k0 + i`` into row ``i``; it must be the source's next
sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ratetable.errors import ConfigError, LifecycleError

__all__ = ["Channel", "FrameBlock", "TableSource", "CHANNEL_KINDS", "STATES"]

#: Kinds of a frame channel (see the module docstring).
CHANNEL_KINDS = ("reading", "truth", "input")
#: Lifecycle states of a source.
STATES = ("configured", "inactive", "active", "stopped", "closed")


@dataclass(frozen=True)
class Channel:
    """One named channel of a frame.

    name : the vocabulary's name (``enc_phi``, ``gyro_w``, ``w``, ...).
    unit : its unit as the source declares it (SI; ``"1"`` for dimensionless,
        accelerometer readings in g carry ``"1"`` and say ``[g]`` in the description).
    description : one line.
    kind : one of :data:`CHANNEL_KINDS`.
    """

    name: str
    unit: str
    description: str = ""
    kind: str = "reading"

    def __post_init__(self):
        if self.kind not in CHANNEL_KINDS:
            raise ConfigError(f"channel {self.name!r}: kind must be one of {CHANNEL_KINDS}, got {self.kind!r}")
        if not self.name or self.name == "t":
            raise ConfigError(f"channel name {self.name!r} is reserved or empty ('t' is the frame's time)")

    def as_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "description": self.description, "kind": self.kind}


class FrameBlock:
    """Consecutive frames ``k0 .. k0 + rows - 1`` of a run, one float64 row each.

    Column 0 is the time ``t`` [s], then the channels in declared order.

    Parameters
    ----------
    channels : the source's :attr:`TableSource.channels`.
    rows : number of frames the block holds.
    k0 : sample index of row 0.
    """

    def __init__(self, channels: Sequence[Channel], rows: int, k0: int = 0):
        if not (isinstance(rows, int) and rows >= 1):
            raise ConfigError(f"a frame block needs rows >= 1, got {rows!r}")
        self.channels = tuple(channels)
        self.names = ("t",) + tuple(c.name for c in self.channels)
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"channel names are not unique: {list(self.names)}")
        kinds = [c.kind for c in self.channels]
        if "input" in kinds and any(k != "input" for k in kinds[kinds.index("input"):]):
            raise ConfigError("a source must declare its input channels after its readings and truth")
        #: columns ``t`` + readings + truth: the part of a row a controller sees
        self.n_measured = 1 + sum(k != "input" for k in kinds)
        self.rows, self.k0 = rows, int(k0)
        self.data = np.zeros((rows, len(self.names)))
        self._col = {n: j for j, n in enumerate(self.names)}

    def index(self, name: str) -> int:
        """Column of channel ``name`` (``"t"`` is column 0)."""
        try:
            return self._col[name]
        except KeyError:
            raise KeyError(f"no channel {name!r} in this frame; channels: {', '.join(self.names)}") from None

    def column(self, name: str) -> np.ndarray:
        """View of one channel over the block's rows."""
        return self.data[:, self.index(name)]

    def frame(self, i: int) -> dict[str, float]:
        """Row ``i`` as ``{name: value}`` (``t`` included)."""
        return dict(zip(self.names, self.data[i].tolist()))


class TableSource:
    """Base class of table sources: lifecycle and declared channels.

    Subclasses set :attr:`channels` (readings, then truth, then inputs) and
    implement ``_open(dt, n)``, ``_read(block, i)``, ``_write(v_cmd)`` and
    optionally ``_stop()``, ``_close()``, :meth:`describe`.  The public
    ``read``/``write`` are bound to those implementations only in the states
    that allow them (the loop fetches them once per run, so the check costs
    nothing per period).
    """

    #: ``[source] kind`` of this source.
    kind = "source"
    #: channels of every frame (set by the subclass).
    channels: tuple[Channel, ...] = ()
    #: the command the loop writes each period.
    command = Channel("v_cmd", "V", "Amplifier command voltage", "input")

    def __init__(self) -> None:
        self.state = "configured"
        self.dt = float("nan")
        self.n_planned: int | None = None

    # -- declared data -------------------------------------------------------------------
    def names(self, kind: str | None = None) -> tuple[str, ...]:
        """Channel names, all or of one kind."""
        return tuple(c.name for c in self.channels if kind is None or c.kind == kind)

    @property
    def has_truth(self) -> bool:
        """True when frames carry the true motion (a simulated table)."""
        return bool(self.names("truth"))

    @property
    def properties(self) -> Mapping[str, float]:
        """Known physical properties of the table by vocabulary name (e.g. ``r``, the accelerometers'
        radius [m]) that estimators need; a simulated table gives its model's parameters."""
        return {}

    @property
    def initial_rate(self) -> float:
        """The rate at sample 0 [rad/s], known to the source (a table at rest: 0)."""
        return 0.0

    def describe(self) -> dict:
        """Metadata of the run for the recording (JSON-serialisable): kind, channels, transport details."""
        return {"kind": self.kind, "channels": [c.as_dict() for c in self.channels], "state": self.state}

    # -- lifecycle -----------------------------------------------------------------------
    def _need(self, *states: str) -> None:
        if self.state not in states:
            raise LifecycleError(f"{type(self).__name__} is {self.state}; this call needs it "
                                 f"{' or '.join(states)}")

    def open(self, dt: float, n: int | None = None) -> None:
        """configured/stopped -> inactive: prepare a run of ``n`` periods of ``dt`` [s] (readings allowed)."""
        self._need("configured", "stopped")
        if not (dt > 0 and np.isfinite(dt)):
            raise ConfigError(f"loop period must be a positive number of seconds, got {dt!r}")
        self.dt, self.n_planned = float(dt), n
        self._open(float(dt), n)
        self.__dict__.pop("write", None)
        self.read = self._read
        self.state = "inactive"

    def activate(self) -> None:
        """inactive -> active: commands accepted from now on."""
        self._need("inactive")
        self._activate()
        self.write = self._write
        self.state = "active"

    def stop(self) -> None:
        """active/inactive -> stopped: no more frames or commands in this run."""
        self._need("inactive", "active")
        self.__dict__.pop("read", None)
        self.__dict__.pop("write", None)
        self._stop()
        self.state = "stopped"

    def close(self) -> None:
        """Release the transport (any state; idempotent)."""
        if self.state == "closed":
            return
        self.__dict__.pop("read", None)
        self.__dict__.pop("write", None)
        try:
            self._close()
        finally:
            self.state = "closed"

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- per period (rebound to _read/_write in the states that allow them) ----------------
    def read(self, block: FrameBlock, i: int) -> None:
        """Write the next frame (sample ``block.k0 + i``) into row ``i`` of ``block``."""
        self._need("inactive", "active")

    def write(self, v_cmd: float) -> None:
        """Hold the command ``v_cmd`` [V] over this period; the next :meth:`read` is the next sample."""
        self._need("active")

    # -- hooks -----------------------------------------------------------------------------
    def _open(self, dt: float, n: int | None) -> None:
        raise NotImplementedError

    def _activate(self) -> None:
        pass

    def _read(self, block: FrameBlock, i: int) -> None:
        raise NotImplementedError

    def _write(self, v_cmd: float) -> None:
        raise NotImplementedError

    def _stop(self) -> None:
        pass

    def _close(self) -> None:
        pass
