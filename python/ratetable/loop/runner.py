"""The discrete control loop: a controller at a fixed rate against a table source.

Period ``k`` (``t_k`` the frame's time), in this order:

1. ``source.read(block, i)``: the frame of sample ``k`` (readings, and the
   truth when the source is a simulation) into row ``i`` of the chunk's
   frame block (about one second of table time per chunk); a source that
   returns False has no frame for the period (a real table's link lost it):
   the row keeps the time and NaN readings, steps 2-4 are skipped;
2. optional rate estimator: ``w_est = estimator.update_rate(frame)`` (``update(frame).w`` when it has
   no ``update_rate``; previous value held if not finite); an estimator with an angle estimate
   (``angle()``, e.g. the windowed ML) also gives ``phi_est = estimator.angle()`` (held alike), the angle
   a position mode feeds back with ``angle_feedback = "phi_est"``;
3. ``v = controller.update(t_k, frame)``;
4. ``source.write(v)``: the command held over the period (a simulated table
   integrates to ``t_{k+1}``; a real one sends it);
5. record ``w_ref``, ``v_cmd`` and ``w_est`` (and ``phi_est``) of sample ``k``; a full chunk
   goes to the recorder (a run folder on disk, or memory), so a run's
   memory does not grow with its length.

**Compiled built-in laws.**  When the controller is a built-in law that
:func:`ratetable.loop.compiled.compiled_law` describes in plain numbers, no
estimator runs and the source can run that law inside its own compiled period
loop (``source.compiled_law(spec)``: :class:`~ratetable.source.fmu_table.FmuTable`
on the C RK4 with FMU-side sensors), steps 1-5 of a whole chunk are one call
into the source, with the references sampled for the chunk beforehand; the
trajectory is the per-period path's (tests/loop/test_compiled.py).
``compiled=False`` keeps the per-period path; ``meta["compiled_law"]`` says
which ran.

A stop request (:meth:`LoopRunner.request_stop`, e.g. Ctrl-C in ``ratetable
run``) ends the run at the end of the current period, ``interrupted``, with
everything recorded so far; an error in a period ends it ``failed`` with
the periods before it recorded, and is raised.

The loop knows nothing of FMUs, solvers or sockets: it sees the source's
lifecycle (:mod:`ratetable.source.base`) and its declared channels.  The
frame a controller or estimator gets is a plain ``{name: value}`` mapping of
the frame's readings and truth (and ``w_est``, ``phi_est`` when an estimator runs), built
from the block row the source wrote in place.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from ratetable.errors import ConfigError
from ratetable.loop.protocol import Controller
from ratetable.source.base import FrameBlock, TableSource

__all__ = ["LoopRunner", "Estimator", "FLUSH_S"]

#: A chunk is handed to the recorder when full or after this much wall time [s], whichever comes first.
FLUSH_S = 1.0

#: Optional rate estimator in the loop: the streaming protocol of :mod:`ratetable.estimators.stream`,
#: ``update(frame) -> Estimate`` (its ``.w`` [rad/s] is recorded as w_est); its ``reset()``, if any,
#: is called before sample 0 of every run, like the controller's.
Estimator = Any


class LoopRunner:
    """Run ``controller`` against a table ``source`` at the controller's rate.

    Parameters
    ----------
    source : the table (:class:`ratetable.source.base.TableSource`), configured or stopped.
    controller : see :class:`ratetable.loop.protocol.Controller`; its ``dt`` is the loop period.
    rate : loop rate [Hz]; if given, must equal ``1 / controller.dt``.
    estimator : optional rate estimator feeding ``frame["w_est"]`` (and ``frame["phi_est"]`` when it has ``angle()``)
        (its ``reset()``, if any, is called at the start of every run).
    progress : optional callable ``(k, n)`` called every 1000 periods.
    compiled : run a built-in law inside the source's compiled period loop where it applies (default);
        False: always the per-period path.
    """

    def __init__(self, source: TableSource, controller: Controller, *, rate: float | None = None,
                 estimator: Estimator | None = None, progress: Callable[[int, int], None] | None = None,
                 compiled: bool = True):
        dt = float(controller.dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError(f"controller period dt must be a positive number of seconds, got {controller.dt!r}")
        if rate is not None:
            if not (rate > 0 and math.isfinite(rate)):
                raise ConfigError(f"loop rate must be a positive number of Hz, got {rate!r}")
            if abs(dt - 1.0 / rate) > 1e-12 * dt:
                raise ConfigError(f"controller period dt = {controller.dt!r} s does not match the loop rate "
                                  f"{rate!r} Hz (dt = {1.0 / rate!r} s)")
        self.dt = dt
        self.source, self.controller = source, controller
        self.estimator, self.progress = estimator, progress
        self.compiled = bool(compiled)
        if getattr(controller, "angle_feedback", None) == "phi_est" and not callable(getattr(estimator, "angle", None)):
            raise ConfigError(f"angle feedback 'phi_est' is an estimator's angle estimate: the loop's estimator "
                              f"{type(estimator).__name__ if estimator is not None else 'None'} has none "
                              f"(no angle(); the windowed ML, [fusion] estimator = 'window', has one)")
        #: why the last run did not use the compiled period loop ("" when it did)
        self.compiled_reason = ""

    # -----------------------------------------------------------------------------------
    def request_stop(self) -> None:
        """Stop the running run at the end of the current period (e.g. from a SIGINT handler)."""
        self._stop[0] = True

    def run(self, duration: float, recorder=None, *, chunk: int | None = None):
        """Open the source, reset controller and estimator, run ``round(duration / dt)`` periods, stop.

        Parameters
        ----------
        duration : table time [s].
        recorder : where the frames go, chunk by chunk: a
            :class:`~ratetable.runfolder.RunRecorder` (a run folder on disk, memory flat), or
            None for an in-memory :class:`~ratetable.loop.recorder.MemorySink`.
        chunk : frames per chunk (default: one second of table time).

        Returns
        -------
        ``recorder.result()``: the :class:`~ratetable.loop.recorder.Recording` of an in-memory sink,
        the :class:`~ratetable.runfolder.RunFolder` of a run folder.  A run stopped by
        :meth:`request_stop` ends ``interrupted`` with the periods done; an error ends it ``failed``
        (the frames before it kept) and is raised.
        """
        from ratetable.loop.recorder import MemorySink

        n = int(round(duration / self.dt))
        if n < 1:
            raise ConfigError(f"run duration {duration!r} s is shorter than one loop period {self.dt!r} s")
        src, dt = self.source, self.dt
        sink = recorder if recorder is not None else MemorySink()
        rows = int(chunk) if chunk is not None else max(1, int(round(1.0 / dt)))
        src.open(dt, n)
        self.controller.reset()
        reset_estimator = getattr(self.estimator, "reset", None)
        if callable(reset_estimator):
            reset_estimator()
        has_est = self.estimator is not None
        has_phi = has_est and callable(getattr(self.estimator, "angle", None))
        columns = [("t", "s")] + [(c.name, c.unit) for c in src.channels] + [("w_ref", "rad/s"),
                                                                            (src.command.name, src.command.unit)]
        if has_est:
            columns.append(("w_est", "rad/s"))
        if has_phi:
            columns.append(("phi_est", "rad"))
        sink.begin(columns, {"source": src.describe(), "loop": {"rate_hz": 1.0 / dt, "planned": n}})
        self._stop = [False]
        self._w_held = [math.nan]
        self._phi_held = [math.nan]
        # everything the loop prepares goes before activate(): a real table's clock starts there (and the
        # emulator's, free-running), so whatever ran after it (importing and choosing the compiled law took
        # 5 ms idle, 17-29 ms under load) made the first periods' commands late
        law = self._compiled_law()
        src.activate()
        k, state, error = 0, "complete", None
        wall0 = time.perf_counter()
        try:
            while k < n:
                m = min(rows, n - k)
                block = FrameBlock(src.channels, m, k0=k)
                w_ref, v_cmd = np.full(m, np.nan), np.zeros(m)
                w_est = np.full(m, np.nan) if has_est else None
                phi_est = np.full(m, np.nan) if has_phi else None
                if law is not None:
                    done, error = self._periods_compiled(law, m, block, w_ref, v_cmd, k, n)
                else:
                    done, error = self._periods(m, block, w_ref, v_cmd, w_est, k, n, phi_est)
                stopped = self._stop[0] and done < m
                cols = [block.data[:done, j] for j in range(block.data.shape[1])] + [w_ref[:done], v_cmd[:done]]
                if has_est:
                    cols.append(w_est[:done])
                if has_phi:
                    cols.append(phi_est[:done])
                sink.append(cols)
                self._chunk_events(sink, block, done, v_cmd)
                k += done
                if error is not None:
                    state = "interrupted" if isinstance(error, KeyboardInterrupt) else "failed"
                    break
                if stopped:
                    state = "interrupted"
                    break
        except BaseException as exc:  # outside a period (e.g. writing a chunk): recorded as such, then raised
            state = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
            error = error or exc
            raise
        finally:
            wall = time.perf_counter() - wall0
            src.stop()
            info = src.describe()
            final = info.pop("final_state", {})
            sim = k * dt
            meta = {"source": src.kind, "rate_hz": 1.0 / dt, "n_steps": k, "planned_steps": n, "duration_s": sim,
                    "wall_s": wall, "steps_per_s": k / wall if wall > 0 else math.nan,
                    "real_time_factor": sim / wall if wall > 0 else math.nan, "state": state,
                    "compiled_law": law is not None}
            meta.update({kk: v for kk, v in info.items() if kk not in ("kind", "state", "channels")})
            if error is not None and state == "failed":
                meta["error"] = f"{type(error).__name__}: {error}"
                sink.event("failed", t=sim, error=meta["error"])
            elif state == "interrupted":
                sink.event("interrupted", t=sim, periods=k, planned=n)
            sink.close(state, rows=k, planned=n, final_state=final, run=meta)
        if error is not None and not isinstance(error, KeyboardInterrupt):
            raise error
        return sink.result()

    def _compiled_law(self):
        """The source's runner of the controller's law in its compiled loop, or None (reason kept)."""
        from ratetable.loop.compiled import compiled_law

        if not self.compiled:
            self.compiled_reason = "compiled = False"
            return None
        if self.estimator is not None:
            self.compiled_reason = "an estimator runs in the loop"
            return None
        spec, why = compiled_law(self.controller)
        accept = getattr(self.source, "compiled_law", None)
        if spec is not None and accept is None:
            why = f"the {self.source.kind} source has no compiled period loop"
        elif spec is not None:
            law = accept(spec)
            if not isinstance(law, str):
                self.compiled_reason = ""
                return law
            why = law
        self.compiled_reason = why
        return None

    def _periods_compiled(self, law, m, block, w_ref, v_cmd, k0, n):
        """Periods ``k0 .. k0 + m - 1`` in the source's compiled loop (returns as :meth:`_periods`)."""
        i = 0
        try:
            t = np.arange(k0, k0 + m) * self.dt  # t_k = k dt, as the source's frame times
            refs = np.ascontiguousarray(np.vstack(law.spec.references(t)), dtype=float)  # (6, m)
            while i < m:
                if self._stop[0]:
                    return i, None
                done, exc = law.periods(block, i, m - i, refs, w_ref, v_cmd)
                if self.progress is not None:
                    for kk in range(-(-(k0 + i) // 1000) * 1000, k0 + i + done, 1000):
                        self.progress(kk, n)
                i += done
                if exc is not None:
                    return i, exc
        except BaseException as exc:  # noqa: BLE001 - handed back: the runner keeps the frames before it
            return i, exc
        return m, None

    def _chunk_events(self, sink, block, done, v_cmd) -> None:
        """Events of a chunk, found vectorised after it: the command at the controller's clamp, and what
        the source reports (e.g. the current limit)."""
        if not done:
            return
        t = block.data[:done, 0]
        lim = getattr(self.controller, "v_limit", None)
        if lim is not None and np.isfinite(lim):
            hit = np.abs(v_cmd[:done]) >= lim * (1 - 1e-12)
            if hit.any():
                sink.event("command_limit", t=float(t[np.argmax(hit)]), samples=int(hit.sum()), v_limit=float(lim))
        check = getattr(self.source, "chunk_events", None)
        if check is not None:
            for ev in check(block, done):
                sink.event(**ev)

    def _periods(self, m, block, w_ref, v_cmd, w_est, k0, n, phi_est=None):
        """Periods ``k0 .. k0 + m - 1`` into the chunk; returns (periods done, the exception that ended it)."""
        read, write = self.source.read, self.source.write
        update, ctrl = self.controller.update, self.controller
        est = self.estimator
        names = block.names[:block.n_measured]  # zip() stops there: inputs never reach the controller
        data = block.data
        prog = self.progress
        nan = math.nan
        stop = self._stop
        clock = time.monotonic
        t_flush = clock() + FLUSH_S
        # the rate only (the loop records nothing else of the Estimate): update_rate when the estimator has it
        est_update = None
        if est is not None:
            est_update = getattr(est, "update_rate", None)
            if est_update is None:
                upd = est.update
                est_update = lambda frame: upd(frame).w  # noqa: E731
        isfinite = math.isfinite
        held = self._w_held  # the last finite estimate, kept across chunks
        est_angle = getattr(est, "angle", None) if phi_est is not None else None
        held_phi = self._phi_held
        i = 0
        try:
            for i in range(m):
                if stop[0]:
                    return i, None
                if not i & 63 and i and clock() > t_flush:
                    return i, None  # a slow run: hand the frames so far to the recorder (at least once a second)
                if read(block, i) is False:
                    # the source has no frame for this period (a real table's link lost it): the row holds
                    # the time and NaN readings; nothing is estimated or commanded on it (the table holds
                    # the previous command), so no bad frame reaches the estimator (fusion)
                    v_cmd[i] = v_cmd[i - 1] if i else nan
                    if est is not None:
                        skip = getattr(est, "skip", None)
                        if skip is None:
                            raise ConfigError(f"estimator {type(est).__name__} cannot go on past a lost frame "
                                              f"(no skip(frame)); sample {k0 + i} at t = {data[i, 0]!r} s")
                        skip(dict(zip(names, data[i].tolist())))
                        w_est[i] = held[0]
                        if est_angle is not None:
                            p = est_angle()
                            if isfinite(p):
                                held_phi[0] = p
                            phi_est[i] = held_phi[0]
                    continue
                row = data[i].tolist()
                tk = row[0]
                meas = dict(zip(names, row))
                if est_update is not None:
                    # the streaming estimator protocol (ratetable.estimators.stream): a non-finite estimate holds
                    w = est_update(meas)
                    if isfinite(w):
                        held[0] = w
                    meas["w_est"] = w_est[i] = held[0]
                    if est_angle is not None:
                        p = est_angle()
                        if isfinite(p):
                            held_phi[0] = p
                        meas["phi_est"] = phi_est[i] = held_phi[0]
                v = update(tk, meas)
                write(v)
                v_cmd[i] = v
                w_ref[i] = getattr(ctrl, "w_ref", nan)
                if prog is not None and (k0 + i) % 1000 == 0:
                    prog(k0 + i, n)
        except BaseException as exc:  # noqa: BLE001 - handed back: the runner keeps the frames before it
            return i, exc
        return m, None
