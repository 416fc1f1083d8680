"""The discrete control loop: a controller at a fixed rate against a table source.

Period ``k`` (``t_k`` the frame's time), in this order:

1. ``source.read(block, i)``: the frame of sample ``k`` (readings, and the
   truth when the source is a simulation) into row ``i`` of the frame block;
2. optional rate estimator: ``w_est = estimator.update(frame).w`` (previous value held if not finite);
3. ``v = controller.update(t_k, frame)``;
4. ``source.write(v)``: the command held over the period (a simulated table
   integrates to ``t_{k+1}``; a real one sends it);
5. record ``w_ref``, ``v_cmd`` and ``w_est`` of sample ``k``.

The loop knows nothing of FMUs, solvers or sockets: it sees the source's
lifecycle (:mod:`ratetable.source.base`) and its declared channels.  The
frame a controller or estimator gets is a plain ``{name: value}`` mapping of
the frame's readings and truth (and ``w_est`` when an estimator runs), built
from the block row the source wrote in place.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from ratetable.errors import ConfigError
from ratetable.loop.protocol import Controller
from ratetable.loop.recorder import Recording
from ratetable.source.base import FrameBlock, TableSource

__all__ = ["LoopRunner", "Estimator"]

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
    estimator : optional rate estimator feeding ``frame["w_est"]``
        (its ``reset()``, if any, is called at the start of every run).
    progress : optional callable ``(k, n)`` called every 1000 periods.
    """

    def __init__(self, source: TableSource, controller: Controller, *, rate: float | None = None,
                 estimator: Estimator | None = None, progress: Callable[[int, int], None] | None = None):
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

    # -----------------------------------------------------------------------------------
    def run(self, duration: float) -> Recording:
        """Open the source, reset controller and estimator, run ``round(duration / dt)`` periods, stop."""
        n = int(round(duration / self.dt))
        if n < 1:
            raise ConfigError(f"run duration {duration!r} s is shorter than one loop period {self.dt!r} s")
        src, dt = self.source, self.dt
        src.open(dt, n)
        self.controller.reset()
        reset_estimator = getattr(self.estimator, "reset", None)
        if callable(reset_estimator):
            reset_estimator()
        block = FrameBlock(src.channels, n)
        w_ref = np.full(n, np.nan)
        v_cmd = np.zeros(n)
        w_est = np.full(n, np.nan) if self.estimator is not None else None
        src.activate()
        wall0 = time.perf_counter()
        try:
            self._periods(n, block, w_ref, v_cmd, w_est)
        finally:
            wall = time.perf_counter() - wall0
            src.stop()
        info = src.describe()
        signals = {"t": block.data[:, 0], "w_ref": w_ref, "v_cmd": v_cmd}
        signals.update({name: block.data[:, j] for j, name in enumerate(block.names) if j})
        if w_est is not None:
            signals["w_est"] = w_est
        units = {"t": "s", "w_ref": "rad/s", src.command.name: src.command.unit, "w_est": "rad/s"}
        units.update({c.name: c.unit for c in src.channels})
        final = info.pop("final_state", {})
        sim = n * dt
        meta = {"source": src.kind, "rate_hz": 1.0 / dt, "n_steps": n, "duration_s": sim, "wall_s": wall,
                "steps_per_s": n / wall, "real_time_factor": sim / wall}
        meta.update({k: v for k, v in info.items() if k not in ("kind", "state")})
        return Recording(signals, final, meta, units=units)

    def _periods(self, n, block, w_ref, v_cmd, w_est) -> None:
        read, write = self.source.read, self.source.write
        update, ctrl = self.controller.update, self.controller
        est = self.estimator
        names = block.names[:block.n_measured]  # zip() stops there: inputs never reach the controller
        data = block.data
        prog = self.progress
        nan = math.nan
        est_update = est.update if est is not None else None
        isfinite = math.isfinite
        w_held = nan
        for k in range(n):
            read(block, k)
            row = data[k].tolist()
            tk = row[0]
            meas = dict(zip(names, row))
            if est_update is not None:
                # the streaming estimator protocol (ratetable.estimators.stream): a non-finite estimate holds
                w = est_update(meas).w
                if isfinite(w):
                    w_held = w
                meas["w_est"] = w_est[k] = w_held
            v = update(tk, meas)
            write(v)
            v_cmd[k] = v
            w_ref[k] = getattr(ctrl, "w_ref", nan)
            if prog is not None and k % 1000 == 0:
                prog(k, n)
