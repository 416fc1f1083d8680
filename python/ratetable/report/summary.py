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

__all__ = ["segment_windows", "segment_stats", "SegmentAccumulator", "format_summary", "summarise"]


def segment_windows(cfg, duration: float) -> list[dict]:
    """``[{label, kind, rate_dps, t_start, t_end, settle}]`` of the run's segments."""
    if cfg.profile is not None:
        return [{"label": "profile", "kind": "profile", "rate_dps": None, "t_start": 0.0, "t_end": duration,
                 "settle": cfg.reference["settle"]}]
    out, t = [], 0.0
    for i, s in enumerate(cfg.segments):
        t1 = t + s["duration"]
        out.append({"label": s["label"] or f"{i}:{s['kind']}", "kind": s["kind"], "rate_dps": s["rate_dps"],
                    "t_start": t, "t_end": t1, "settle": s["settle"]})
        t = t1
    out[-1]["t_end"] = max(out[-1]["t_end"], duration)
    return out


#: Share of a settled part with the command at its clamp above which the summary flags the reference as
#: one the table cannot follow.
SATURATED = 0.5


class _Acc:
    """Count, mean, sum of squared deviations and max |x| of a stream of batches (Chan's merge)."""

    __slots__ = ("n", "mean", "m2", "max_abs")

    def __init__(self) -> None:
        self.n, self.mean, self.m2, self.max_abs = 0, 0.0, 0.0, 0.0

    def add(self, x: np.ndarray) -> None:
        nb = x.size
        if nb == 0:
            return
        mb = float(np.mean(x))
        m2b = float(np.sum((x - mb) ** 2))
        n = self.n + nb
        d = mb - self.mean
        # mean = mean_a + d n_b / n;  M2 = M2_a + M2_b + d^2 n_a n_b / n
        self.mean += d * nb / n
        self.m2 += m2b + d * d * self.n * nb / n
        self.n = n
        self.max_abs = max(self.max_abs, float(np.max(np.abs(x))))

    def stats(self, prefix: str) -> dict:
        if self.n == 0:
            return {f"{prefix}_mean_rad_s": None, f"{prefix}_std_rad_s": None, f"{prefix}_mean_dph": None,
                    f"{prefix}_std_dph": None}
        m = self.mean
        sd = math.sqrt(self.m2 / (self.n - 1)) if self.n > 1 else 0.0
        return {f"{prefix}_mean_rad_s": m, f"{prefix}_std_rad_s": sd,
                f"{prefix}_mean_dph": rads_to_dph(m), f"{prefix}_std_dph": rads_to_dph(sd)}


class SegmentAccumulator:
    """Per-window statistics of ``w - w_ref``, ``gyro_w - w_ref`` and ``w_est - w_ref`` over batches."""

    def __init__(self, windows: Sequence[dict], v_limit: float | None = None):
        self.windows = list(windows)
        self._acc = [{k: _Acc() for k in ("err", "gyro_err", "est_err")} for _ in self.windows]
        self._sat = [0] * len(self.windows)
        self.v_limit = v_limit
        self.truth = self.est = False

    def add(self, t, w, w_ref, gyro_w, w_est=None, v_cmd=None) -> None:
        self.truth |= w is not None
        self.est |= w_est is not None
        e = None if w is None else w - w_ref
        eg = gyro_w - w_ref
        ee = None if w_est is None else w_est - w_ref
        for iw, (win, acc) in enumerate(zip(self.windows, self._acc)):
            t0 = win["t_start"] + win["settle"]
            m = (t >= t0) & (t < win["t_end"])
            if not m.any():
                continue
            if e is not None:
                acc["err"].add(e[m])
            acc["gyro_err"].add(eg[m])
            if ee is not None:
                acc["est_err"].add(ee[m])
            if v_cmd is not None and self.v_limit is not None:
                self._sat[iw] += int(np.sum(np.abs(v_cmd[m]) >= self.v_limit * (1 - 1e-12)))

    def rows(self) -> list[dict]:
        out = []
        for win, acc in zip(self.windows, self._acc):
            row = dict(win, settled_from=win["t_start"] + win["settle"], n=acc["gyro_err"].n)
            row.update(acc["err"].stats("err"))
            row.update(acc["gyro_err"].stats("gyro_err"))
            if self.est:
                row.update(acc["est_err"].stats("est_err"))
            mx = acc["err"].max_abs if acc["err"].n else None
            row["err_max_abs_rad_s"] = mx
            row["err_max_abs_dph"] = None if mx is None else rads_to_dph(mx)
            n = acc["gyro_err"].n
            frac = self._sat[len(out)] / n if n and self.v_limit is not None else None
            row["command_limit_fraction"] = frac
            length = win["t_end"] - win["t_start"]
            if n == 0 and win["settle"] >= length:
                row["note"] = (f"no statistics: settle {win['settle']:g} s >= segment length {length:g} s "
                               f"(give the segment a shorter settle)")
            elif n == 0:
                row["note"] = "no statistics: the run ended before this segment settled"
            elif frac is not None and frac > SATURATED:
                row["note"] = (f"the command was at its clamp (v_limit {self.v_limit:g} V) in {100 * frac:.0f} % of "
                               f"the settled part: the table cannot follow this reference")
            out.append(row)
        return out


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
    ``w_est - w_ref`` (``est_err_*``).  Computed as :class:`SegmentAccumulator`
    does over a run folder's chunks.
    """
    acc = SegmentAccumulator(windows)
    acc.add(np.asarray(t), w, w_ref, gyro_w, w_est)
    return acc.rows()


def _f(x, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _batches(rec):
    """Batches ``{column: array}`` of a Recording (one) or a RunFolder (its chunks)."""
    if hasattr(rec, "batches"):
        yield from rec.batches()
    else:
        yield rec.signals


def summarise(rec, cfg, *, run_dir=None, fusion_stats: dict | None = None) -> tuple[dict, list[dict]]:
    """The run's summary (summary.json, without ``files``/``total_wall_s``) and its segment windows.

    ``rec`` is a :class:`~ratetable.loop.recorder.Recording` or a
    :class:`~ratetable.runfolder.RunFolder`; a folder is read chunk by
    chunk, so memory does not grow with the run.  A Recording gets the
    ``segment`` column (index of each sample's window).
    """
    if hasattr(rec, "batches"):
        st = rec.status
        m = dict(st.get("run", {}))
        final = st.get("final_state", {})
        units = rec.units
        cols = rec.columns
        m.setdefault("state", rec.state)
    else:
        m, final, units, cols = rec.meta, rec.final_state, None, rec.columns
    windows = segment_windows(cfg, m["duration_s"])
    acc = SegmentAccumulator(windows, v_limit=cfg.controller.get("v_limit"))
    sq = {"est": [0.0, 0], "gyro": [0.0, 0]}
    first = True
    truth = est = False
    i_peak = None  # largest recorded |i_motor| [A] (lost periods are NaN rows)
    for b in _batches(rec):
        t = b["t"]
        w = b.get("w")
        i_m = b.get("i_motor")
        if i_m is not None:
            i_m = np.abs(i_m[np.isfinite(i_m)])
            if i_m.size:
                i_peak = max(i_peak or 0.0, float(i_m.max()))
        truth |= w is not None
        est |= "w_est" in b
        acc.add(t, w, b["w_ref"], b["gyro_w"], b.get("w_est"), b.get("v_cmd"))
        if w is not None:
            for name, col in (("est", "w_est"), ("gyro", "gyro_w")):
                if col in b:
                    e = (b[col] - w)[1:] if first else b[col] - w  # from sample 1
                    sq[name][0] += float(np.dot(e, e))
                    sq[name][1] += e.size
        first = False
    if not hasattr(rec, "batches"):
        starts = np.array([w["t_start"] for w in windows])
        rec.signals["segment"] = (np.searchsorted(starts, rec.t, side="right") - 1).astype(float)
        rec.units.setdefault("segment", "1")
        units = {k: rec.unit(k) for k in rec.columns}
    summary = {
        "name": cfg.run["name"], "config": cfg.origin, "run_dir": None if run_dir is None else str(run_dir),
        "state": m.get("state", "complete"), "source": m.get("source"), "fmu": m.get("fmu"),
        "solver": m.get("solver"), "rate_hz": m["rate_hz"], "duration_s": m["duration_s"],
        "n_steps": m["n_steps"], "planned_steps": m.get("planned_steps", m["n_steps"]),
        "loop_wall_s": m["wall_s"], "steps_per_s": m["steps_per_s"], "real_time_factor": m["real_time_factor"],
        "sensors": cfg.sensors["enabled"], "sensor_seed": cfg.sensors["seed"] if cfg.sensors["enabled"] else None,
        "truth": truth, "segments": acc.rows(), "parameters": m.get("parameters", {}),
        "plant_parameters": m.get("plant_parameters", {}), "final_state": final,
        "units": {k: units[k] for k in cols if k in units} if hasattr(rec, "batches") else units,
        "i_motor_max_abs_a": i_peak, "warnings": [],
    }
    if i_peak is not None and m.get("rk4_substeps"):
        from ratetable.preflight import rk4_limit_warning

        params = {**m.get("plant_parameters", {}), **m.get("parameters", {})}  # the FMU's, then the run's
        warn = rk4_limit_warning(cfg, params, i_peak, 1.0 / m["rate_hz"] / m["rk4_substeps"])
        if warn:
            summary["warnings"].append(warn)
    if est:
        out = dict(fusion_stats or {})
        for name, (ss, nn) in sq.items():
            rms = math.sqrt(ss / nn) if truth and nn else None
            out[f"{name}_err_rms_rad_s"] = rms
            out[f"{name}_err_rms_dph"] = None if rms is None else rads_to_dph(rms)
        summary["fusion"] = out
    return summary, windows


def format_summary(summary: dict) -> str:
    """The short text summary printed by ``ratetable demo`` / ``ratetable run``."""
    how = f"solver {summary['solver']}" if summary.get("solver") else f"source {summary.get('source')}"
    lines = [f"run {summary['name']}: {summary['duration_s']:g} s at {summary['rate_hz']:g} Hz, "
             f"{how}, sensors {'on' if summary['sensors'] else 'off'}"]
    state = summary.get("state", "complete")
    if state != "complete":
        lines.append(f"{state.upper()}: {summary['n_steps']} of {summary.get('planned_steps')} periods run; "
                     f"the statistics below cover the part run")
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
    for s in summary["segments"]:
        if s.get("note"):
            lines.append(f"  note: segment {s['label']!r}: {s['note']}")
    for w in summary.get("warnings", ()):
        lines.append(f"warning: {w}")
    lines.append(f"loop: {summary['n_steps']} steps in {summary['loop_wall_s']:.2f} s = "
                 f"{summary['steps_per_s']:,.0f} steps/s, {summary['real_time_factor']:.1f}x real time; "
                 f"total {summary['total_wall_s']:.2f} s (FMU, plots, files)")
    lines.append(f"run folder: {summary['run_dir']}")
    return "\n".join(lines)
