"""The composition root: a run config in, a run (and its run folder) out.

This is the one module that knows every stage of the pipeline
(docs/architecture.md): it builds the table source, the rate reference, the
controller, the estimator and the recording from a validated
:class:`~ratetable.config.schema.RunConfig`, and :func:`run_job` (behind
``ratetable demo`` and ``ratetable run``) runs them and hands the recording
to the report.  It does not know how any stage works inside.

Checks that need runtime objects happen here, before anything runs, with
the config's ``<file>: [section] key`` messages: sensor grades (name and
kind), ``[source]`` kinds not available in this build, ``[plant]`` names
against the FMU's parameters (and parameters the virtual sensors draw) and
their values against the ranges the FMU declares, the RK4 substep against
the plant's poles, a reference rate beyond the table's top speed
(:mod:`ratetable.preflight`), ``[loop] feedback = "w"`` (the true rate) on
a source without truth.

Run folder ``<out>/<UTC timestamp>_<name>/`` (docs/closed_loop.md):

============== ===============================================================
recording.csv  one row per sample (:mod:`ratetable.loop.recorder`): ``#``
               metadata lines (source, channels, ...), ``# units: ...``,
               header, ``%.17g`` values
config.toml    the resolved config (every default filled in); re-run with
               ``ratetable run config.toml``
summary.json   per-segment statistics, timings, parameters, final state
               (:mod:`ratetable.report.summary`)
\\*.png         plots (:mod:`ratetable.report.plots`), unless ``[run] plots = false``
============== ===============================================================
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np

from ratetable.config.loader import dumps
from ratetable.config.schema import RunConfig
from ratetable.errors import ConfigError, RateTableError

__all__ = ["Run", "build_run", "build_table", "table_fmu", "config_warnings", "build_reference", "build_suite", "run_job", "JobResult", "make_run_dir", "FILES"]

#: Files of a run folder (plots: :data:`ratetable.report.plots.PLOTS`).
FILES = ("recording.csv", "config.toml", "summary.json")

# --------------------------------------------------------------------------- parts
def _grade(cfg: RunConfig, where: str, name: str, cls_name: str):
    from ratetable import sensors

    g = sensors.GRADES.get(name)
    ok = sorted(n for n, x in sensors.GRADES.items() if type(x).__name__ == cls_name)
    if g is None:
        raise ConfigError(f"{where}: unknown sensor grade; {cls_name} grades: {', '.join(ok)}, got {name!r}")
    if type(g).__name__ != cls_name:
        raise ConfigError(f"{where}: is a {type(g).__name__}, not a {cls_name}; {cls_name} grades: "
                          f"{', '.join(ok)}, got {name!r}")
    return g


def build_suite(cfg: RunConfig):
    """The sensor suite of ``[sensors]`` at the loop period: the FMU's four sensors (grades) and the
    ``[sensors.<name>]`` sensors it does not have; names and kinds checked."""
    from ratetable import sensors

    grades = {role: _grade(cfg, cfg.where("sensors", role), cfg.sensors[role], sensors.KINDS[kind].grade)
              for role, (kind, *_) in sensors.ROLES.items()}
    extra = []
    for name, t in _extra_tables(cfg).items():
        g = _grade(cfg, f"{cfg.origin}: [sensors.{name}] grade", t["grade"], sensors.KINDS[t["kind"]].grade)
        try:
            extra.append(sensors.SensorSpec(name, t["kind"], g))
        except ConfigError as exc:
            raise ConfigError(f"{cfg.origin}: [sensors.{name}]: {exc}") from None
    try:
        return sensors.SensorSuite(T0=1.0 / cfg.loop["rate"], extra=tuple(extra), long_time=cfg.sensors["long_time"],
                                   **grades)
    except ConfigError as exc:
        raise ConfigError(f"{cfg.where('sensors')}: {exc}") from None


def _extra_tables(cfg: RunConfig) -> dict:
    """``[sensors.<name>]`` tables of the config (sensors the FMU does not have)."""
    return {k: v for k, v in cfg.sensors.items() if isinstance(v, dict)}


def build_reference(cfg: RunConfig):
    """The rate reference: :class:`~ratetable.loop.setpoint.SegmentSchedule` or ``ProfileReference``."""
    from ratetable.loop.setpoint import ProfileReference, Segment, SegmentSchedule
    from ratetable.units import dps_to_rads

    if cfg.profile is not None:
        return ProfileReference.from_csv(cfg.profile)
    segs = [Segment(s["kind"], s["duration"], dps_to_rads(s["rate_dps"]), s["label"]) for s in cfg.segments]
    return SegmentSchedule(segs, w_start=dps_to_rads(cfg.reference["start_dps"]))


def config_warnings(cfg: RunConfig) -> list[str]:
    """What in a valid config will not give what the user probably wants (printed before the run)."""
    out = []
    for i, s in enumerate(cfg.segments):
        if s["settle"] >= s["duration"]:
            out.append(f"{cfg.where('reference', f'segments[{i}]')}: settle {s['settle']:g} s >= duration "
                       f"{s['duration']:g} s: this segment gets no statistics")
    return out


def _fmu_file(cfg: RunConfig, fmu_path) -> Path:
    """The FMU to load: a given one as it is (never rebuilt or written; a stale ratetable FMU is an error),
    else ratetable's own, built first when missing or stale."""
    from ratetable.compiler.build import ensure_fmu, own_fmu

    if fmu_path is not None:
        return ensure_fmu(fmu_path)
    if cfg.source["fmu"]:
        return ensure_fmu(cfg.source["fmu"])
    # = ensure_fmu(), saying so when the FMU has to be (re)built (first run, edited sources)
    t0 = time.perf_counter()
    res = own_fmu()
    if res.built:
        print(f"built the table FMU {res.path} in {time.perf_counter() - t0:.1f} s (first use or "
              f"sources changed)", file=sys.stderr)
    return res.path


#: ``[source] loop = "table"`` with ``[reference] segments``: the rows uploaded sample them at this period [s].
TABLE_PROFILE_DT = 0.01


def _table_profile(cfg: RunConfig, reference) -> list[tuple]:
    """The rows (t, phi_ref, w_ref, a_ref, v_ff; SI) the table's own controller flies in table loop: a
    ``[reference] profile`` CSV's rows as they are; segments sampled every :data:`TABLE_PROFILE_DT`
    (phi by the trapezoid rule, a by differences; no feedforward: the table's controller has its own)."""
    import numpy as np

    if cfg.profile is not None:
        from ratetable.profiles import Profile

        p = Profile.from_csv(cfg.profile)
        return list(zip(p.t, p.phi_ref, p.w_ref, p.a_ref, p.v_ff))
    t = np.arange(0.0, float(reference.duration) + TABLE_PROFILE_DT / 2, TABLE_PROFILE_DT)
    w = np.array([reference(x) for x in t])
    phi = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * TABLE_PROFILE_DT)])
    a = np.gradient(w, TABLE_PROFILE_DT)
    return list(zip(t, phi, w, a, np.zeros_like(t)))


def table_fmu(cfg: RunConfig, fmu_path=None) -> Path:
    """The table FMU a run of ``cfg`` loads (``fmu_path``, else ``[source] fmu``, else ratetable's own, built
    first when missing or stale): a campaign builds it once on the client and gives it to every run."""
    return _fmu_file(cfg, fmu_path)


def _build_source(cfg: RunConfig, suite, fmu_path, reference=None):
    """The table source of ``[source]`` and the names of the parameters its virtual sensors draw."""
    kind = cfg.source["kind"]
    if kind == "recorded":
        from ratetable.source.recorded import RecordedTable

        return RecordedTable(cfg.source["recording"])
    if kind == "remote":
        from ratetable.source.remote import RemoteTable

        from ratetable.errors import DriverError

        profile = _table_profile(cfg, reference) if cfg.source["loop"] == "table" else None
        try:
            return RemoteTable(cfg.source["address"], loop=cfg.source["loop"], profile=profile,
                               max_lag_s=cfg.source["max_lag_s"] or None)
        except (ConfigError, DriverError) as exc:  # an address that does not parse, a table that does not answer
            cls = ConfigError if isinstance(exc, ConfigError) else DriverError
            raise cls(f"{cfg.where('source', 'address')}: {exc}") from exc
    if kind != "fmu":
        raise ConfigError(f"{cfg.where('source', 'kind')}: {kind!r} tables are not available in this version "
                          f"(only 'fmu', 'recorded' and 'remote'), got {kind!r}")
    return build_table(cfg, suite, fmu_path)


def build_table(cfg: RunConfig, suite=None, fmu_path=None):
    """The simulated table (:class:`~ratetable.source.fmu_table.FmuTable`) of a config's ``[loop]``,
    ``[sensors]``, ``[plant]`` and ``[disturbance]``, whatever its ``[source] kind`` (the emulator runs it
    behind its sockets; ``[source] fmu`` or ``fmu_path`` or ratetable's own FMU)."""
    suite = build_suite(cfg) if suite is None else suite
    from ratetable.plant.plant import Plant
    from ratetable.sensors import SensorRun
    from ratetable.source.fmu_table import ExtraReadings, FmuTable
    from ratetable.source.interface import FmuInterface
    from ratetable.source.noise import SensorNoise

    lp, sn = cfg.loop, cfg.sensors
    plant = Plant(_fmu_file(cfg, fmu_path), solver=lp["solver"], max_step=lp["rk4_max_step"],
                  rtol=lp["cvode_rtol"], atol=lp["cvode_atol"], backend=lp["rk4_backend"])
    try:
        iface = FmuInterface(plant.fmu, cfg.source["map"], where=cfg.where("source.map"))
        # an FMU with ratetable's sensors gets their errors as noise inputs; a plant-only FMU gets its four
        # sensors from the Python sensor model on its true motion (docs/bring-your-own-fmu.md)
        own_sensors = iface.has_sensors
        noise, drawn = None, []
        if sn["enabled"] and own_sensors:
            noise = SensorNoise(suite, seed=sn["seed"])
            drawn = list(SensorRun(suite, seed=sn["seed"]).params)
        names = plant.parameter_names
        for k in cfg.plant:
            if k not in names:
                raise ConfigError(f"{cfg.where('plant', k)}: not a parameter of the table FMU; "
                                  f"parameters: {', '.join(names)}")
            if k in drawn:
                raise ConfigError(f"{cfg.where('plant', k)}: drawn per run by the virtual sensors "
                                  f"([sensors] enabled = true); set enabled = false to fix it by hand")
        r = None
        if not own_sensors:
            if sn["r"] > 0 and iface.has("r"):
                raise ConfigError(f"{cfg.where('sensors', 'r')}: the FMU has its own parameter r "
                                  f"({iface.fmu_name('r')!r}); set [plant] {iface.fmu_name('r')} instead")
            if not iface.has("r"):
                if not sn["r"] > 0:
                    raise ConfigError(f"{cfg.where('sensors', 'r')}: {plant.fmu.path.name} has no sensors and no "
                                      f"parameter r: give the accelerometers' radius [m] (the Python sensor model "
                                      f"computes the readings from the table's motion)")
                r = sn["r"]
        from ratetable.preflight import check_plant_values, check_rk4_step

        check_plant_values(cfg, plant.parameter_ranges, plant.fmu.path.name)
        check_rk4_step(cfg, plant)
        extra = None
        if suite.extra or not own_sensors:
            extra = ExtraReadings(suite, seed=sn["seed"], ideal=not sn["enabled"], roles=not own_sensors)
        table = FmuTable(plant, noise=noise, tau_dist=cfg.disturbance["torque"], parameters=cfg.plant, extra=extra,
                         names=iface, r=r)  # checks the interface: one error listing all that is missing
        if own_sensors and sn["r"] > 0:
            raise ConfigError(f"{cfg.where('sensors', 'r')}: used only with a table FMU without sensors; "
                              f"{plant.fmu.path.name} has its own sensors (their radius is its parameter r)")
        return table
    except BaseException:
        plant.close()
        raise


def _build_estimator(cfg: RunConfig, suite, source):
    """The streaming estimator of ``[fusion]`` over the fused sensors of the suite."""
    from ratetable.estimators import ROLE_ESTIMATES, suite_estimators
    from ratetable.sensors import ROLES
    from ratetable.estimators.stream import make_estimator

    fu = cfg.fusion
    r = source.properties.get("r")
    if r is None:
        raise ConfigError(f"{cfg.where('fusion')}: the table source does not state the accelerometers' "
                          f"radius 'r' that the fused estimate needs")
    ests = suite_estimators(suite, float(r), clk_bound=fu["clk_bound"])
    cal = cfg.sensors["encoder_calibration"]
    if cal is not None:
        # the fitted dA0 replaces the grade's in every estimator's view of the FMU's encoder
        from ratetable.calibration.report import read_encoder_calibration

        enc = ROLE_ESTIMATES["encoder"]
        try:
            ests[enc] = ests[enc].with_systematic(*read_encoder_calibration(cal))
        except ConfigError as exc:
            raise ConfigError(f"{cfg.where('sensors', 'encoder_calibration')}: {exc}") from None
    fused = [ROLE_ESTIMATES[role] for role in ROLES if fu[role]]
    fused += [name for name, t in _extra_tables(cfg).items() if t["fuse"]]
    if not fused:
        raise ConfigError(f"{cfg.where('fusion')}: no sensor is fused (gyro, encoder, acc_t, acc_c are false and "
                          f"no [sensors.<name>] has fuse = true)")
    sensors = [e for name, e in ests.items() if name in fused]
    options = {"method": fu["method"], "gate": fu["gate"], "drop_ratio": fu["drop_ratio"], "r": float(r)}
    if fu["estimator"] == "per-sample":
        options["record"] = False  # no per-sample history lists on the run path: memory flat
    if fu["estimator"] == "kalman":
        options["jerk_psd"] = fu["kalman_jerk_psd"]
    if fu["estimator"] == "window":
        options.update(every=fu["window_every"], accel_psd=fu["window_accel_psd"],
                       scale_factor=fu["window_scale_factor"], accel_max=fu["window_accel_max"])
    return make_estimator(fu["estimator"], sensors, T0=suite.T0, w0=float(source.initial_rate), **options)


def _build_controller(cfg: RunConfig, reference):
    lp, ct = cfg.loop, cfg.controller
    dt = 1.0 / lp["rate"]
    if (ct["kind"], ct["mode"]) == ("pi", "rate"):
        from ratetable.loop.controllers import PIRateController

        ff = getattr(reference, "feedforward", None) if ct["feedforward"] else None
        return PIRateController(reference, dt, kp=ct["kp"], ki=ct["ki"], v_limit=ct["v_limit"],
                                t_track=ct["t_track"], feedback=lp["feedback"], feedforward=ff)
    from ratetable.control import make_controller  # a designed law (ratetable design): PID, LQR, a position mode

    law = {k: v for k, v in ct.items() if v is not None}
    return make_controller(law, reference, rate=lp["rate"], feedback=lp["feedback"], params=cfg.plant or None)


@dataclass
class Run:
    """A run built from a config: its parts, ready to :meth:`execute` (close it, or use ``with``)."""

    cfg: RunConfig
    source: Any
    reference: Any
    controller: Any
    estimator: Any
    runner: Any
    duration: float
    suite: Any = None
    extra: dict = field(default_factory=dict)

    def execute(self):
        """Run the loop once; the :class:`~ratetable.loop.recorder.Recording`."""
        return self.runner.run(self.duration)

    def close(self) -> None:
        self.source.close()

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def build_run(cfg: RunConfig, *, fmu_path: str | Path | None = None,
              progress: Callable[[int, int], None] | None = None) -> Run:
    """Build the run of ``cfg``: source, reference, controller, estimator and loop runner.

    Parameters
    ----------
    cfg : the validated config.
    fmu_path : table FMU (overrides ``[source] fmu``; default: ratetable's own, built on first use).
    progress : the runner's ``(k, n)`` callback.
    """
    from ratetable.loop.runner import LoopRunner

    suite = build_suite(cfg)
    reference = build_reference(cfg)
    duration = float(cfg.run["duration"]) if cfg.run["duration"] is not None else float(reference.duration)
    source = _build_source(cfg, suite, fmu_path, reference)
    try:
        plant = getattr(source, "plant", None)
        if plant is not None:
            from ratetable.preflight import check_reachable

            check_reachable(cfg, reference, {**plant.parameters, **cfg.plant})
        feedback = cfg.loop["feedback"]
        if feedback == "w" and not source.has_truth:
            raise ConfigError(f"{cfg.where('loop', 'feedback')}: 'w' is the true rate, which only a simulated "
                              f"table has; this source's channels: {', '.join(source.names())}")
        estimator = _build_estimator(cfg, suite, source) if feedback == "w_est" else None
        if cfg.controller.get("angle_feedback") == "phi_est":
            if estimator is None:
                raise ConfigError(f"{cfg.where('controller', 'angle_feedback')}: 'phi_est' is the streaming "
                                  f"estimator's angle; it needs [loop] feedback = 'w_est' (got {feedback!r}) and "
                                  f"an estimator with an angle ([fusion] estimator = 'window')")
            if not callable(getattr(estimator, "angle", None)):
                raise ConfigError(f"{cfg.where('controller', 'angle_feedback')}: 'phi_est' needs an estimator with "
                                  f"an angle estimate; [fusion] estimator = {cfg.fusion['estimator']!r} has none "
                                  f"(the windowed ML, estimator = 'window', has one)")
        if getattr(source, "loop", "host") == "table":  # the table's own controller flies the reference
            from ratetable.loop.controllers import TableLoop

            controller = TableLoop(reference, 1.0 / cfg.loop["rate"])
        else:
            controller = _build_controller(cfg, reference)
        runner = LoopRunner(source, controller, rate=cfg.loop["rate"], estimator=estimator, progress=progress,
                            compiled=cfg.loop["compiled"])
    except BaseException:
        source.close()
        raise
    return Run(cfg, source, reference, controller, estimator, runner, duration, suite)


# --------------------------------------------------------------------------- the job
@dataclass
class JobResult:
    """What :func:`run_job` produced."""

    run_dir: Path
    summary: dict
    recording: Any


def make_run_dir(out: str | Path, name: str) -> Path:
    """Create ``<out>/<UTC timestamp>_<name>/`` (``-2``, ``-3``... if taken in the same second)."""
    out = Path(out)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the output folder {str(out)!r}: {exc.strerror or exc}") from None
    for i in range(1, 1000):
        d = out / (f"{stamp}_{name}" if i == 1 else f"{stamp}_{name}-{i}")
        try:
            d.mkdir()
            return d
        except FileExistsError:
            continue
    raise ConfigError(f"{out}: more than 999 runs named {name!r} in one second")


def _json_safe(x):
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def _run_meta(cfg: RunConfig, run: Run) -> dict:
    """What the run folder's meta.json says before the first frame: config, versions, FMU, seeds."""
    import hashlib
    from importlib import metadata

    import ratetable

    versions = {"ratetable": ratetable.__version__, "python": sys.version.split()[0]}
    for pkg in ("numpy", "scipy", "fmpy", "casadi", "control", "pyarrow"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    meta: dict = {"name": cfg.run["name"], "config_file": cfg.origin, "config": cfg.to_dict(),
                  "versions": versions, "sensor_seed": cfg.sensors["seed"] if cfg.sensors["enabled"] else None,
                  "duration_s": run.duration}
    fmu = getattr(getattr(run.source, "plant", None), "fmu", None)
    if fmu is not None:
        h = hashlib.sha256(Path(fmu.path).read_bytes()).hexdigest()
        meta["fmu"] = {"path": str(fmu.path), "sha256": h, "model": fmu.md.modelName,
                       "description": fmu.md.description}
    if getattr(run.source, "idn", None) is not None:  # a table controller: who it is and where
        meta["table"] = {"idn": run.source.idn, "address": run.source.address}
    return meta


class _StopOnSigint:
    """While active, the first Ctrl-C asks the runner to stop at the end of the period; a second one
    interrupts at once (KeyboardInterrupt)."""

    def __init__(self, runner, stream):
        self.runner, self.stream, self.hits = runner, stream, 0

    def __enter__(self):
        import signal
        import threading

        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        self.hits += 1
        if self.hits > 1:
            raise KeyboardInterrupt
        print("\ninterrupt: stopping at the end of this period (Ctrl-C again to stop at once)", file=sys.stderr)
        self.runner.request_stop()

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def run_job(cfg: RunConfig, out: str | Path | None = None, *, plots: bool | None = None,
            progress: bool = True, fmu_path: str | Path | None = None,
            stream: TextIO | None = None) -> JobResult:
    """Run a config, streaming its run folder; then summarise, export and plot it; print the summary.

    The run folder is created before the first period; ``meta.json`` and
    ``config.toml`` are written first, the frames as the run goes
    (:mod:`ratetable.runfolder`).  Ctrl-C stops the run at the end of
    the current period: the folder is marked ``interrupted``, the summary of
    the part run is written, and ``JobResult.summary["state"]`` says so (the
    CLI exits 130).

    Parameters
    ----------
    cfg : the validated config.
    out : parent of the run folder (default ``[run] out``).
    plots : override ``[run] plots``.
    progress : show progress bars (on stderr).
    fmu_path : table FMU (default: ``[source] fmu``, else ratetable's own).
    """
    from tqdm import tqdm

    from ratetable.loop.recorder import export_csv
    from ratetable.runfolder import RunRecorder
    from ratetable.report.summary import format_summary, summarise

    stream = stream if stream is not None else sys.stdout
    wall0 = time.perf_counter()
    parent = Path(out if out is not None else cfg.run["out"])
    if parent.exists() and not parent.is_dir():
        raise ConfigError(f"output folder {str(parent)!r} is a file, not a folder")
    # no total until the runner says how many periods (a placeholder total would show "0.00/1.00 ?step/s")
    bar = tqdm(total=None, unit="step", unit_scale=True, desc=cfg.run["name"], disable=not progress,
               file=sys.stderr, leave=False)

    def tick(k, n):
        if bar.total != n:
            bar.reset(total=n)
        bar.update(k - bar.n)

    fusion_stats = None
    try:
        with build_run(cfg, fmu_path=fmu_path, progress=tick) as run:
            for w in config_warnings(cfg):  # a config that builds, but will not give what was probably meant
                print(f"warning: {w}", file=sys.stderr)
            run_dir = make_run_dir(parent, cfg.run["name"])
            stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
            (run_dir / FILES[1]).write_text(dumps(cfg, header=f"resolved config of run {run_dir.name} ({stamp})\n"
                                                              f"source: {cfg.origin}"))
            recorder = RunRecorder(run_dir, _run_meta(cfg, run))
            try:
                with _StopOnSigint(run.runner, stream):
                    folder = run.runner.run(run.duration, recorder)
            except RateTableError as exc:  # the run failed in a period: say where its frames are
                raise type(exc)(f"{exc}\n(the run failed after {recorder.rows} periods; they are kept in "
                                f"{run_dir}, marked failed)") from exc
            if run.estimator is not None:
                fusion_stats = run.estimator.stats()
    finally:
        bar.close()

    state = folder.state
    try:
        summary, windows = summarise(folder, cfg, run_dir=run_dir, fusion_stats=fusion_stats)
        files = [FILES[1], "meta.json", "frames.arrows", "events.jsonl", "status.json"]
        starts = np.array([w["t_start"] for w in windows])
        seg = {"segment": ("1", lambda b: (np.searchsorted(starts, b["t"], side="right") - 1).astype(float))}
        n_rows = summary["n_steps"]
        if cfg.run["csv"]:
            with tqdm(total=n_rows, unit="row", unit_scale=True, desc="recording.csv", disable=not progress,
                      file=sys.stderr, leave=False) as wbar:
                export_csv(folder, run_dir / FILES[0], extra=seg, progress=lambda d: wbar.update(d - wbar.n))
            files.insert(0, FILES[0])
        do_plots = cfg.run["plots"] if plots is None else plots
        if do_plots and n_rows > 1:
            from ratetable.report.plots import PLOTS, load_for_plots, plot_run

            with tqdm(total=len(PLOTS), unit="plot", desc="plots", disable=not progress, file=sys.stderr,
                      leave=False) as pbar:
                rec = load_for_plots(folder)
                files += [p.name for p in plot_run(rec, windows, run_dir, title=cfg.run["name"])]
                pbar.update(len(PLOTS))
        summary["files"] = files + [FILES[2]]
        summary["total_wall_s"] = time.perf_counter() - wall0
        (run_dir / FILES[2]).write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
    except OSError as exc:
        raise RateTableError(f"writing the run folder {run_dir} failed: {exc}") from exc
    print(format_summary(summary), file=stream)
    if state != "complete":
        print(f"{state}: {summary['n_steps']} of {summary['planned_steps']} periods recorded; the run folder "
              f"{run_dir} keeps them (frames.arrows, recording.csv) with the summary of the part run",
              file=stream)
    return JobResult(run_dir, summary, folder)
