"""Per-segment statistics of a closed-loop run and the printed summary.

The report works from a recording and the resolved config alone (what a
run folder holds), never from the live pipeline.

When the source is a simulation, the rate error is ``e = w - w_ref``: the
*true* platform rate (FMU state, no sensor error) minus the reference, so it
shows what the table really does, including what the controller cannot see
(gyro bias and scale-factor error are tracked, not rejected, when the loop
closes on the gyro).  The error the controller sees, ``gyro_w - w_ref``, is
reported beside it.  A real table has no truth: then the ``err_*`` entries
are None and the measured errors (gyro, fused estimate) are what is reported.

Each segment's statistics use its *settled part* ``[t_start + settle,
t_end)``: the transient after a step or the start of a ramp is left out.  The
last segment extends to the end of the run when the run is longer than the
reference.  Values are SI (rad/s) in ``summary.json`` with the deg/h
equivalents beside them (``*_dph``), converted by :mod:`ratetable.units`.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ratetable.units import rads_to_dph

__all__ = ["segment_windows", "segment_stats", "format_summary", "summarise", "fusion_summary"]


def segment_windows(cfg, duration: float) -> list[dict]:
    """``[{label, kind, rate_dps, t_start, t_end, settle}]`` of the run's segments."""
    if cfg.profile is not None:
        return [{"label": "profile", "kind": "profile", "rate_dps": None, "t_start": 0.0, "t_end": duration,
                 "settle": cfg.reference["settle"]}]
    out, t = [], 0.0
    for i, s in enumerate(cfg.segments):
        t1 = t + s["duration"]
        out.append({"label": s["label"] or f"{i + 1}:{s['kind']}", "kind": s["kind"], "rate_dps": s["rate_dps"],
                    "t_start": t, "t_end": t1, "settle": s["settle"]})
        t = t1
    out[-1]["t_end"] = max(out[-1]["t_end"], duration)
    return out


def _stats(x: np.ndarray, prefix: str) -> dict:
    if x.size == 0:
        return {f"{prefix}_mean_rad_s": None, f"{prefix}_std_rad_s": None, f"{prefix}_mean_dph": None,
                f"{prefix}_std_dph": None}
    m, s = float(np.mean(x)), float(np.std(x, ddof=1)) if x.size > 1 else 0.0
    return {f"{prefix}_mean_rad_s": m, f"{prefix}_std_rad_s": s,
            f"{prefix}_mean_dph": rads_to_dph(m), f"{prefix}_std_dph": rads_to_dph(s)}


def segment_stats(t: np.ndarray, w: np.ndarray | None, w_ref: np.ndarray, gyro_w: np.ndarray,
                  windows: Sequence[dict], w_est: np.ndarray | None = None) -> list[dict]:
    """Rate-error statistics of the settled part of each window.

    Parameters
    ----------
    t, w, w_ref, gyro_w : recorded samples [s], [rad/s] (``w``, the truth, None on a real table).
    windows : from :func:`segment_windows`.
    w_est : the fused estimate, when the run had one [rad/s].

    Returns
    -------
    One dict per window: the window, ``n`` settled samples and mean/std of
    ``w - w_ref`` (``err_*``) and ``gyro_w - w_ref`` (``gyro_err_*``), plus
    ``err_max_abs_*`` over the settled part; with ``w_est`` also mean/std of
    ``w_est - w_ref`` (``est_err_*``).
    """
    rows = []
    e = None if w is None else w - w_ref
    eg = gyro_w - w_ref
    ee = None if w_est is None else w_est - w_ref
    for win in windows:
        t0 = win["t_start"] + win["settle"]
        m = (t >= t0) & (t < win["t_end"])
        row = dict(win, settled_from=t0, n=int(m.sum()))
        row.update(_stats(e[m] if e is not None else np.empty(0), "err"))
        row.update(_stats(eg[m], "gyro_err"))
        if ee is not None:
            row.update(_stats(ee[m], "est_err"))
        mx = float(np.max(np.abs(e[m]))) if (e is not None and m.any()) else None
        row["err_max_abs_rad_s"] = mx
        row["err_max_abs_dph"] = None if mx is None else rads_to_dph(mx)
        rows.append(row)
    return rows


def _f(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def fusion_summary(stats: dict | None, rec) -> dict:
    """The fused estimator's counts (its ``stats()``) and, with the truth, its error ``w_est - w`` beside the
    gyro's (from sample 1)."""
    out = dict(stats or {})
    for name, col in (("est", "w_est"), ("gyro", "gyro_w")):
        rms = None
        if rec.has("w") and rec.has(col):
            e = (rec[col] - rec["w"])[1:]
            rms = float(np.sqrt(np.mean(e * e))) if e.size else None
        out[f"{name}_err_rms_rad_s"] = rms
        out[f"{name}_err_rms_dph"] = None if rms is None else rads_to_dph(rms)
    return out


def summarise(rec, cfg, *, run_dir=None, fusion_stats: dict | None = None) -> tuple[dict, list[dict]]:
    """The run's summary (summary.json, without ``files``/``total_wall_s``) and its segment windows.

    Adds the ``segment`` column (index of each sample's window) to ``rec``.
    """
    m = rec.meta
    windows = segment_windows(cfg, m["duration_s"])
    starts = np.array([w["t_start"] for w in windows])
    rec.signals["segment"] = (np.searchsorted(starts, rec.t, side="right") - 1).astype(float)
    rec.units.setdefault("segment", "1")
    seg_rows = segment_stats(rec.t, rec["w"] if rec.has("w") else None, rec["w_ref"], rec["gyro_w"], windows,
                             w_est=rec["w_est"] if rec.has("w_est") else None)
    summary = {
        "name": cfg.run["name"], "config": cfg.origin, "run_dir": None if run_dir is None else str(run_dir),
        "source": m.get("source"), "fmu": m.get("fmu"), "solver": m.get("solver"), "rate_hz": m["rate_hz"],
        "duration_s": m["duration_s"], "n_steps": m["n_steps"], "loop_wall_s": m["wall_s"],
        "steps_per_s": m["steps_per_s"], "real_time_factor": m["real_time_factor"],
        "sensors": cfg.sensors["enabled"], "sensor_seed": cfg.sensors["seed"] if cfg.sensors["enabled"] else None,
        "truth": rec.has("w"), "segments": seg_rows, "parameters": m.get("parameters", {}),
        "plant_parameters": m.get("plant_parameters", {}), "final_state": rec.final_state,
        "units": {k: rec.unit(k) for k in rec.columns},
    }
    if rec.has("w_est"):
        summary["fusion"] = fusion_summary(fusion_stats, rec)
    return summary, windows


def format_summary(summary: dict) -> str:
    """The short text summary printed by ``ratetable demo`` / ``ratetable run``."""
    how = f"solver {summary['solver']}" if summary.get("solver") else f"source {summary.get('source')}"
    lines = [f"run {summary['name']}: {summary['duration_s']:g} s at {summary['rate_hz']:g} Hz, "
             f"{how}, sensors {'on' if summary['sensors'] else 'off'}"]
    est = any("est_err_mean_dph" in s for s in summary["segments"])
    beside = "gyro_w - w_ref and the fused w_est - w_ref beside" if est else "gyro_w - w_ref beside"
    if summary.get("truth", True):
        lines.append(f"rate error w - w_ref over each segment's settled part (true rate; {beside}):")
    else:
        lines.append(f"rate error over each segment's settled part (no true rate from this table: "
                     f"'-'; {beside}):")
    lines.append(f"  {'segment':<14} {'rate':>9} {'settled':>13} {'mean':>10} {'std':>9} {'max|e|':>9}"
                 f" {'gyro mean':>10} {'gyro std':>9}" + (f" {'est mean':>10} {'est std':>9}" if est else ""))
    lines.append(f"  {'':<14} {'deg/s':>9} {'s':>13} {'deg/h':>10} {'deg/h':>9} {'deg/h':>9}"
                 f" {'deg/h':>10} {'deg/h':>9}" + (f" {'deg/h':>10} {'deg/h':>9}" if est else ""))
    for s in summary["segments"]:
        win = f"{s['settled_from']:.1f}-{s['t_end']:.1f}"
        line = (f"  {s['label'][:14]:<14} {_f(s['rate_dps'], '9.4g')} {win:>13} "
                f"{_f(s['err_mean_dph'], '10.4f')} {_f(s['err_std_dph'], '9.4f')} "
                f"{_f(s['err_max_abs_dph'], '9.3f')} {_f(s['gyro_err_mean_dph'], '10.4f')} "
                f"{_f(s['gyro_err_std_dph'], '9.4f')}")
        if est:
            line += f" {_f(s.get('est_err_mean_dph'), '10.4f')} {_f(s.get('est_err_std_dph'), '9.4f')}"
        lines.append(line)
    lines.append(f"loop: {summary['n_steps']} steps in {summary['loop_wall_s']:.2f} s = "
                 f"{summary['steps_per_s']:,.0f} steps/s, {summary['real_time_factor']:.1f}x real time; "
                 f"total {summary['total_wall_s']:.2f} s (FMU, plots, files)")
    lines.append(f"run folder: {summary['run_dir']}")
    return "\n".join(lines)
