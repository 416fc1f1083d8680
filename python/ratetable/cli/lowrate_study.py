"""``ratetable lowrate-study``: the error of the mean rate over an averaging angle, per estimator, at low rates.

Closed-loop runs (the table FMU, virtual sensors with their long-time terms, the PI rate loop on
``gyro_w`` at 1 kHz) hold 1, 0.1, 0.01 and 0.001 deg/s (``--rates``: a subset or others).  After a ramp
(0.2 s) and a settle (0.5 s), the run's span (2 s; ``--full`` 20 s; ``--span S``) is cut into non-overlapping averaging windows of each angle (0.001, 0.01, 0.1, 1 deg:
``L = angle / rate``), all of them (2 to 2000 per run); a window longer than the span is not run
("-").  The true mean rate of a window is ``(phi[end] - phi[start]) / L`` (the FMU's true angle).
Estimators of it:

* ``enc_ls``: least-squares slope through all encoder readings of the window (``dA0`` removed);
* ``enc_2pt``: the two-point difference of the window's first and last reading;
* ``gyro``: the trapezoid mean of the gyro readings;
* ``pm``: the trapezoid mean of the per-sample posterior-mean fusion (encoder, gyro, tangential),
  running from the start of the run, as in the loop;
* ``kf``: the trapezoid mean of the Kalman filter's rate, running from the start of the run;
* ``ks``: the Kalman RTS smoother over the window's frames only: its angle difference over L;
* ``window``: the windowed maximum likelihood (:func:`ratetable.estimators.window.window_ml`) over the
  window's frames only: its angle difference over L (these two solve once per window: only the first
  ``PER_WINDOW_SOLVES`` windows of each run);
* ``ks_run``, ``window_run``: the same two offline estimators over the whole run (from rest), every
  window's mean rate from one solution: the bias known from the whole run, the window's ends from the
  readings on both sides of them.

The offline ones (``enc_ls``, ``enc_2pt``, ``ks``, ``window``) see only the window's frames, ``ks_run`` and
``window_run`` the whole run (it goes on ``MARGIN`` = 0.1 s past the last window); the streaming ones see the
run up to the window's end. ``bound``: the Gaussian combination of the encoder's least-squares slope (``sd =
sigma_e sqrt(12 / (T0^2 n (n^2 - 1)))``, n readings, sigma_e the encoder law's s.d. over the circle) and the
gyro's mean (``sqrt(N^2 / L + d^2 / 3 + (w sf)^2 / 3)``): ``(1 / sd_enc^2 + 1 / sd_gyro^2)^(-1/2)``. Errors
are in % of the rate; ``rms_se`` is the Monte Carlo standard error of the RMS (delta method, the windows'
correlation in sequence counted: :func:`_rms`).
``window_stream``: the streaming windowed ML as the loop runs it
(:class:`ratetable.estimators.window.WindowRateEstimator`, a solve every 100 periods, the gyro corrected by
the current estimates between solves), replayed on the run's frames from its start.

The gyro-bias estimates against their wandering truth (``bias.csv``): the true additive bias of the
reading at every sample is :meth:`ratetable.sensors.SensorRun.bias_of` of the run's seed (the switch-on
draw plus the long-time terms, bias instability and rate random walk); per window, the error of each
estimator's bias against the true bias's mean over the window, in deg/h: ``kf`` and ``window_stream`` at
the window's end, ``ks`` and ``window`` from the window's frames only, ``ks_run`` (the smoothed bias's mean
over the window) and ``window_run`` (one bias for the whole run) from the whole run; ``drawn``, the
switch-on draw held, has the wander as its error.  ``bound_dph``: the Gaussian bound of a bias from one
window, the gyro's mean (``N / sqrt(L)``) against the encoder's LS slope, combined with the uniform
prior's variance ``d^2 / 3`` (``prior_dph``: ``d / sqrt(3)``).

The Allan deviation of each estimator's rate error (``allan.csv``, ``allan.png``): per sample, estimate
minus the true rate over the analysed span (after the ramp and settle), the overlapping Allan variance
(:func:`ratetable.stats.allan.allan_deviation`) at octave factors up to a quarter of the span, averaged
over the runs of a grade and rate: ``enc_diff`` (the calibrated encoder's first difference), ``gyro`` (the
calibrated reading), ``pm``, ``kf``, ``ks_run``, ``window_run``, ``window_stream``; ``bias_true`` is the
true bias's wander itself, for scale.

The table's own rate stability: the RMS over the same windows of the true mean rate against the
commanded one, in the gyro-feedback runs above (``stab_gyro``) and in two more runs of the same seed:
the encoder-position loop (``stab_position``: the position-synchronised PI ``v = kp (w_ref - gyro_w) +
ki (phi_ref - enc_phi)`` with the rate PI's own gains, :data:`POSITION_PI`), the windowed-ML estimate
fed back (``stab_window``: ``[loop] feedback = "w_est"``, ``[fusion] estimator = "window"``) and the
position PI on the windowed ML's rate and angle (``stab_window_position``: :data:`POSITION_PI` with
``angle_feedback = "phi_est"``, ``v = kp (w_ref - w_est) + ki (phi_ref - phi_est)``, the estimator's
default solve every 100 periods).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from ratetable.defaults import CONTROLLER

__all__ = ["register", "run"]

ORDER = 43

RATES_DPS = (1.0, 0.1, 0.01, 0.001)
ANGLES_DEG = (0.001, 0.01, 0.1, 1.0)
ESTIMATORS = ("enc_ls", "enc_2pt", "gyro", "pm", "kf", "ks", "window", "ks_run", "window_run", "window_stream")
#: The table's true rate stability (true mean rate over the window vs the commanded) under four feedbacks.
STABILITY = ("stab_gyro", "stab_position", "stab_window", "stab_window_position")
#: Estimates of the gyro's additive bias, against the true bias's mean over the window ("drawn": the
#: switch-on draw held, so its error is the true bias's wander).
BIAS_ESTIMATORS = ("kf", "ks", "window", "ks_run", "window_run", "window_stream", "drawn")
#: Rate-error series whose Allan deviation is reported ("enc_diff": the encoder's first difference;
#: "bias_true": the true bias's wander, for scale).
ALLAN_SERIES = ("enc_diff", "gyro", "pm", "kf", "ks_run", "window_run", "window_stream", "bias_true")
#: The encoder-position loop: the position-synchronised PI (ratetable.control.controllers.PositionPIController,
#: ``v = kp (w_ref - gyro_w) + ki (phi_ref - enc_phi)``) with the built-in rate PI's own gains: the same
#: linear loop, its integral of the gyro rate replaced by the encoder angle; no feed-forward (as the rate PI
#: on a segment reference).
POSITION_PI = {"kind": "pi", "mode": "position", "angle_feedback": "enc_phi", "kp": CONTROLLER["kp"],
               "ki": CONTROLLER["ki"], "feedforward": False}
#: The per-window solvers (``ks``, ``window``) run on the first this many windows of each run; every other
#: estimator on all the run's non-overlapping windows.
PER_WINDOW_SOLVES = 4
T0, RAMP, SETTLE = 1e-3, 0.2, 0.5
#: Run time after the last window [s]: the whole-run smoothers see readings on both sides of every window's
#: end (a whole-run solution at the run's last sample is a filter's, one-sided: ~2x the inside's error; docs/fusion.md §8).
MARGIN = 0.1
DPH = math.pi / 180 / 3600  # 1 deg/h [rad/s]
SPAN_DEFAULT, SPAN_FULL = 2.0, 20.0
#: The files a study writes into --out (refused over an earlier study's without --force).
OUTPUTS = ("study.csv", "bias.csv", "allan.csv", "study.png", "allan.png")


def register(sub) -> None:
    p = sub.add_parser("lowrate-study", help="error of the mean rate over averaging angles per estimator, "
                                             "closed loop at 1 to 0.001 deg/s",
                       description="Closed-loop runs at 1, 0.1, 0.01 and 0.001 deg/s with virtual sensors; "
                                   "per estimator (encoder LS slope and two-point difference, gyro, per-sample "
                                   "PM, Kalman filter and smoother, windowed ML) the RMS error of the mean rate "
                                   "over averaging angles of 0.001-1 deg beside its Gaussian bound, the gyro-bias "
                                   "estimates against the true wandering bias, the Allan deviation of each "
                                   "estimator's error, and the table's true rate stability under gyro, "
                                   "encoder-position, windowed-ML rate and windowed-ML position feedback; CSVs and plots.")
    p.add_argument("--grades", nargs="+", default=["nav-fog", "tactical-fog"], metavar="GRADE",
                   help="gyro grades (default nav-fog tactical-fog)")
    p.add_argument("--runs", type=int, default=3, help="closed-loop runs per grade and rate (default 3)")
    p.add_argument("--rates", nargs="+", type=float, default=list(RATES_DPS), metavar="DPS",
                   help="held rates [deg/s] (default " + " ".join(f"{r:g}" for r in RATES_DPS) + ")")
    span = p.add_mutually_exclusive_group()
    span.add_argument("--full", action="store_true",
                      help=f"span of {SPAN_FULL:g} s per run (default {SPAN_DEFAULT:g} s): the 10 s windows too")
    span.add_argument("--span", type=float, default=None, metavar="S",
                      help="analysed span per run [s] (default %g; --full: %g): a window longer than the span is "
                           "not run, so 100 s windows need --span 100 (cost grows with the span)"
                           % (SPAN_DEFAULT, SPAN_FULL))
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--out", required=True, help="output folder (study.csv, bias.csv, allan.csv, study.png, allan.png)")
    p.add_argument("--fmu", default=None, help="table FMU (default: ratetable's own, built when missing)")
    p.add_argument("--force", action="store_true", help="replace the files of an earlier study in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _windows(L: float, span: float, n_total: int) -> list[tuple[int, int]]:
    """Sample index pairs (i0, i1) of all the non-overlapping windows of length L in the run's span (the
    run's last ``MARGIN`` seconds excluded)."""
    i_start = int(round((RAMP + SETTLE) / T0))
    n = int(round(L / T0))
    if n < 1 or L > span + 1e-12:
        return []
    out = []
    i0 = i_start
    n_end = n_total - int(round(MARGIN / T0))
    while i0 + n < n_end:
        out.append((i0, i0 + n))
        i0 += n
    return out


def _bound(gyro, encoder, w: float, L: float) -> float:
    n = int(round(L / T0)) + 1
    se = math.sqrt(encoder.error_law().var())
    sd_enc = se * math.sqrt(12.0 / (T0**2 * n * (n * n - 1))) if n >= 2 else math.inf
    sd_g = math.sqrt(gyro.arw**2 / L + gyro.bias_bound**2 / 3 + (w * gyro.sf_bound) ** 2 / 3)
    return (1 / sd_enc**2 + 1 / sd_g**2) ** -0.5


def _config(suite, w: float, seed, span: float, feedback: str) -> str:
    """The run config of one study run: ``feedback`` "gyro" (the built-in PI on ``gyro_w``), "position"
    (the position-synchronised PI, :data:`POSITION_PI`: rate term on ``gyro_w``, angle term on ``enc_phi``),
    "window" (the built-in PI on the windowed-ML estimate ``w_est``, accelerometers' centripetal channel
    not fused) or "window_position" (:data:`POSITION_PI` on the windowed ML's ``w_est`` and its angle
    ``phi_est``)."""
    import json

    from ratetable.units import DEG

    def toml(v):
        return ("true" if v else "false") if isinstance(v, bool) else json.dumps(v)

    if feedback == "gyro":
        fb = 'feedback = "gyro_w"\n'
    elif feedback == "position":
        fb = 'feedback = "gyro_w"\n[controller]\n' + "".join(f"{k} = {toml(v)}\n" for k, v in POSITION_PI.items())
    elif feedback == "window":
        fb = 'feedback = "w_est"\n[fusion]\nestimator = "window"\nacc_c = false\n'
    elif feedback == "window_position":
        law = {**POSITION_PI, "angle_feedback": "phi_est"}
        fb = ('feedback = "w_est"\n[controller]\n' + "".join(f"{k} = {toml(v)}\n" for k, v in law.items())
              + '[fusion]\nestimator = "window"\nacc_c = false\n')
    else:
        raise ValueError(f"lowrate-study: feedback must be 'gyro', 'position', 'window' or 'window_position', "
                         f"got {feedback!r}")
    return (f'[run]\nname = "lowrate"\n[loop]\nrate = {1 / T0:g}\n{fb}'
            f'[sensors]\nenabled = true\nseed = {int(seed)}\ngyro = "{suite.gyro.name}"\n'
            f'encoder = "{suite.encoder.name}"\n[reference]\nsettle = 0.0\nsegments = [\n'
            f'  {{kind = "ramp", rate_dps = {w / DEG!r}, duration = {RAMP!r}}},\n'
            f'  {{kind = "hold", rate_dps = {w / DEG!r}, duration = {SETTLE + span + MARGIN + T0!r}}},\n]\n')


def _stability(rec, w: float, span: float) -> dict:
    """The table's true rate stability: {angle: [true mean rate over each window - w]} [rad/s]."""
    import numpy as np

    phi = np.asarray(rec["phi"])
    out = {}
    for ang in ANGLES_DEG:
        for i0, i1 in _windows(math.radians(ang) / w, span, len(phi)):
            out.setdefault(ang, []).append(float((phi[i1] - phi[i0]) / ((i1 - i0) * T0) - w))
    return out


def _feedback_run(fmu, suite, w: float, seed, span: float, feedback: str) -> dict:
    """:func:`_stability` of a run with ``feedback`` "position", "window" or "window_position" (:func:`_config`)."""
    from ratetable.compose import build_run
    from ratetable.config.loader import loads

    with build_run(loads(_config(suite, w, seed, span, feedback), "<lowrate-study>"), fmu_path=fmu) as run_:
        rec = run_.execute()
    return _stability(rec, w, span)


def _allan_var(e, m):
    """Overlapping Allan variance of the error series ``e`` at factors ``m`` (:mod:`ratetable.stats.allan`)."""
    from ratetable.stats.allan import allan_deviation

    return allan_deviation(e, T0, m).adev ** 2


def allan_factors(n: int):
    """Averaging factors of the Allan deviation of a run's analysed span of ``n`` samples: octaves up to n/4."""
    from ratetable.stats.allan import octave_factors

    return octave_factors(n, 0.25)


def _one_run(fmu, suite, w: float, seed, span: float, models: dict) -> dict:
    """One closed-loop run under PI on ``gyro_w``: ``{"err": {(angle, est): [mean-rate errors]}, "bias":
    {(angle, est): [bias errors]}, "allan": {est: Allan variance of the rate error at allan_factors},
    "m": factors}`` [rad/s, (rad/s)^2].

    The run is built by the composition root from a run config (PI on ``gyro_w``, the suite's grades,
    a ramp of ``RAMP`` then a hold).  The true gyro bias is :meth:`ratetable.sensors.SensorRun.bias_of`
    of the run's seed (the draw plus the long-time wander); each estimator's estimate of it is the additive
    bias of the reading (``b_hat + M_hat x_b``, as ``bias_estimates()``).
    """
    import numpy as np
    from scipy.integrate import trapezoid  # np.trapezoid needs numpy >= 2 (pyproject allows 1.26)

    from ratetable.compose import build_run
    from ratetable.config.loader import loads
    from ratetable.estimators import suite_estimators
    from ratetable.estimators.kalman import KalmanRateEstimator
    from ratetable.estimators.window import WindowModel, WindowRateEstimator
    from ratetable.fusion.online import FusedRateEstimator
    from ratetable.sensors import SensorRun, dA0

    text = _config(suite, w, seed, span, "gyro")
    cfg = loads(text, "<lowrate-study>")
    with build_run(cfg, fmu_path=fmu) as run_:
        rec = run_.execute()
        r = float(run_.source.properties["r"])
        suite = run_.suite
    ests = suite_estimators(suite, r)
    g_est = ests["gyro"]
    sensors = [ests["encoder"], g_est, ests["tangential"]]
    chans = ("enc_phi", "gyro_w", "acc_t")
    cols = {c: np.asarray(rec[c]) for c in chans}
    t, phi, w_true = np.asarray(rec.t), np.asarray(rec["phi"]), np.asarray(rec["w"])
    n_total = len(t)
    b_true = SensorRun(suite, seed=cfg.sensors["seed"]).bias_of("gyro", n_total)

    def reading_bias(x):  # the additive bias of the reading from a bias in calibrated units
        return g_est.b_hat + g_est.M_hat * np.asarray(x)

    frames = [{"t": float(t[k]), **{c: float(cols[c][k]) for c in chans}} for k in range(n_total)]
    enc = suite.encoder
    z = cols["enc_phi"] - dA0(cols["enc_phi"], enc.harmonics_A, enc.harmonics_B)
    w_pm = FusedRateEstimator(sensors, T0=T0, w0=0.0, method="pm", record=False).replay({"t": t, **cols}, 0.0)
    kf = KalmanRateEstimator(sensors, T0=T0, w0=0.0)
    w_kf, b_kf = np.empty(n_total), np.empty(n_total)
    for k, f in enumerate(frames):
        w_kf[k] = kf.update(f).w
        b_kf[k] = kf.bias_estimates()["gyro_w"]
    # the streaming windowed ML as the loop runs it (a solve every 100 periods), replayed on these frames
    ws = WindowRateEstimator(sensors, T0=T0, w0=0.0)
    w_ws, b_ws = np.empty(n_total), np.empty(n_total)
    for k, f in enumerate(frames):
        w_ws[k] = ws.update(f).w
        b_ws[k] = ws.bias_estimates()["gyro_w"]
    key = suite.gyro.name
    if key not in models:
        models[key] = WindowModel(sensors, T0=T0)
    wm = models[key]
    bname = f"b_{g_est.name}"
    ks = KalmanRateEstimator(sensors, T0=T0, w0=w, w0_sd=1e-2)
    # the offline smoothers over the whole run (from rest): every window's mean rate from one solution
    xs_run, _ = KalmanRateEstimator(sensors, T0=T0, w0=0.0).smooth(frames, w0=0.0)
    b_ks_run = reading_bias(xs_run[:, 3])
    key_run = (key, n_total)
    if key_run not in models:
        models[key_run] = WindowModel(sensors, T0=T0)
    sol_run = models[key_run].solve(frames)
    phi_run = sol_run.phi
    b_w_run = float(reading_bias(sol_run.params[bname]))
    out: dict = {}
    bias: dict = {}
    for ang in ANGLES_DEG:
        L = math.radians(ang) / w
        for j, (i0, i1) in enumerate(_windows(L, span, n_total)):
            Lw = (i1 - i0) * T0
            truth = (phi[i1] - phi[i0]) / Lw
            sl = slice(i0, i1 + 1)
            tt = t[sl] - t[i0]
            e = {"enc_ls": np.polyfit(tt, z[sl], 1)[0], "enc_2pt": (z[i1] - z[i0]) / Lw,
                 "gyro": trapezoid(cols["gyro_w"][sl], tt) / Lw, "pm": trapezoid(w_pm[sl], tt) / Lw,
                 "kf": trapezoid(w_kf[sl], tt) / Lw}
            b_true_mean = float(np.mean(b_true[sl]))
            b = {"kf": b_kf[i1], "ks_run": float(np.mean(b_ks_run[sl])), "window_run": b_w_run,
                 "window_stream": b_ws[i1],
                 # the switch-on draw held: its error is the wander of the true bias since switch-on
                 "drawn": b_true[0]}
            if j < PER_WINDOW_SOLVES:
                xs, _ = ks.smooth(frames[sl], w0=w)
                e["ks"] = (xs[-1, 0] - xs[0, 0]) / Lw
                b["ks"] = float(np.mean(reading_bias(xs[:, 3])))
            if j < PER_WINDOW_SOLVES and i1 - i0 + 1 >= 3:
                sol = wm.solve(frames[sl])
                e["window"] = (sol.phi[-1] - sol.phi[0]) / Lw
                b["window"] = float(reading_bias(sol.params[bname]))
            e["ks_run"] = (xs_run[i1, 0] - xs_run[i0, 0]) / Lw
            e["window_run"] = (phi_run[i1] - phi_run[i0]) / Lw
            e["window_stream"] = trapezoid(w_ws[sl], tt) / Lw
            for name, v in e.items():
                out.setdefault((ang, name), []).append(float(v - truth))
            for name, v in b.items():
                bias.setdefault((ang, name), []).append(float(v - b_true_mean))
    for ang, v in _stability(rec, w, span).items():
        out[(ang, "stab_gyro")] = v
    # Allan deviation of each estimator's rate error over the analysed span (after the ramp and settle)
    i_start = int(round((RAMP + SETTLE) / T0))
    an = slice(i_start, n_total)
    ser = {"enc_diff": (np.diff(z) - np.diff(phi))[i_start - 1:] / T0,
           "gyro": (cols["gyro_w"][an] - g_est.b_hat) / g_est.M_hat - w_true[an],
           "pm": w_pm[an] - w_true[an], "kf": w_kf[an] - w_true[an], "ks_run": xs_run[an, 1] - w_true[an],
           "window_run": np.asarray(sol_run.w)[an] - w_true[an], "window_stream": w_ws[an] - w_true[an],
           "bias_true": b_true[an] - b_true[i_start]}
    m = allan_factors(n_total - i_start)
    allan = {name: _allan_var(v, m) for name, v in ser.items()}
    return {"err": out, "bias": bias, "allan": allan, "m": m}


def run(args) -> int:
    import numpy as np

    from ratetable.cli._outputs import check_dir
    from ratetable.errors import ConfigError
    from ratetable.sensors import get_grade
    from ratetable.source.noise import make_suite
    from ratetable.units import DEG

    if args.runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {args.runs}")
    rates = tuple(args.rates)
    bad = [r for r in rates if not (math.isfinite(r) and r > 0)]
    if bad or len(set(rates)) != len(rates):
        raise ConfigError(f"--rates must be distinct finite rates > 0 [deg/s], got {list(rates)}")
    if args.span is not None and not (math.isfinite(args.span) and args.span > 0):
        raise ConfigError(f"--span must be a finite time > 0 [s], got {args.span!r}")
    for g in args.grades:
        if type(get_grade(g)).__name__ != "GyroGrade":
            raise ConfigError(f"--grades: {g!r} is not a gyro grade")
    # the folder is only checked here and created once the FMU is found (a bad --fmu leaves nothing behind)
    out = check_dir(args.out, OUTPUTS, force=args.force, create=False)
    if args.fmu is not None and not Path(args.fmu).is_file():
        raise ConfigError(f"--fmu {args.fmu}: FMU not found")
    if args.fmu is None:
        from ratetable.compose import table_fmu
        from ratetable.config.loader import loads

        fmu = table_fmu(loads('[reference]\nsegments = [{kind = "hold", rate_dps = 0.0, duration = 1.0}]\n',
                              "<lowrate-study>"))
    else:
        fmu = Path(args.fmu)
    span = args.span if args.span is not None else SPAN_FULL if args.full else SPAN_DEFAULT
    from tqdm import tqdm

    jobs = [(g, rate, k) for g in args.grades for rate in rates for k in range(args.runs)]
    errs: dict = {}
    bias: dict = {}
    allan: dict = {}
    models: dict = {}
    t_start = time.perf_counter()
    root = np.random.SeedSequence(args.seed)
    seeds = root.spawn(len(jobs))
    done = 0
    try:
        for (g, rate, k), sq in tqdm(list(zip(jobs, seeds)), desc="lowrate-study", unit="run",
                                     disable=args.no_progress, file=sys.stderr):
            suite = make_suite(T0, g, "servo-qa2000", "servo-qa2000", "encoder-0.3as")
            seed = int(sq.generate_state(1)[0])
            res = _one_run(fmu, suite, rate * DEG, seed, span, models)
            fb_res = {fb: _feedback_run(fmu, suite, rate * DEG, seed, span, fb)
                      for fb in ("position", "window", "window_position")}
            # a run counts once all its flights are in (an interrupted run adds nothing)
            for (ang, name), v in res["err"].items():
                errs.setdefault((g, rate, ang, name), []).extend(v)
            for (ang, name), v in res["bias"].items():
                bias.setdefault((g, rate, ang, name), []).extend(v)
            for name, v in res["allan"].items():
                allan.setdefault((g, rate, name), (res["m"], []))[1].append(v)
            for fb, r in fb_res.items():
                for ang, v in r.items():
                    errs.setdefault((g, rate, ang, f"stab_{fb}"), []).extend(v)
            done += 1
    except KeyboardInterrupt:
        if not done:
            raise
        # keep the finished runs: the tables and plots of what is in, said to be partial
        print(f"\nlowrate-study: interrupted after {done} of {len(jobs)} runs; writing the tables of those",
              file=sys.stderr)
        _write(out, args.grades, rates, errs, bias, allan)
        raise
    rows = _write(out, args.grades, rates, errs, bias, allan)
    print(f"{len(jobs)} runs ({args.runs} per grade and rate, each also flown under encoder-position, "
          f"windowed-ML rate and windowed-ML position feedback), span {span:g} s each, in {time.perf_counter() - t_start:.0f} s; wrote "
          + ", ".join(str(out / f) for f in OUTPUTS))
    return 0


def _write(out: Path, grades, rates, errs: dict, bias: dict, allan: dict) -> list[dict]:
    """The study's tables (CSV), its printed table and plots from the runs collected so far; its rows."""
    import csv

    import numpy as np

    from ratetable.cli._outputs import wrote
    from ratetable.sensors import get_grade
    from ratetable.units import DEG

    out.mkdir(parents=True, exist_ok=True)
    rows, brows, arows = [], [], []
    enc = get_grade("encoder-0.3as")
    for g in grades:
        grade = get_grade(g)
        for rate in rates:
            w = rate * DEG
            for ang in ANGLES_DEG:
                L = math.radians(ang) / w
                bound = _bound(grade, enc, w, L) / w * 100
                for name in ESTIMATORS + STABILITY:
                    rms, se, n = _rms(errs.get((g, rate, ang, name), []))
                    rows.append({"grade": g, "rate_dps": rate, "angle_deg": ang, "window_s": L,
                                 "windows": n, "estimator": name, "rms_pct": rms / w * 100,
                                 "rms_se_pct": se / w * 100, "bound_pct": bound})
                bb = _bias_bound(grade, enc, L) / DPH
                for name in BIAS_ESTIMATORS:
                    rms, se, n = _rms(bias.get((g, rate, ang, name), []))
                    brows.append({"grade": g, "rate_dps": rate, "angle_deg": ang, "window_s": L, "windows": n,
                                  "estimator": name, "rms_dph": rms / DPH, "rms_se_dph": se / DPH,
                                  "bound_dph": bb, "prior_dph": grade.bias_bound / math.sqrt(3) / DPH})
            for name in ALLAN_SERIES:
                if (g, rate, name) not in allan:
                    continue
                m, vs = allan[(g, rate, name)]
                av = np.mean(np.array(vs), axis=0)  # the runs' Allan variances averaged
                for mi, a in zip(m.tolist(), av.tolist()):
                    arows.append({"grade": g, "rate_dps": rate, "estimator": name, "tau_s": mi * T0,
                                  "runs": len(vs), "adev_dph": math.sqrt(a) / DPH,
                                  "adev_pct": math.sqrt(a) / w * 100})
    for fname, rs in (("study.csv", rows), ("bias.csv", brows), ("allan.csv", arows)):
        with open(wrote(out / fname), "w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=list(rs[0]))
            wr.writeheader()
            wr.writerows(rs)
    _print_table(rows, brows, grades)
    _plot(rows, grades, wrote(out / "study.png"))
    _plot_allan(arows, grades, wrote(out / "allan.png"))
    return rows


def _rms(e) -> tuple[float, float, int]:
    """RMS of the errors ``e``, its Monte Carlo standard error and ``n``; NaN where there are none (and the
    standard error with one).

    Standard error by the delta method, ``sd(e^2) sqrt(tau / n) / (2 RMS)``, with the integrated
    autocorrelation time ``tau = 1 + 2 sum_l rho_l`` of the squared errors in window order (the lags up to
    the first non-positive ``rho_l``, at most 50): a run's windows are in sequence and not independent
    (adjacent windows share an end sample; one run's bias error is common to all its windows).
    """
    import numpy as np

    e = np.asarray(e, dtype=float)
    if not e.size:
        return math.nan, math.nan, 0
    x = e**2
    ms = float(np.mean(x))
    if e.size < 2 or ms <= 0:
        return math.sqrt(ms), math.nan, int(e.size)
    xc = x - ms
    v = float(np.mean(xc**2))
    tau = 1.0
    for lag in range(1, min(e.size - 1, 50) + 1):
        r = float(np.mean(xc[:-lag] * xc[lag:])) / v if v > 0 else 0.0
        if r <= 0:
            break
        tau += 2 * r
    se = float(np.std(x, ddof=1)) * math.sqrt(tau / e.size) / (2 * math.sqrt(ms))
    return math.sqrt(ms), se, int(e.size)


def _bias_bound(gyro, encoder, L: float) -> float:
    """Gaussian bound [rad/s] of a gyro-bias estimate from one window of length ``L``: the gyro's mean rate
    (``N / sqrt(L)``) against the encoder's LS slope (its s.d. as in :func:`_bound`), combined with the
    uniform prior's variance ``d^2 / 3``; the scale-factor error and the wander are left out."""
    n = int(round(L / T0)) + 1
    se = math.sqrt(encoder.error_law().var())
    var_enc = se**2 * 12.0 / (T0**2 * n * (n * n - 1)) if n >= 2 else math.inf
    var = gyro.arw**2 / L + var_enc
    return (1.0 / var + 3.0 / gyro.bias_bound**2) ** -0.5


def _ratio(d: dict):
    """``stab_window_position / min(stab_gyro, stab_position)`` of one cell's rows and its Monte Carlo error
    (the two RMS's standard errors combined as independent relative errors), or None."""
    keys = ("stab_gyro", "stab_position", "stab_window_position")
    if not all(k in d and d[k]["windows"] for k in keys):
        return None
    best = min((d["stab_gyro"], d["stab_position"]), key=lambda r: r["rms_pct"])
    num = d["stab_window_position"]
    q = num["rms_pct"] / best["rms_pct"]
    rel = math.hypot(num["rms_se_pct"] / num["rms_pct"], best["rms_se_pct"] / best["rms_pct"])
    return q, q * rel


def _print_table(rows, brows, grades) -> None:
    def f(v):
        return "-" if not math.isfinite(v) else f"{v:.3g}"

    print("error of the mean rate over the averaging angle, RMS in % of the rate (n: windows per cell; ks and window: "
          f"the first {PER_WINDOW_SOLVES} of each run)")
    for g in grades:
        print(f"\n{g}, encoder-0.3as, 1 kHz, PI on gyro_w")
        print("| rate deg/s | angle deg | window s | n | " + " | ".join(ESTIMATORS) + " | bound |")
        print("|---" * (5 + len(ESTIMATORS)) + "|")
        cells: dict = {}
        for r in rows:
            if r["grade"] == g and r["estimator"] in ESTIMATORS:
                cells.setdefault((r["rate_dps"], r["angle_deg"]), []).append(r)
        for (rate, ang), rs in cells.items():
            if not any(r["windows"] for r in rs):
                continue
            n = max(r["windows"] for r in rs)
            print(f"| {rate:g} | {ang:g} | {rs[0]['window_s']:.3g} | {n} | "
                  + " | ".join(f(r["rms_pct"]) for r in rs) + f" | {f(rs[0]['bound_pct'])} |")
        print(f"\n{g}: the table's true rate stability (true mean rate over the angle vs the commanded), RMS %,"
              f" under PI on gyro_w, the position PI on enc_phi, PI on the windowed-ML rate and the position PI on "
              f"the windowed-ML rate and angle; the last over the better of the first two, with its Monte Carlo "
              f"error (delta method)")
        print("| rate deg/s | angle deg | n | gyro_w feedback | enc_phi position | window feedback | "
              "window position | ratio |")
        print("|---|---|---|---|---|---|---|---|")
        st: dict = {}
        for r in rows:
            if r["grade"] == g and r["estimator"] in STABILITY and r["windows"]:
                st.setdefault((r["rate_dps"], r["angle_deg"]), {})[r["estimator"]] = r
        for (rate, ang), d in st.items():
            q = _ratio(d)
            print(f"| {rate:g} | {ang:g} | {max(x['windows'] for x in d.values())} | "
                  + " | ".join(f(d[k]["rms_pct"]) if k in d else "-" for k in STABILITY)
                  + (f" | {q[0]:.2f} ± {q[1]:.2f} |" if q else " | - |"))
        print(f"\n{g}: gyro bias estimate against the true bias's mean over the window, RMS deg/h "
              f"(drawn: the switch-on draw, i.e. the wander)")
        print("| rate deg/s | angle deg | n | " + " | ".join(BIAS_ESTIMATORS) + " | bound | prior |")
        print("|---" * (5 + len(BIAS_ESTIMATORS)) + "|")
        bc: dict = {}
        for r in brows:
            if r["grade"] == g and r["windows"]:
                bc.setdefault((r["rate_dps"], r["angle_deg"]), {})[r["estimator"]] = r
        for (rate, ang), d in bc.items():
            x = next(iter(d.values()))
            print(f"| {rate:g} | {ang:g} | {max(v['windows'] for v in d.values())} | "
                  + " | ".join(f(d[k]["rms_dph"]) if k in d else "-" for k in BIAS_ESTIMATORS)
                  + f" | {f(x['bound_dph'])} | {f(x['prior_dph'])} |")


def _panels(grades, rows):
    """A figure with one log-log panel per grade (row) and rate of ``rows`` (column, fastest first), titled
    and gridded: ``(fig, axes, [(ax, grade, rate), ...])``."""
    from ratetable._plotting import pyplot

    plt = pyplot()
    rates = sorted({r["rate_dps"] for r in rows}, reverse=True)
    fig, axes = plt.subplots(len(grades), len(rates), figsize=(4 * len(rates), 3.2 * len(grades)),
                             squeeze=False)
    cells = []
    for i, g in enumerate(grades):
        for j, rate in enumerate(rates):
            ax = axes[i][j]
            ax.set_title(f"{g}, {rate:g} deg/s", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            cells.append((ax, g, rate))
    return fig, axes, cells


def _legend(fig) -> None:
    """The legend on the first panel that has curves (a study cut short by Ctrl-C may leave the first empty)."""
    for ax in fig.axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
            return


def _plot_allan(arows, grades, path) -> None:
    from ratetable._plotting import save_figure

    fig, axes, cells = _panels(grades, arows)
    for ax, g, rate in cells:
        for name in ALLAN_SERIES:
            pts = [(r["tau_s"], r["adev_dph"]) for r in arows
                   if r["grade"] == g and r["rate_dps"] == rate and r["estimator"] == name]
            if pts:
                ax.loglog(*zip(*pts), marker=".", label=name, ls="--" if name == "bias_true" else "-")
        ax.set_xlabel("tau [s]")
        ax.set_ylabel("Allan dev. of rate error [deg/h]")
    _legend(fig)
    save_figure(fig, path)


def _plot(rows, grades, path) -> None:
    from ratetable._plotting import save_figure

    fig, axes, cells = _panels(grades, rows)
    for ax, g, rate in cells:
        sel = [r for r in rows if r["grade"] == g and r["rate_dps"] == rate]
        for name in ESTIMATORS:
            pts = [(r["angle_deg"], r["rms_pct"]) for r in sel if r["estimator"] == name and r["windows"]]
            if pts:
                ax.loglog(*zip(*pts), marker="o", label=name)
        for name, mk in zip(STABILITY, "sDvP"):
            pts = [(r["angle_deg"], r["rms_pct"]) for r in sel if r["estimator"] == name and r["windows"]]
            if pts:
                ax.loglog(*zip(*pts), marker=mk, ls=":", label=name)
        bd = sorted({(r["angle_deg"], r["bound_pct"]) for r in sel if r["windows"]})
        if bd:
            ax.loglog(*zip(*bd), "k--", label="bound")
        ax.set_xlabel("averaging angle [deg]")
        ax.set_ylabel("RMS error of mean rate [%]\n(dotted: table's true rate)")
    _legend(fig)
    save_figure(fig, path)
