"""A simulated table: the FMU plant, its solver, the virtual sensors' errors and the truth.

:class:`FmuTable` is the only place that knows FMU inputs, solvers and how
the virtual sensors' random errors get into the readings (as FMU inputs:
the product's FMU contains the sensor models, see fmu/readme.md).  To the
loop it is a :class:`~ratetable.source.base.TableSource` like any other.

Frame layout (one row per sample ``k``, ``t_k = k dt``)::

    t | FMU outputs (readings; truth phi, w, a) | noise inputs n_enc n_gyro n_at n_ac | tau_dist

Order within a period, as before the source existed (docs/closed_loop.md):
``read`` sets the sensor-noise inputs of sample ``k`` and reads every output
at ``t_k`` (so the noise just set is in the readings); ``write(v)`` sets
``v_cmd = v`` and ``tau_dist(t_k)`` and integrates to ``t_{k+1}`` with both
held.

With the C RK4 solver both are one ctypes call into the helper
(:mod:`ratetable.plant.native`) that reads the noise from, and writes the
outputs into, the frame block's row directly; a motion-independent noise
source is drawn for the whole run at :meth:`open` and written into each
bound block at once.  Any other solver runs the same sequence through the
:class:`~ratetable.plant.Plant` API.  The true angle that a per-step noise
source needs (encoder sectors, quantisation) is the FMU output ``phi``; the
state it equals is found once, by probing the FMU, never assumed to be
state 0.
"""

from __future__ import annotations

import ctypes
import math
from typing import Callable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from ratetable.errors import ConfigError, FmuError
from ratetable.plant.native import RT_STEP_EVENT, encoder_struct
from ratetable.plant.plant import Plant
from ratetable.plant.solvers import RK4Solver
from ratetable.sensors.run import NOISE_INPUTS
from ratetable.source.base import Channel, FrameBlock, TableSource
from ratetable.source.interface import NOISE_NAMES, SENSOR_OUTPUTS, FmuInterface

__all__ = ["FmuTable", "NoiseSource", "ExtraReadings", "NOISE_INPUTS", "TRUTH", "COMMAND_INPUT",
           "DISTURBANCE_INPUT"]

#: Fraction of I_max from which a chunk reports a "current_limit" event.
CURRENT_LIMIT_FRACTION = 0.9
#: FMU outputs that are the true motion (frame channels of kind "truth").
TRUTH = ("phi", "w", "a")
#: FMU input the loop's command goes to.
COMMAND_INPUT = "v_cmd"
#: FMU input of the external disturbance torque [N.m].
DISTURBANCE_INPUT = "tau_dist"


@runtime_checkable
class NoiseSource(Protocol):
    """Virtual-sensor errors of a run: FMU noise inputs per sample and per-run parameter draws.

    Either in blocks (``block(start, n) -> array (n, 4)`` for samples
    ``start .. start + n - 1``, when the noise does not depend on the motion
    -- fastest; asked for chunk by chunk, so memory stays flat), or per step (``sample(k, phi) -> 4
    floats``, when it depends on the true angle, e.g. encoder quantisation).
    ``parameters()`` returns the per-run FMU parameter draws (biases, scale
    factors), applied before the run.
    """

    #: True when :meth:`sample` must be called per step (noise depends on phi).
    per_step: bool

    def reset(self, n: int, dt: float) -> None:
        """Start a run of ``n`` samples at period ``dt`` [s] (re-seeds)."""

    def parameters(self) -> Mapping[str, float]:
        """Per-run FMU parameter values (e.g. ``{"b_g": ..., "M_g": ...}``)."""

    def block(self, start: int, n: int) -> np.ndarray:
        """Noise inputs of samples ``start .. start + n - 1``, shape ``(n, 4)``, order :data:`NOISE_INPUTS`
        (a function of the sample index: a range may be asked for again, chunks may end early)."""

    def sample(self, k: int, phi: float) -> Sequence[float]:
        """Noise inputs of sample ``k`` given the true angle ``phi`` [rad]."""


class ExtraReadings:
    """Readings of sensors the FMU does not have, from the Python sensor model on the FMU's true motion.

    The suite's extra sensors (:class:`ratetable.sensors.SensorSpec`, a
    second gyro) become reading channels ``SensorSpec.channel`` of the
    frame, written after each read from the sample's true ``phi``, ``w``,
    ``a`` (:class:`ratetable.sensors.ExtraSensors`: the same per-run draws
    and equations as every other simulation; draws keyed by the sensor's
    name and ``seed``).

    Parameters
    ----------
    suite : ratetable.sensors.SensorSuite with ``extra`` sensors.
    seed : seed of the run's draws.
    ideal : no errors (``[sensors] enabled = false``): readings are the truth's exact image.
    roles : also the suite's four FMU sensors (``enc_phi``, ``gyro_w``, ``acc_t``, ``acc_c``), for a
        plant-only FMU (one without ratetable's sensors): the same draws, keyed by role, as the FMU's
        noise inputs would get.
    """

    def __init__(self, suite, seed: int, ideal: bool = False, roles: bool = False) -> None:
        from ratetable.sensors import KINDS, ROLES

        if not suite.extra and not roles:
            raise ConfigError("ExtraReadings: the suite has no extra sensors")
        self.suite, self.seed, self.ideal, self.roles = suite, seed, bool(ideal), bool(roles)
        fitted = [(role, kind, suite.grade(role), out) for role, (kind, out, _, _) in ROLES.items()] if roles else []
        fitted += [(s.name, s.kind, s.grade, s.channel) for s in suite.extra]
        self.channels = tuple(Channel(ch, KINDS[kind].unit, f"{name}: {KINDS[kind].description} "
                                      f"({getattr(grade, 'name', '')}, Python sensor model on the true motion)",
                                      "reading") for name, kind, grade, ch in fitted)
        self._x = None

    def reset(self, n: int, dt: float, r: float) -> None:
        """Draw the run (``n`` samples at period ``dt`` [s], accelerometer radius ``r`` [m])."""
        from ratetable.sensors import ExtraSensors, SensorRun

        if abs(dt - self.suite.T0) > 1e-12 * dt:
            raise ConfigError(f"sensor suite T0 = {self.suite.T0!r} s differs from the loop period {dt!r} s")
        self._x = ExtraSensors(SensorRun(self.suite, seed=self.seed), n, r, ideal=self.ideal, roles=self.roles)
        self.readings = self._x.readings


def _unit(u: str) -> str:
    return u if u else "1"


class FmuTable(TableSource):
    """The table FMU as a table source.

    Parameters
    ----------
    plant : the FMU plant (its solver chosen); the table owns it from now on and closes it.
    noise : virtual-sensor noise, or None (noise inputs 0: ideal sensors).
    tau_dist : disturbance torque [N.m], constant or a function of ``t`` [s].
    parameters : FMU parameter overrides applied at every run (default: the
        plant's own overrides; the noise source's per-run draws are applied on top).
    extra : sensors the FMU does not have (:class:`ExtraReadings`), or None:
        reading channels after the FMU's outputs, computed from its truth
        after each read (none: the read is the FMU's alone, at full speed).
        A plant-only FMU gets its four sensors this way (``ExtraReadings(..., roles=True)``).
    names : the interface names (:class:`~ratetable.source.interface.FmuInterface`, or its
        ``[source.map]``: interface name -> FMU name); frame channels carry the interface names.
    r : accelerometers' radius [m] when the FMU has no parameter ``r`` (a plant-only FMU), else None.
    """

    kind = "fmu"

    def __init__(self, plant: Plant, *, noise: NoiseSource | None = None,
                 tau_dist: float | Callable[[float], float] = 0.0, parameters: Mapping[str, float] | None = None,
                 extra: ExtraReadings | None = None, names: FmuInterface | Mapping[str, str] | None = None,
                 r: float | None = None):
        super().__init__()
        self.plant, self.noise, self.tau_dist, self.extra = plant, noise, tau_dist, extra
        self.parameters = dict(plant.overrides if parameters is None else parameters)
        f = plant.fmu
        iface = names if isinstance(names, FmuInterface) else FmuInterface(f, names)
        self.interface = iface
        fn = self._fn = iface.fmu_name
        wants_tau = callable(tau_dist) or tau_dist != 0.0
        # every variable this run needs, checked at once (one error listing all that is missing)
        features = {"the loop's command": [COMMAND_INPUT], "the true motion (recorded; the initial rate)": ["phi", "w"]}
        if noise is not None:
            features["virtual sensors inside the FMU ([sensors] enabled = true)"] = list(SENSOR_OUTPUTS + NOISE_NAMES)
        if extra is not None:
            features["sensors computed from the true motion (Python sensor model)"] = list(TRUTH)
        if wants_tau:
            features["a disturbance torque ([disturbance] torque)"] = [DISTURBANCE_INPUT]
        drawn = {}
        if noise is not None and hasattr(noise, "parameter_names"):
            drawn["per-run sensor draws ([sensors] enabled = true)"] = list(noise.parameter_names())
        iface.check(features, drawn)
        if r is not None and iface.has("r"):
            raise ConfigError(f"{f.path.name} has its own parameter r ({fn('r')!r}): set it as a plant parameter, "
                              f"not as the sensors' radius")
        self._r = r
        self._noise_names = tuple(fn(n) for n in NOISE_INPUTS if iface.has(n))
        self._has_tau = iface.has(DISTURBANCE_INPUT)
        outs = list(plant.output_names)
        # interface outputs the FMU declares as local variables are read too
        outs += [fn(n) for n in TRUTH + ("i_motor",) + SENSOR_OUTPUTS if iface.has(n) and fn(n) not in outs]
        self._outputs = tuple(outs)

        def chan(name: str, kind: str) -> Channel:
            v = f.variables[name]
            own = iface.interface_name(name)
            desc = v.description if own == name else f"{v.description} (FMU: {name})".lstrip()
            return Channel(own, _unit(v.unit), desc, kind)

        readings = [chan(n, "truth" if iface.interface_name(n) in TRUTH else "reading") for n in self._outputs]
        self._n_extra = 0
        if extra is not None:
            taken = [c.name for c in extra.channels if c.name in {c.name for c in readings}]
            if taken:
                raise FmuError(f"{f.path.name}: sensor channel {taken[0]!r} computed by the Python sensor model "
                               f"is an FMU output")
            readings += list(extra.channels)
            self._n_extra = len(extra.channels)
            self._col_truth = [1 + self._outputs.index(fn(n)) for n in TRUTH]
        inputs = [chan(n, "input") for n in self._noise_names]
        if self._has_tau:
            inputs.append(chan(fn(DISTURBANCE_INPUT), "input"))
        self.channels = tuple(readings + inputs)
        self.command = chan(fn(COMMAND_INPUT), "input")
        self._hold_names = (fn(COMMAND_INPUT),) + ((fn(DISTURBANCE_INPUT),) if self._has_tau else ())
        self._col_extra = 1 + len(self._outputs)  # extra readings: columns [_col_extra, _col_noise)
        self._col_noise = self._col_extra + self._n_extra
        self._iphi: int | None | bool = False  # False: not probed yet; None: phi is no single state
        solver = plant.solver
        self.fast = isinstance(solver, RK4Solver) and solver.backend == "c"
        # Co-Simulation: no get after a set without a doStep between (FMI 2.0 section 4.2.4), so the virtual
        # sensors' errors are added to the readings outside the FMU (the FMU's sensors add them linearly:
        # reading = f(truth, draws) + n), the noise inputs stay 0
        self._noise_outside = f.interface == "cs"
        self._col_noisy = [1 + self._outputs.index(fn(r)) for r in SENSOR_OUTPUTS] \
            if self._noise_outside and noise is not None else []
        self._run_params: dict[str, float] = {}
        self._w0 = 0.0
        self._blk = None
        self._k = 0

    # -- what the source knows -------------------------------------------------------------
    @property
    def properties(self) -> Mapping[str, float]:
        """The FMU's parameter values for this run (overrides and per-run draws included), under the FMU's
        names and, for mapped ones, the interface names; ``r`` the sensors' radius given for a plant-only FMU."""
        p = self.plant.parameters
        p.update({k: p[v] for k, v in self.interface.map.items() if v in p})
        if self._r is not None:
            p["r"] = float(self._r)
        return p

    @property
    def initial_rate(self) -> float:
        """True rate at t = 0 [rad/s]: the FMU output ``w`` after the reset (before the first run: after a
        reset with the overrides; the per-run draws do not move the table)."""
        if self.state == "configured":
            self.plant.reset(self.parameters)
            w = self._fn("w")
            return float(self.plant.get(w)[w])
        return self._w0

    def describe(self) -> dict:
        p, s = self.plant, self.plant.solver
        d = super().describe()
        d.update({"fmu": str(p.fmu.path), "solver": s.name, "fast_path": self.fast,
                  "parameters": dict(self._run_params), "plant_parameters": p.parameters,
                  "initial_rate": self._w0,
                  "final_state": dict(zip(p.state_names, map(float, p.x))),
                  "angle_state": p.state_names[self._iphi] if type(self._iphi) is int else None,
                  "interface_map": dict(self.interface.map),
                  "sensors": "fmu" if self.noise is not None or self.interface.has_sensors else
                  ("python" if self.extra is not None and self.extra.roles else "none")})
        if self.extra is not None:
            d["extra_sensors"] = [c.name for c in self.extra.channels]
        if isinstance(s, RK4Solver) and self.dt == self.dt:
            d["rk4_substeps"] = s.substeps(self.dt)
        return d

    # -- lifecycle -------------------------------------------------------------------------
    def _open(self, dt: float, n: int | None) -> None:
        if n is None or n < 1:
            raise ConfigError(f"a simulated table needs the number of periods of the run, got {n!r}")
        p = self.plant
        params = dict(self.parameters)
        if self.noise is not None:
            self.noise.reset(n, dt)
            params.update(self.noise.parameters())
        p.reset(params)
        self._run_params = params
        fn = self._fn
        if self._iphi is False:
            self._iphi = self._probe_state(fn("phi")) if p.fmu.nx else None
        self._w0 = float(p.get(fn("w"))[fn("w")])
        self._i_max = p.parameters.get(fn("I_max")) if "i_motor" in self.names() else None
        self._tau0 = 0.0 if callable(self.tau_dist) else float(self.tau_dist)
        self._tau: list[float] = []
        self._k0 = 0
        self._n = n
        self._k = 0
        self._blk = None
        self._per_step = self.noise is not None and self.noise.per_step
        self._noise_sample = self.noise.sample if self._per_step else None
        if self.fast:
            self._setup_native()
        if self.extra is not None:
            r = self._r if self._r is not None else self.plant.parameters.get(fn("r"))
            self.extra.reset(n, dt, float(r) if r is not None else math.nan)
            self._read_fmu = self._read_native if self.fast else type(self)._read.__get__(self)
            self._read = self._read_with_extra

    def _read_with_extra(self, block: FrameBlock, i: int) -> None:
        # the FMU's read, then the extra sensors' readings from the truth of the same row
        k = self._k
        self._read_fmu(block, i)
        row = block.data[i]
        cp, cw, ca = self._col_truth
        e0 = self._col_extra
        row[e0:e0 + self._n_extra] = self.extra.readings(k, float(row[cp]), float(row[cw]), float(row[ca]))

    def _probe_state(self, output: str) -> int | None:
        """Index of the continuous state that the output ``output`` equals (two distinct probes)."""
        p = self.plant
        x0 = p.x.copy()
        nx = len(x0)
        hits = None
        try:
            for probe in (1.0 + 0.37 * np.arange(nx), -2.0 - 0.61 * np.arange(nx)[::-1]):
                p.fmu.set_x(probe)
                v = float(p.get(output)[output])
                js = {j for j in range(nx) if v == probe[j]}
                hits = js if hits is None else hits & js
        finally:
            p.fmu.set_x(x0)
            p.solver.reset(p.time)
        return next(iter(hits)) if hits is not None and len(hits) == 1 else None

    def _setup_native(self) -> None:
        p = self.plant
        solver: RK4Solver = p.solver
        c = solver.ctx
        for arr, names in ((c.hold_vr, self._hold_names), (c.noise_vr, self._noise_names),
                           (c.y_vr, self._outputs)):
            for j, vr in enumerate(p.fmu.vr(names)):
                arr[j] = vr
        c.n_hold, c.n_noise, c.n_y = len(self._hold_names), len(self._noise_names), len(self._outputs)
        solver.reset(p.time)
        self._nsub = solver.substeps(self.dt)
        self._hold = (ctypes.c_double * len(self._hold_names))()
        if self._has_tau:
            self._hold[1] = self._tau0
        self._tau_varies = self._has_tau and callable(self.tau_dist)
        self._hold_ptr = ctypes.addressof(self._hold)
        c.n_rhs = 0
        self._ctx, self._cref, self._x = c, solver.ctx_ref, c.x
        self._rt_sample, self._rt_advance = solver.lib.rt_sample, solver.lib.rt_advance
        self._off_noise = 8 * self._col_noise
        self._read, self._write = self._read_native, self._write_native
        # per-step sensor noise (SensorNoise): its rows per chunk, n_enc from the angle state in C (rt_noise_row,
        # law.c's computation for the compiled loop: the values of noise.sample, without Python per period)
        self._nz = None
        if self._per_step and type(self._iphi) is int and callable(getattr(self.noise, "rows", None)) \
                and not getattr(self.noise, "exact", False):
            enc = encoder_struct(self.noise.encoder_model(), self._iphi, 0)
            if not isinstance(enc, str):
                self._nz = [0, 0, enc, None, None]  # chunk [c0, c1), encoder, its rows and errors (kept alive)
                self._nz_ref = ctypes.byref(enc)
                self._rt_noise_row = solver.lib.rt_noise_row

    def _bind(self, block: FrameBlock) -> None:
        if block.names[1:] != self.names():
            raise ConfigError("frame block was made for other channels than this source's")
        if not block.data.flags["C_CONTIGUOUS"]:
            raise ConfigError("frame block must be C-contiguous")
        k0, rows = block.k0, block.rows
        if not (k0 <= self._k < k0 + rows):
            raise ConfigError(f"frame block holds samples {k0}..{k0 + rows - 1}; the next sample is {self._k}")
        m = max(0, min(rows, self._n - k0))
        d = block.data
        t = np.arange(k0, k0 + m) * self.dt  # t_k = k dt exactly, not accumulated
        d[:m, 0] = t
        if self.noise is not None and not self.noise.per_step:
            blk = np.asarray(self.noise.block(k0, m), dtype=float)
            if blk.shape != (m, len(NOISE_INPUTS)):
                raise ConfigError(f"noise block has shape {blk.shape}, expected {(m, len(NOISE_INPUTS))}")
            j = self._col_noise
            d[:m, j:j + len(NOISE_INPUTS)] = blk
        if self._has_tau:
            self._tau = [float(self.tau_dist(tk)) for tk in t.tolist()] if callable(self.tau_dist) \
                else [self._tau0] * m
            self._k0 = k0
            d[:m, -1] = self._tau
        self._blk = block
        self._base, self._stride = d.ctypes.data, d.strides[0]

    def _read(self, block: FrameBlock, i: int) -> None:
        k = self._k
        if k >= self._n:
            raise ConfigError(f"the run was opened for {self._n} periods; sample {k} is past its end")
        if block is not self._blk:
            self._bind(block)
        p = self.plant
        if block.k0 + i != k:
            raise ConfigError(f"row {i} of a block starting at sample {block.k0} is not the next sample {k}")
        d = block.data
        j = self._col_noise
        if self._per_step:
            d[i, j:j + 4] = self.noise.sample(k, self._phi_now())
        if self._noise_outside:
            d[i, 1:self._col_extra] = p.fmu.get(self._outputs)
            if self._col_noisy:
                d[i, self._col_noisy] += d[i, j:j + len(NOISE_INPUTS)]
            return
        if self._noise_names:
            p.set_inputs(dict(zip(self._noise_names, d[i, j:j + len(self._noise_names)].tolist())))
        d[i, 1:self._col_extra] = p.fmu.get(self._outputs)

    def _read_native(self, block: FrameBlock, i: int) -> None:
        # the hot path: one ctypes call; noise read from and outputs written into the block's row
        k = self._k
        if k >= self._n:
            raise ConfigError(f"the run was opened for {self._n} periods; sample {k} is past its end")
        if block is not self._blk:
            self._bind(block)
        row = self._base + i * self._stride
        if self._per_step:
            nz = self._nz
            if nz is not None:
                if not nz[0] <= k < nz[1]:
                    self._noise_chunk(k)
                self._rt_noise_row(self._cref, self._nz_ref, nz[3], k - nz[0], row + self._off_noise)
            else:
                j = self._col_noise
                block.data[i, j:j + 4] = self._noise_sample(k, self._x[self._iphi] if self._iphi is not None
                                                            else self._phi_now())
        if self._rt_sample(self._cref, row + self._off_noise, row + 8):
            raise self._ctx.error(f" (sample {k})")

    def _noise_chunk(self, k: int) -> None:
        """The per-step noise's rows of samples ``k ..`` (a chunk of ``noise.CHUNK``) for ``rt_noise_row``."""
        from ratetable.source.noise import CHUNK

        m = max(1, min(CHUNK, self._n - k))
        rows, e = self.noise.rows(k, m)
        rows, e = np.ascontiguousarray(rows, dtype=float), np.ascontiguousarray(e, dtype=float)
        enc = self._nz[2]
        enc.e, enc.e_stride = e.ctypes.data, m
        self._nz[:] = [k, k + m, enc, rows.ctypes.data, (rows, e)]

    def _phi_now(self) -> float:
        """True angle [rad] at the current sample (the output ``phi``; its state when one was found)."""
        if self._iphi is not None:
            return float(self.plant.x[self._iphi])
        phi = self._fn("phi")
        return float(self.plant.get(phi)[phi])

    def _write(self, v_cmd: float) -> None:
        k = self._k
        p = self.plant
        hold = self._hold_names
        vals = {hold[0]: float(v_cmd)}
        if self._has_tau:
            vals[hold[1]] = self._tau[k - self._k0]
        p.set_inputs(vals)
        p.advance_to((k + 1) * self.dt, dt_nominal=self.dt)  # t_{k+1} = (k+1) dt exactly, not accumulated
        self._k = k + 1

    def _write_native(self, v_cmd: float) -> None:
        k = self._k
        h = self._hold
        h[0] = v_cmd
        if self._tau_varies:
            h[1] = self._tau[k - self._k0]
        rc = self._rt_advance(self._cref, self._hold_ptr, (k + 1) * self.dt, self._nsub)
        if rc:
            if rc == RT_STEP_EVENT:  # the FMU asked for event mode after a substep
                rc = self.plant.solver.continue_after_step_event((k + 1) * self.dt, self.dt / self._nsub)
            if rc:
                raise self._ctx.error(f" (period {k})")
        self._k = k + 1

    def compiled_law(self, spec):
        """Run the built-in law ``spec`` (:class:`ratetable.loop.compiled.LawSpec`) inside the C period loop:
        a :class:`~ratetable.source.fmu_law.NativeLaw` (``periods(...)`` runs a chunk in one call), or a
        string saying why this run cannot (the per-period path then runs).  Call after :meth:`open`."""
        from ratetable.source.fmu_law import native_law

        return native_law(self, spec)

    def _stop(self) -> None:
        p = self.plant
        t = self._k * self.dt
        if self.fast:
            s = p.solver
            s.n_rhs += s.ctx.n_rhs
            s.ctx.n_rhs = 0
            held = {self._hold_names[0]: float(self._hold[0])}
            if self._has_tau:
                held[self._hold_names[1]] = float(self._hold[1])
            if self._blk is not None and self._noise_names and self._k:
                i = self._k - 1 - self._blk.k0
                if 0 <= i < self._blk.rows:
                    j = self._col_noise
                    held.update(zip(self._noise_names, self._blk.data[i, j:j + 4].tolist()))
            p.synchronise(t, held)
        elif not math.isclose(p.time, t, rel_tol=1e-12, abs_tol=1e-15):
            raise FmuError(f"plant time {p.time!r} != k dt = {t!r} after the run")
        self._blk = None

    def chunk_events(self, block: FrameBlock, rows: int) -> list[dict]:
        """Limit hits in the first ``rows`` frames of a chunk: the motor current at or beyond
        :data:`CURRENT_LIMIT_FRACTION` of the amplifier's ``I_max`` (its smooth fold-back holds the current
        below ``I_max`` itself: at 0.9 I_max it already opposes the command with ~20 V in the bundled model)."""
        i_max = self._i_max
        if i_max is None:
            return []
        i = block.column("i_motor")[:rows]
        hit = np.abs(i) >= CURRENT_LIMIT_FRACTION * i_max
        if not hit.any():
            return []
        j = int(np.argmax(hit))
        return [{"kind": "current_limit", "t": float(block.data[j, 0]), "samples": int(hit.sum()),
                 "I_max": float(i_max), "max_abs_i": float(np.max(np.abs(i)))}]

    def _close(self) -> None:
        self.plant.close()

    def __repr__(self) -> str:
        return f"FmuTable({self.plant.fmu.path.name}, solver={self.plant.solver.name}, state={self.state})"
