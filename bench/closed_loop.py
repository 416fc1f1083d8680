"""Closed-loop speed and accuracy: our runner vs the plain FMPy approach, same process.

10 s simulated at 1 kHz, discrete PI rate loop on the true rate ``w``
(no sensor noise, so every variant computes the same deterministic
trajectory), reference: ramp 0 -> 1 deg/s in 1 s, then hold.

Variants:

* ``runner rk4-c``    — :class:`ratetable.loop.LoopRunner` on an :class:`~ratetable.source.fmu_table.FmuTable`,
  RK4 in C, the per-period path (``compiled=False``: the PI in Python, one ``read``/``write`` per period);
* ``runner rk4-c compiled PI`` — the same run with the runner's default ``compiled=True``: the PI inside
  the C period loop, one call per chunk of 1000 periods (docs/closed_loop.md "Compiled built-in laws"),
  sensors off (ideal) and on (real: the encoder's angle-dependent noise computed in C too); its ratio to
  the plant alone is the figure of issue 20 (target >= 0.9);
* ``runner rk4-py``   — the same RK4 in Python (each FMI call through ctypes);
* ``runner cvode``    — the runner with CVODE re-initialised every period;
* ``plant only`` — the C RK4 over each period from Python, one call per
  period, constant input, no frames or controller: the limit of any per-period loop on
  this integrator; every loop is printed as a ratio to it; ``plant only, one call`` is the same
  integration in one C call for the whole horizon (no ctypes call per period: the compiled loop's limit);
* ``rk4-c + fused ml|pm (ideal|real)`` — rk4-c with the fusion block in the loop
  (:class:`ratetable.fusion.online.FusedRateEstimator`, default grades, its
  hot path) and the PI on its ``w_est``, sensors without noise (ideal) and
  with it (real, :class:`ratetable.source.noise.SensorNoise`, seed 1): the
  estimator's cost, and in the last column its effect on the trajectory
  (the encoder's difference lags by half a period, so ``w_est`` is not
  exactly ``w``); the estimator's hot path is one C call per sample for the built-in sensors
  (:mod:`ratetable.fusion.online_native`); ``(real, Python hot path)`` is ``native=False`` (the per-sample
  path in Python, the C gate and solve only), ``(real, ref path)`` is ``fast=False``, the reference path;
  with real sensors the per-period source computes the encoder's angle-dependent noise in C too
  (``rt_noise_row``, law.c);
* ``fmpy simulate_fmu`` — ``fmpy.simulate_fmu`` (Model Exchange, its CVode,
  ``output_interval = 1 ms``) with a ``step_finished`` callback that reads
  ``w``, runs the same PI and sets ``v_cmd``.  FMPy's loop does not
  re-initialise CVode when the callback changes an input, and calls the
  callback after the step, so the command for period 0 is passed as the
  start value of ``v_cmd`` (computed by the same PI at t = 0) -- the
  closest honest equivalent of our sample -> command -> step order.

Each is compared at t = 10 s with ``reference_closed_loop`` of
``tests/_support/reference_loop.py`` (hand-written ODE + PI, DOP853 at rtol 1e-10 between
samples).  The runner (rk4-c) and FMPy are timed best of ``--repeat``
(default 3), interleaved.  Speed = loop wall time only (plant construction, FMU extraction
excluded for all variants); the FMPy figure includes its instantiate and
initialise (a few ms).  Run: ``python bench/closed_loop.py [--profile]``.
Timings on a shared machine are pessimistic.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import shutil
import tempfile
import time

import sys
from pathlib import Path

import numpy as np
from _figures import figure  # noqa: E402  (bench/ is on sys.path)

# the independent reference loop is a test oracle: it lives with the tests, not in the package
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from ratetable.compiler.build import ensure_fmu
from ratetable.defaults import CONTROLLER
from ratetable.loop import LoopRunner, PIRateController, Segment, SegmentSchedule
from _support.reference_loop import reference_closed_loop
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable
from ratetable.units import DEG, rads_to_dph

RATE = 1000.0
DT = 1.0 / RATE
DURATION = 10.0
N = int(round(DURATION * RATE))
KP, KI, VLIM, TTRACK = CONTROLLER["kp"], CONTROLLER["ki"], CONTROLLER["v_limit"], CONTROLLER["t_track"]


def reference_w():
    return SegmentSchedule([Segment("ramp", 1.0, 1.0 * DEG), Segment("hold", DURATION, 1.0 * DEG)])


def run_ours(fmu, solver, backend="c", fused=None, real=False, fast=True, compiled=False, native=True):
    from ratetable.sensors import SensorSuite
    from ratetable.source.noise import SensorNoise

    est = None
    suite = SensorSuite(T0=DT)
    if fused is not None:
        from ratetable.fusion.online import FusedRateEstimator

        est = FusedRateEstimator(suite, method=fused, fast=fast, native=native)
    noise = SensorNoise(suite, seed=1) if real else None
    with FmuTable(Plant(fmu, solver=solver, backend=backend), noise=noise) as table:
        ctrl = PIRateController(reference_w(), DT, kp=KP, ki=KI, v_limit=VLIM, t_track=TTRACK,
                                feedback="w" if est is None else "w_est")
        rec = LoopRunner(table, ctrl, rate=RATE, estimator=est, compiled=compiled).run(DURATION)
        if rec.meta["compiled_law"] != compiled:
            raise RuntimeError(f"compiled = {compiled} asked, compiled_law = {rec.meta['compiled_law']} ran")
        params = table.plant.parameters
    x = np.array(list(rec.final_state.values()))
    return rec.meta["wall_s"], x, params


def run_plant_only_one_call(fmu, v=1.0):
    """The plant alone in one C call for the whole horizon (``rt_rk4`` over N periods' substeps)."""
    with FmuTable(Plant(fmu, solver="rk4", backend="c")) as table:
        table.open(DT, N)
        table.activate()
        table._hold[0] = v
        lib, cref = table.plant.solver.lib, table._cref
        t0 = time.perf_counter()
        if lib.rt_advance(cref, table._hold_ptr, DURATION, N * table._nsub):
            raise RuntimeError("rt_advance failed")
        wall = time.perf_counter() - t0
        table._k = N
        table.stop()
    return wall


def run_plant_only(fmu, v=1.0):
    """The plant alone: the C RK4 over each period (its substeps) from Python, one call per period, constant
    input, no frames, no controller: the limit of any loop on this integrator (same FmuTable set-up)."""
    with FmuTable(Plant(fmu, solver="rk4", backend="c")) as table:
        table.open(DT, N)
        table.activate()
        table._hold[0] = v
        adv, cref, ptr, nsub = table._rt_advance, table._cref, table._hold_ptr, table._nsub
        t0 = time.perf_counter()
        for k in range(N):
            if adv(cref, ptr, (k + 1) * DT, nsub):
                raise RuntimeError(f"rt_advance failed at period {k}")
        wall = time.perf_counter() - t0
        table.stop()
    return wall


class FmpyPI:
    """The PI of PIRateController written into an FMPy step_finished callback."""

    def __init__(self, model_description, w_ref):
        vr = {v.name: v.valueReference for v in model_description.modelVariables}
        self.vr_w, self.vr_v = [vr["w"]], [vr["v_cmd"]]
        self.w_ref = w_ref
        self.integral = 0.0
        self.calls = 0

    def law(self, t, w):
        # e = w_ref - w; v* = kp e + I; v = sat(v*); I += dt (ki e + (v - v*) / t_track)
        e = self.w_ref(t) - w
        v_star = KP * e + self.integral
        v = min(max(v_star, -VLIM), VLIM)
        self.integral += DT * (KI * e + (v - v_star) / TTRACK)
        return v

    def __call__(self, t, recorder):
        fmu = recorder.fmu
        # the sample instant t_k = k dt (FMPy's time carries rounding; use the index)
        self.calls += 1
        tk = self.calls * DT
        w = fmu.getFloat64(self.vr_w)[0]
        fmu.setFloat64(self.vr_v, [self.law(tk, w)])
        return True


def run_fmpy(fmu, rtol):
    from fmpy import extract, read_model_description, simulate_fmu

    md = read_model_description(str(fmu))
    tmp = tempfile.mkdtemp(prefix="rt_bench_")
    try:
        unzip = extract(str(fmu), unzipdir=tmp)
        pi = FmpyPI(md, reference_w())
        v0 = pi.law(0.0, 0.0)  # command of period 0 from the initial state (w = 0)
        t0 = time.perf_counter()
        res = simulate_fmu(unzip, model_description=md, start_time=0.0, stop_time=DURATION,
                           output_interval=DT, relative_tolerance=rtol, start_values={"v_cmd": v0},
                           output=["phi", "w", "i_motor"], step_finished=pi, validate=False)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    last = res[-1]
    return wall, np.array([last["phi"], last["w"], last["i_motor"]]), pi.calls


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", action="store_true",
                    help="cProfile the rk4-c runner and the fused ML loop (real sensors); print the top entries")
    ap.add_argument("--fmpy-rtol", type=float, default=1e-8, help="simulate_fmu relative_tolerance")
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the runner (rk4-c) and fmpy")
    args = ap.parse_args(argv)

    fmu = ensure_fmu()
    print(f"closed loop: {DURATION:g} s at {RATE:g} Hz, PI (kp={KP}, ki={KI}), ramp to 1 deg/s; FMU {fmu}")
    rows = []
    run_ours(fmu, "rk4", "c")  # warm-up (helper compile, caches)
    run_ours(fmu, "rk4", "c", compiled=True)
    # best of `repeat` (timeit's rule: the minimum is the run least disturbed by other jobs);
    # the two compared for the ratio are repeated and interleaved, the secondary variants run once
    best: dict[str, tuple[float, np.ndarray]] = {}
    fmpy_label = f"fmpy simulate_fmu (rtol {args.fmpy_rtol:g})"
    plant_only = plant_one = math.inf
    fused_best: dict[str, tuple[float, np.ndarray]] = {}
    for _ in range(args.repeat):
        plant_only = min(plant_only, run_plant_only(fmu))
        plant_one = min(plant_one, run_plant_only_one_call(fmu))
        # the compiled PI, interleaved with the plant alone (its ratio is the figure)
        for real in (False, True):
            label = "runner rk4-c compiled PI" + (" (real sensors)" if real else "")
            wall, x, _ = run_ours(fmu, "rk4", "c", real=real, compiled=True)
            if wall < best.get(label, (math.inf,))[0]:
                best[label] = (wall, x)
        wall, x, params = run_ours(fmu, "rk4", "c")
        if wall < best.get("runner rk4-c", (math.inf,))[0]:
            best["runner rk4-c"] = (wall, x)
        wall, x, _ = run_ours(fmu, "rk4", "c", real=True)
        if wall < best.get("runner rk4-c (real sensors)", (math.inf,))[0]:
            best["runner rk4-c (real sensors)"] = (wall, x)
        # the fused loops, interleaved with the plain one and the plant alone (sensors off = ideal, on = real)
        for method in ("ml", "pm"):
            for real in (False, True):
                label = f"rk4-c + fused {method} ({'real' if real else 'ideal'})"
                wall, x, _ = run_ours(fmu, "rk4", "c", fused=method, real=real)
                if wall < fused_best.get(label, (math.inf,))[0]:
                    fused_best[label] = (wall, x)
        try:
            wall, x, calls = run_fmpy(fmu, args.fmpy_rtol)
        except Exception as exc:  # noqa: BLE001 - the baseline failing is a result to print, not a crash
            print(f"fmpy simulate_fmu failed at rtol {args.fmpy_rtol:g}: {type(exc).__name__}: {exc}")
            continue
        if calls != N:
            print(f"note: step_finished was called {calls} times, expected {N}")
        if wall < best.get(fmpy_label, (math.inf,))[0]:
            best[fmpy_label] = (wall, x)
    rows.append(("runner rk4-c", *best["runner rk4-c"]))
    rows.append(("runner rk4-c (real sensors)", *best["runner rk4-c (real sensors)"]))
    rows.append(("runner rk4-c compiled PI", *best["runner rk4-c compiled PI"]))
    rows.append(("runner rk4-c compiled PI (real sensors)", *best["runner rk4-c compiled PI (real sensors)"]))
    for label, solver, backend in (("runner rk4-py", "rk4", "python"), ("runner cvode", "cvode", "c")):
        wall, x, _ = run_ours(fmu, solver, backend)
        rows.append((label, wall, x))
    rows += [(label, *v) for label, v in fused_best.items()]
    wall, x, _ = run_ours(fmu, "rk4", "c", fused="ml", real=True, native=False)
    rows.append(("rk4-c + fused ml (real, Python hot path)", wall, x))
    wall, x, _ = run_ours(fmu, "rk4", "c", fused="ml", real=True, fast=False)
    rows.append(("rk4-c + fused ml (real, ref path)", wall, x))
    if fmpy_label in best:
        rows.append((fmpy_label, *best[fmpy_label]))

    t0 = time.perf_counter()
    ref = reference_closed_loop(params, reference_w(), dt=DT, n=N, kp=KP, ki=KI, v_limit=VLIM, t_track=TTRACK,
                                feedback="w")
    t_ref = time.perf_counter() - t0
    xr = ref.x[-1]
    print(f"reference (hand ODE + PI, DOP853 rtol 1e-10): {t_ref:.1f} s; x(10 s) = phi {xr[0]:.12g} rad, "
          f"w {xr[1]:.12g} rad/s, i {xr[2]:.9g} A\n")

    base = next((r for r in rows if r[0].startswith("fmpy")), None)
    plain = best["runner rk4-c"][0]
    plain_real = best["runner rk4-c (real sensors)"][0]
    with open("/proc/loadavg") as f:
        load = " ".join(f.read().split()[:3])
    print(f"plant only (C RK4, one call per period, no loop): {N / plant_only:,.0f} steps/s = "
          f"{DURATION / plant_only:.1f}x real time (best of {args.repeat}); in one C call for the horizon: "
          f"{N / plant_one:,.0f} steps/s = {DURATION / plant_one:.1f}x real time\n")
    print(f"{'variant':<40} {'steps/s':>9} {'x rt':>7} {'/plant':>7} {'/plain':>7} {'/same':>7} {'/fmpy':>7}   "
          f"final-state error vs reference")
    for label, wall, x in rows:
        rel = np.abs(x - xr) / np.maximum(np.abs(xr), 1e-300)
        ratio = f"{base[1] / wall:6.2f}x" if base is not None else "      -"
        same = plain_real if "real" in label else plain
        print(f"{label:<40} {N / wall:9,.0f} {DURATION / wall:6.1f}x {plant_only / wall:6.2f}x "
              f"{plain / wall:6.2f}x {same / wall:6.2f}x {ratio:>7}   "
              f"phi {rel[0]:.1e}, w {rel[1]:.1e} (= {rads_to_dph(abs(x[1] - xr[1])):.2e} deg/h), "
              f"i {rel[2]:.1e} rel")
        figure(f"closed loop: {label}", round(DURATION / wall, 1), "x real time",
               note=f"{plant_only / wall:.2f}x plant only" + (f", {base[1] / wall:.1f}x fmpy" if base else ""))
    figure("closed loop: plant only (C RK4, one call per period)", round(DURATION / plant_only, 1), "x real time")
    figure("closed loop: plant only (C RK4, one call for the horizon)", round(DURATION / plant_one, 1), "x real time")
    for sensors in ("", " (real sensors)"):
        label = "runner rk4-c compiled PI" + sensors
        wall, per_period = best[label][0], best["runner rk4-c" + sensors][0]
        figure(f"closed loop: {label} / plant only (same integrator)", round(plant_only / wall, 3), "x",
               target=">= 0.9", met=plant_only / wall >= 0.9,
               note=f"{plant_one / wall:.2f}x the plant in one C call; {per_period / wall:.2f}x the per-period loop")
    for label, wall, _ in rows:
        if "fused" in label and "path" not in label:
            same = plain_real if "real" in label else plain
            figure(f"closed loop: {label} / plain loop, same sensors", round(same / wall, 3), "x", target=">= 0.5",
                   met=same / wall >= 0.5)
    print(f"\nload average at the end: {load}.  Ratios: wall time of the plant alone (/plant), of the plain "
          f"rk4-c loop (/plain; /same: the plain loop with the same sensors, ideal or real), of FMPy's loop (/fmpy) over the variant's.  Fused rows: best of {args.repeat}, "
          f"interleaved with the plain loop; 'real' = virtual sensors with noise (seed 1: the error column then "
          f"shows the noise, not the integrator), 'ideal' = no noise.  Targets: fused >= 0.5x the plain loop "
          f"(issue 20); compiled PI >= 0.9x the plant only (issue 20); runner >= 50x real time and >= 7x the fmpy "
          f"baseline.  'runner rk4-c' is the per-period path (compiled = False), the reference of /plain and "
          f"/same.")

    if args.profile:
        for label, kw in (("runner rk4-c", {}), ("rk4-c + fused ml (real)", {"fused": "ml", "real": True})):
            print(f"\ncProfile of {label}:")
            pr = cProfile.Profile()
            pr.enable()
            run_ours(fmu, "rk4", "c", **kw)
            pr.disable()
            pstats.Stats(pr).sort_stats("tottime").print_stats(12)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
