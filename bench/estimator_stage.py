"""Where the time of one closed-loop period goes, with the fusion block in the loop.

The loop of ``bench/closed_loop.py`` (10 s at 1 kHz, C RK4, PI on the
estimator's ``w_est``) with the per-sample estimator ``"per-sample"``
(:class:`ratetable.fusion.online.FusedRateEstimator`, default grades), for
ML and PM, with ideal sensors (no noise inputs) and real ones
(:class:`ratetable.source.noise.SensorNoise`, seed 1).  Each stage of the
period is timed by a wrapper (``perf_counter`` around the call; the
wrappers' own cost, ~0.2 us a call, is in the figures):

* ``read``: ``source.read`` (the FMU's outputs into the frame block);
* ``estimator``: ``estimator.update_rate(frame)`` (what the loop calls);
* ``controller``: ``controller.update(t, frame)``;
* ``write``: ``source.write`` (the C RK4 over the period, 4 substeps);
* ``loop``: the rest of the runner's period (the frame dict, bookkeeping).

``--cprofile`` adds the top entries of a cProfile of one fused run (ML,
real sensors).

``--isolated`` times the estimator alone on one loop run's frames (ML and PM,
ideal and real sensors; thread CPU time, best of ``--repeat``, so less
sensitive to other jobs than the loop's wall time), per sample:

* ``update_rate``: the loop's call over the run's frames (dicts as the loop
  passes them), by a *fresh* estimator (what each run pays: its C tables
  fill on misses, the laws and blocks themselves shared by the process) and
  by the same estimator after ``reset`` (*warm*: no misses); the rates are
  checked equal to the loop's ``w_est`` (bit for bit);
* ``C step``: the native path's ``rt_fz_step`` over all the samples in one C
  call (``rt_fz_run``): the step without the Python and ctypes around it;
* ``solve``: the block's compiled solve alone (``rt_ml_solve`` /
  ``rt_pm_solve`` over each block's samples, with the fast gate's brackets),
  checked equal to the step's rates.

Run: ``python bench/estimator_stage.py [--seconds 5] [--cprofile] [--isolated [--repeat 5]]``.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import time

from _figures import figure  # noqa: E402  (bench/ is sys.path[0])
from ratetable.compiler.build import ensure_fmu
from ratetable.defaults import CONTROLLER
from ratetable.loop import LoopRunner, PIRateController, Segment, SegmentSchedule
from ratetable.plant import Plant
from ratetable.sensors import SensorSuite
from ratetable.source.fmu_table import FmuTable
from ratetable.source.noise import SensorNoise
from ratetable.units import DEG

DT = 1e-3


class Timed:
    """Accumulated wall time of calls to ``fn``."""

    def __init__(self, fn):
        self.fn, self.s, self.calls = fn, 0.0, 0

    def __call__(self, *a):
        t0 = time.perf_counter()
        r = self.fn(*a)
        self.s += time.perf_counter() - t0
        self.calls += 1
        return r


class TimedEstimator:
    """The estimator with its ``update_rate`` (what the loop calls) timed."""

    def __init__(self, est):
        self.est, self.t = est, Timed(est.update_rate)

    def reset(self):
        self.est.reset()

    def update(self, frame):
        return self.est.update(frame)

    def update_rate(self, frame):
        return self.t(frame)


def run(fmu, method, real, seconds, timed=True, fast=None):
    """One loop run; (wall time per period [us], per-stage time per period [us])."""
    from ratetable.fusion.online import FusedRateEstimator

    suite = SensorSuite(T0=DT)
    kw = {} if fast is None else {"fast": fast}
    est = FusedRateEstimator(suite, method=method, **kw) if method else None
    noise = SensorNoise(suite, seed=1) if real else None
    ref = SegmentSchedule([Segment("ramp", 1.0, 1.0 * DEG), Segment("hold", seconds, 1.0 * DEG)])
    with FmuTable(Plant(fmu, solver="rk4", backend="c"), noise=noise) as table:
        ctrl = PIRateController(ref, DT, kp=CONTROLLER["kp"], ki=CONTROLLER["ki"], v_limit=CONTROLLER["v_limit"],
                                t_track=CONTROLLER["t_track"], feedback="w_est" if est is not None else "w")
        stages = {}
        if timed:
            # the source binds its read/write at open(): wrap them there
            open_ = table._open

            def timed_open(dt, n):
                open_(dt, n)
                stages["read"] = table._read = Timed(table._read)
                stages["write"] = table._write = Timed(table._write)

            table._open = timed_open
            stages["controller"] = ctrl.update = Timed(ctrl.update)
            if est is not None:
                est = TimedEstimator(est)
                stages["estimator"] = est.t
        rec = LoopRunner(table, ctrl, rate=1 / DT, estimator=est).run(seconds)
    wall = rec.meta["wall_s"]
    n = rec.meta["n_steps"]
    per = {k: v.s / n * 1e6 for k, v in stages.items()}
    if timed:
        per["loop"] = wall / n * 1e6 - sum(per.values())
    return wall / n * 1e6, per


def isolated(fmu, method, real, seconds, repeat):
    """The estimator alone on one loop run's frames: per-sample thread CPU time [us] of ``update_rate``
    (fresh and warm estimator), of the C step alone and of the solve alone (module docstring)."""
    import ctypes

    import numpy as np

    from ratetable.fusion._native import gate_fast
    from ratetable.fusion.online import FusedRateEstimator
    from ratetable.fusion.online_native import FZ_MAXS

    suite = SensorSuite(T0=DT)
    est = FusedRateEstimator(suite, method=method)
    ref = SegmentSchedule([Segment("ramp", 1.0, 1.0 * DEG), Segment("hold", seconds, 1.0 * DEG)])
    with FmuTable(Plant(fmu, solver="rk4", backend="c"), noise=SensorNoise(suite, seed=1) if real else None) as table:
        ctrl = PIRateController(ref, DT, kp=CONTROLLER["kp"], ki=CONTROLLER["ki"], v_limit=CONTROLLER["v_limit"],
                                t_track=CONTROLLER["t_track"], feedback="w_est")
        rec = LoopRunner(table, ctrl, rate=1 / DT, estimator=est).run(seconds)
    w_loop = rec["w_est"]
    names = [c for c in rec.columns if c not in ("w_ref", "v_cmd", "w_est", "phi_est")]
    rows = np.column_stack([rec[c] for c in names])
    frames = [dict(zip(names, r)) for r in rows.tolist()]
    n = len(frames)
    clock = time.thread_time
    out = {"fresh": math.inf, "warm": math.inf, "C step": math.inf, "solve": math.inf}
    for _ in range(repeat):
        e = FusedRateEstimator(SensorSuite(T0=DT), method=method)
        for kind in ("fresh", "warm"):
            e.reset()
            u = e.update_rate
            t0 = clock()
            w = [u(f) for f in frames]
            out[kind] = min(out[kind], (clock() - t0) / n * 1e6)
            if not np.array_equal(np.array(w), w_loop):
                raise RuntimeError(f"{method}: update_rate over the frames is not the loop's w_est")
    nat = e._nat
    if nat is None:
        raise RuntimeError("the estimator has no C path (native steps)")
    x = np.ascontiguousarray(rows[:, [names.index(c) for c in nat.channels]])
    wc = np.empty(n)
    for _ in range(repeat):
        e.reset()
        t0 = clock()
        done = nat.lib.rt_fz_run(nat.ctx, n, x.shape[1], x.ctypes.data, ctypes.addressof(nat._out),
                                 ctypes.addressof(nat._info), wc.ctypes.data)
        out["C step"] = min(out["C step"], (clock() - t0) / n * 1e6)
        if done != n or not np.array_equal(wc, w_loop):
            raise RuntimeError(f"{method}: the C step alone stopped at sample {done} of {n} or differs")
    # the solve alone: each sample's block, readings and scales from one pass of steps, then the block's batch
    e.reset()
    samples = {}
    for i, r in enumerate(x.tolist()):
        nat._vals[:] = r
        if nat._step():
            raise RuntimeError("a miss or slow sample on a warm estimator")
        nk, o = nat._info[1], nat._out
        samples.setdefault(nat._info[2], []).append((i, o[8:8 + nk], o[8 + FZ_MAXS:8 + FZ_MAXS + nk]))
    best = 0.0
    for slot, ss in samples.items():
        blk = nat._blocks[slot][1]
        y, s = np.array([q[1] for q in ss]), np.array([q[2] for q in ss])
        valid = np.ones(y.shape, bool)
        ok, lo, hi = gate_fast(y, s, valid, blk._a, blk._b, blk._mag)
        t = math.inf
        for _ in range(repeat):
            t0 = clock()
            res = blk._kernel.batch(y, s, valid, lo, hi)
            t = min(t, clock() - t0)
        if not (ok.all() and np.array_equal(res[0], w_loop[[q[0] for q in ss]])):
            raise RuntimeError(f"{method}: the solve alone differs from the step's")
        best += t
    out["solve"] = best / n * 1e6
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="table time per run [s]")
    ap.add_argument("--cprofile", action="store_true", help="cProfile one fused run (ML, real sensors)")
    ap.add_argument("--isolated", action="store_true",
                    help="only the estimator alone on a run's frames: update_rate, the C step, the solve (CPU time)")
    ap.add_argument("--repeat", type=int, default=5, help="--isolated: best of N")
    args = ap.parse_args(argv)
    fmu = ensure_fmu()
    if args.isolated:
        print(f"load average before: {os.getloadavg()[:3]}")
        print(f"per sample, thread CPU time, best of {args.repeat} [us]:")
        print(f"{'variant':<12} {'fresh':>8} {'warm':>8} {'C step':>8} {'solve':>8}   (update_rate fresh / warm)")
        for method in ("ml", "pm"):
            for real in (False, True):
                r = isolated(fmu, method, real, args.seconds, args.repeat)
                label = f"{method} {'real' if real else 'ideal'}"
                print(f"{label:<12} {r['fresh']:8.2f} {r['warm']:8.2f} {r['C step']:8.2f} {r['solve']:8.2f}")
                figure(f"estimator alone: {label}, update_rate per sample (fresh estimator, thread CPU)",
                       round(r["fresh"], 2), "us",
                       note=f"warm {r['warm']:.2f}, C step {r['C step']:.2f}, solve {r['solve']:.2f} us")
        print(f"load average after: {os.getloadavg()[:3]}")
        return 0
    run(fmu, "ml", True, 1.0)  # warm-up: compiles, caches
    with open("/proc/loadavg") as f:
        print(f"load average before: {f.read().split()[:3]}")
    print(f"{'variant':<22} {'us/period':>10}   " + "  ".join(f"{k:>10}" for k in
                                                              ("read", "estimator", "controller", "write", "loop")))
    for method in (None, "ml", "pm", "lsq"):
        for real in (False, True):
            total, per = run(fmu, method, real, args.seconds)
            label = f"{method or 'plain (w)'} {'real' if real else 'ideal'}"
            print(f"{label:<22} {total:10.1f}   " + "  ".join(f"{per.get(k, 0.0):10.1f}" for k in
                                                           ("read", "estimator", "controller", "write", "loop")))
            if method is not None:
                figure(f"estimator stage: {label}, estimator / plant step (write)",
                       round(per.get("estimator", 0.0) / max(per.get("write", 0.0), 1e-9), 2), "x",
                       note=f"{per.get('estimator', 0.0):.1f} us of {total:.1f} us per period")
    with open("/proc/loadavg") as f:
        print(f"load average after: {f.read().split()[:3]}")
    if args.cprofile:
        pr = cProfile.Profile()
        pr.enable()
        run(fmu, "ml", True, args.seconds, timed=False)
        pr.disable()
        pstats.Stats(pr).sort_stats("tottime").print_stats(20)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
