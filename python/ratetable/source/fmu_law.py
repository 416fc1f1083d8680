"""A built-in control law inside the simulated table's compiled period loop (C RK4 fast path).

:meth:`ratetable.source.fmu_table.FmuTable.compiled_law` turns a
:class:`ratetable.loop.compiled.LawSpec` into a :class:`NativeLaw` when the
run's frames are the C helper's alone: the C RK4 backend, FMU-side sensors
(or none), no sensors computed in Python, and every channel the law reads an
FMU output.  The sensor noise is a block source (written into the frame block
when it is bound), or :class:`ratetable.source.noise.SensorNoise`, whose
encoder noise depends on the true angle: its motion-independent rows and the
encoder's unquantised errors of every law index come per chunk
(:meth:`~ratetable.source.noise.SensorNoise.rows`), and ``law.c`` computes
``n_enc`` per period from the angle state as :meth:`~ratetable.source.noise.SensorNoise.sample`
does (law index, ``dA0``, quantisation, Python's float operations).  Then
:meth:`NativeLaw.periods` runs a chunk of periods in one call of ``rt_loop``
(``plant/law.c``): per period the same ``rt_sample``, law and ``rt_advance``
as the per-period path, the noise inputs read from the frame block (the
noise source's block, written when the block is bound), the disturbance
torque from its column.  A step event returns to Python at its period, where
the solver's own :meth:`~ratetable.plant.solvers.RK4Solver.continue_after_step_event`
finishes it, as on the per-period path.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ratetable.errors import ConfigError
from ratetable.plant.native import (FF_MODES, LAW_KINDS, RT_FF_FAILED, RT_MAXFFW, RT_STEP_EVENT, RtLaw,
                                    encoder_struct, load_function)

__all__ = ["NativeLaw", "native_law"]


def native_law(table, spec) -> "NativeLaw | str":
    """A :class:`NativeLaw` of ``spec`` on the opened ``table`` (an FmuTable), or why it cannot run one."""
    if not table.fast:
        return f"the solver is {table.plant.solver.name}, not the C RK4 helper"
    enc = None
    if table._per_step:
        noise = table.noise
        if not callable(getattr(noise, "rows", None)) or getattr(noise, "exact", False):
            return f"the sensor noise ({type(noise).__name__}) is drawn per period in Python"
        if type(table._iphi) is not int:
            return "the true angle is no single state of the FMU (the encoder noise needs it)"
        enc = encoder_struct(noise.encoder_model(), table._iphi, table._col_noise)
        if isinstance(enc, str):
            return enc
    if table.extra is not None:
        return "sensors computed by the Python sensor model are in the frame"
    names = table.names()
    cols = {}
    for ch in spec.channels:
        j = 1 + names.index(ch) if ch in names else -1
        if not 1 <= j < table._col_extra:
            return f"the law reads {ch!r}, which is not an FMU output of this table"
        cols[ch] = j
    if (spec.kind, spec.mode) not in LAW_KINDS:
        return f"no compiled law {spec.kind!r} / {spec.mode!r}"
    ff = None
    if spec.ff_model is not None:  # the model feed-forward's CasADi function as C (compiled once, cached)
        src, name, n_work = spec.ff_model.c_source()
        if n_work > RT_MAXFFW:
            return f"the model feed-forward needs {n_work} work entries (the compiled loop has {RT_MAXFFW})"
        ff = load_function(src, name)
    return NativeLaw(table, spec, cols, enc, ff)


class NativeLaw:
    """``spec`` run by ``rt_loop`` on ``table`` (see module docstring); its state lives in C during the run and
    is written back into the Python controller after every call."""

    def __init__(self, table, spec, cols: dict, enc=None, ff=None) -> None:
        self.table, self.spec = table, spec
        self._ff_lib = ff  # (library, address): kept loaded while the law runs
        self._enc = enc  # RtEncoder: the encoder noise computed per period in C (a per-step noise source)
        self._enc_ref = ctypes.byref(enc) if enc is not None else None
        L = self._law = RtLaw()
        L.kind = LAW_KINDS[(spec.kind, spec.mode)]
        L.col_y = cols[spec.feedback]
        L.col_phi = cols.get(spec.angle_feedback, 0)
        L.col_i = cols.get(spec.current, 0)
        L.has_ff, L.has_phi_ref = int(spec.has_ff), int(spec.has_phi_ref)
        for k, v in spec.gains.items():
            setattr(L, k, float(v))
        L.ff_mode, L.needs_current, L.ff_lead = FF_MODES[spec.ff_mode], int(spec.needs_current), float(spec.ff_lead)
        L.ff_fn = ff[1] if ff is not None else None
        ints = {f[0] for f in RtLaw._fields_ if f[1] is ctypes.c_int64}
        for k, v in spec.state().items():
            setattr(L, k, int(v) if k in ints else float(v))
        self._ref = ctypes.byref(L)
        self._names = [f[0] for f in RtLaw._fields_ if f[0] in spec.state()]
        self._loop = table.plant.solver.lib.rt_loop
        self._col_tau = len(table.names()) if table._has_tau else -1  # the block's last column
        self._done = ctypes.c_int64(0)

    def periods(self, block, i0: int, m: int, refs: np.ndarray, w_ref: np.ndarray,
                v_cmd: np.ndarray) -> tuple[int, BaseException | None]:
        """Rows ``i0 .. i0 + m - 1`` of ``block`` (their references from column ``i0`` of ``refs``, the
        ``(6, rows)`` array of :attr:`LawSpec.references <ratetable.loop.compiled.LawSpec>`; commands and
        references into ``v_cmd[i0:]``, ``w_ref[i0:]``); returns (rows done, the exception that ended it)."""
        t = self.table
        k = t._k
        if k + m > t._n:
            return 0, ConfigError(f"the run was opened for {t._n} periods; sample {t._n} is past its end")
        if block is not t._blk:
            t._bind(block)
        if block.k0 + i0 != k:
            return 0, ConfigError(f"row {i0} of a block starting at sample {block.k0} is not the next sample {k}")
        off = 8 * i0
        if self._enc is not None:  # the motion-independent noise into the block, the encoder's e_i for C
            noise, e = t.noise.rows(k, m)
            j = t._col_noise
            block.data[i0:i0 + m, j + 1:j + 4] = noise[:, 1:4]
            self._e = np.ascontiguousarray(e)  # kept alive over the call
            self._enc.e, self._enc.e_stride = self._e.ctypes.data, m
        rc = self._loop(t._cref, self._ref, self._enc_ref, t._hold_ptr, t._base + i0 * t._stride, t._stride // 8,
                        t._col_noise, self._col_tau, k, m, t.dt, t._nsub, refs.ctypes.data + off, refs.shape[1],
                        w_ref.ctypes.data + off, v_cmd.ctypes.data + off, ctypes.byref(self._done))
        done = self._done.value
        t._k = k + done
        L = self._law
        self.spec.load({n: getattr(L, n) for n in self._names})
        if rc == RT_STEP_EVENT:  # the FMU asked for event mode after a substep of period k + done - 1
            rc = t.plant.solver.continue_after_step_event(t._k * t.dt, t.dt / t._nsub)
            if rc:
                return done, t._ctx.error(f" (period {t._k - 1})")
        elif rc == RT_FF_FAILED:  # ModelFeedForward.__call__'s error, raised where the Python law would
            phi, w, a, res = L.ff_fail
            return done, ConfigError(f"feed-forward: the amplifier cannot hold w = {w!r} rad/s, a = {a!r} rad/s2 "
                                     f"at phi = {phi!r} rad (voltage Newton residual {res!r} V)")
        elif rc:
            return done, t._ctx.error(f" (period {t._k})")
        return done, None
