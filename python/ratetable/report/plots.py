"""PNG plots of a closed-loop recording (matplotlib, Agg backend: no display needed).

Three figures, rates in deg/s and errors in deg/h (converted by
:mod:`ratetable.units` here, at the edge):

* ``rate.png`` — reference, true rate (simulations only), fused estimate
  (when the run had one) and gyro reading;
* ``rate_error.png`` — ``w - w_ref`` (simulations only) and ``gyro_w - w_ref``; the vertical
  range is set from the settled parts of the segments, so start-up
  transients do not flatten the steady-state error to a line;
* ``electrical.png`` — command voltage and motor current;
* ``allan.png`` — Allan deviation (:mod:`ratetable.stats.allan`) of the
  rate errors over the longest settled segment.

``rate.png`` has a symmetric log axis (a 0.01 deg/s hold is visible beside
1 deg/s); ``rate_error.png`` adds, per segment, the moving mean over the
time the table takes to turn :data:`AVERAGING_ANGLE_DEG` (at most a fifth of
the segment), and says how many samples lie beyond its axis.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ratetable._plotting import pyplot, save_figure
from ratetable.units import rads_to_dph, rads_to_dps

__all__ = ["plot_run", "load_for_plots", "PLOTS", "MAX_POINTS"]

#: Points per curve at most; a longer run is plotted as means over consecutive samples.
MAX_POINTS = 20_000
#: Columns the plots use.
PLOT_COLUMNS = ("t", "w_ref", "w", "gyro_w", "w_est", "v_cmd", "i_motor")

#: File names written by :func:`plot_run`.
PLOTS = ("rate.png", "rate_error.png", "electrical.png", "allan.png")
#: Averaging angle of the moving mean in rate_error.png [deg].
AVERAGING_ANGLE_DEG = 0.01


def _marks(ax, windows: Sequence[dict]) -> None:
    for w in windows[1:]:
        ax.axvline(w["t_start"], color="0.8", lw=0.8, zorder=0)


def load_for_plots(folder, max_points: int = MAX_POINTS):
    """The columns the plots need from a run folder, chunk by chunk, as a Recording of at most
    ``max_points`` rows: every sample when the run is short enough, else means over ``s`` consecutive
    samples (``rec.meta["plot_decimation"] = s``).  Memory is bounded whatever the run's length."""
    from ratetable.loop.recorder import Recording

    cols = [c for c in PLOT_COLUMNS if c in folder.columns]
    n = int(folder.status.get("rows") or folder.rows)
    step = max(1, -(-n // max_points))
    parts: dict[str, list[np.ndarray]] = {c: [] for c in cols}
    carry: dict[str, np.ndarray] = {c: np.empty(0) for c in cols}
    for b in folder.batches():
        for c in cols:
            x = np.concatenate([carry[c], b[c]]) if carry[c].size else b[c]
            whole = (x.size // step) * step
            if whole:
                parts[c].append(x[:whole].reshape(-1, step).mean(axis=1) if step > 1 else x[:whole].copy())
            carry[c] = x[whole:]
    sig = {c: (np.concatenate(v) if v else np.empty(0)) for c, v in parts.items()}
    return Recording(sig, {}, {"plot_decimation": step}, units=folder.units)


def _moving_mean(t: np.ndarray, x: np.ndarray, windows: Sequence[dict], angle: float) -> tuple[np.ndarray, list]:
    """Per settled segment, the centred moving mean of ``x`` over the time the reference takes to turn
    ``angle`` [rad] (at most a fifth of the segment, at least one sample); NaN elsewhere."""
    out = np.full(x.shape, np.nan)
    spans = []
    for w in windows:
        m = np.flatnonzero((t >= w["t_start"] + w["settle"]) & (t < w["t_end"]))
        if m.size < 5:
            continue
        dt = (t[m[-1]] - t[m[0]]) / (m.size - 1) if m.size > 1 else 1.0
        rate = abs(w["rate_dps"]) * np.pi / 180 if w.get("rate_dps") else 0.0
        span = angle / rate if rate > 0 else np.inf
        k = int(np.clip(round(min(span, (t[m[-1]] - t[m[0]]) / 5) / dt), 1, m.size))
        c = np.concatenate([[0.0], np.cumsum(x[m])])
        mean = (c[k:] - c[:-k]) / k
        out[m[(k - 1) // 2:(k - 1) // 2 + mean.size]] = mean
        spans.append((w["label"], k * dt))
    return out, spans


def plot_run(rec, windows: Sequence[dict], folder: str | Path, title: str = "") -> list[Path]:
    """Write :data:`PLOTS` into ``folder``; returns their paths."""
    from ratetable.stats.allan import allan_deviation
    from ratetable.units import DEG

    plt = pyplot()
    folder = Path(folder)
    t = rec["t"]
    paths = []
    dec = int(rec.meta.get("plot_decimation", 1))
    if dec > 1:  # a long run: the curves are means over dec consecutive samples, said in every title
        title = f"{title} (means over {dec} samples)".strip()

    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(t, rads_to_dps(rec["gyro_w"]), lw=0.5, color="tab:orange", alpha=0.7, label="gyro_w (measured)")
    truth = rec.has("w")  # a simulated table's true rate; a real table has none
    if truth:
        ax.plot(t, rads_to_dps(rec["w"]), lw=1.0, color="tab:blue", label="w (true)")
    if rec.has("w_est"):
        ax.plot(t, rads_to_dps(rec["w_est"]), lw=0.6, color="tab:purple", alpha=0.8, label="w_est (fused)")
    ax.plot(t, rads_to_dps(rec["w_ref"]), lw=1.0, ls="--", color="k", label="w_ref (reference)")
    # symmetric log axis: a 0.01 deg/s hold is a decade below 0.1 deg/s, not a line on the zero
    ref = np.abs(rads_to_dps(rec["w_ref"]))
    small = ref[ref > 0].min() if np.any(ref > 0) else 1.0
    ax.set_yscale("symlog", linthresh=float(small) / 10)
    _marks(ax, windows)
    ax.set(xlabel="t [s]", ylabel="rate [deg/s] (symmetric log; linear below "
           f"{small / 10:g})", title=f"{title}: rate".strip(": "))
    ax.legend(loc="best")
    ax.grid(alpha=0.3, which="both")
    paths.append(save_figure(fig, folder / PLOTS[0]))

    eg = rads_to_dph(rec["gyro_w"] - rec["w_ref"])
    e = rads_to_dph(rec["w"] - rec["w_ref"]) if truth else None
    main_err = e if truth else eg
    settled = np.zeros(t.shape, bool)
    for w in windows:
        settled |= (t >= w["t_start"] + w["settle"]) & (t < w["t_end"])
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(t, eg, lw=0.4, color="tab:orange", alpha=0.5, label="gyro_w - w_ref")
    if truth:
        ax.plot(t, e, lw=0.6, color="tab:blue", alpha=0.8, label="w - w_ref (true)")
    mm, spans = _moving_mean(t, main_err, windows, AVERAGING_ANGLE_DEG * DEG)
    if np.isfinite(mm).any():
        ax.plot(t, mm, lw=1.6, color="k", label=f"{'w' if truth else 'gyro_w'} - w_ref, moving mean over "
                f"{AVERAGING_ANGLE_DEG:g} deg (at most 1/5 of a segment)")
    note = ""
    if settled.any():
        lo, hi = np.percentile(np.r_[e[settled] if truth else [], eg[settled]], [0.5, 99.5])
        pad = 0.5 * (hi - lo) + 1e-12
        ax.set_ylim(lo - pad, hi + pad)
        shown = np.r_[eg, e if truth else []]
        out = np.mean((shown < lo - pad) | (shown > hi + pad))
        if out > 0:
            note = f"; {100 * out:.2g} % of samples beyond the axis (range from the settled parts)"
    for w in windows:
        ax.axvspan(w["t_start"], w["t_start"] + w["settle"], color="0.9", zorder=0)
    ax.set(xlabel="t [s]", ylabel="rate error [deg/h]",
           title=f"{title}: rate error (grey: transients left out){note}".strip(": "))
    ax.title.set_fontsize(9)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, folder / PLOTS[1]))

    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 5.5))
    a1.plot(t, rec["v_cmd"], lw=0.6, color="tab:green")
    a1.set(ylabel="v_cmd [V]", title=f"{title}: amplifier command and motor current".strip(": "))
    a2.plot(t, rec["i_motor"], lw=0.6, color="tab:red")
    a2.set(xlabel="t [s]", ylabel="i_motor [A]")
    for a in (a1, a2):
        _marks(a, windows)
        a.grid(alpha=0.3)
    paths.append(save_figure(fig, folder / PLOTS[2]))

    # Allan deviation of the rate error over the longest settled segment
    best = max(windows, key=lambda w: w["t_end"] - w["t_start"] - w["settle"])
    m = (t >= best["t_start"] + best["settle"]) & (t < best["t_end"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if m.sum() >= 8:
        tau0 = float(np.median(np.diff(t[m])))
        curves = [("gyro_w - w_ref", eg, "tab:orange")] + ([("w - w_ref (true)", e, "tab:blue")] if truth else [])
        if rec.has("w_est"):
            curves.append(("w_est - w_ref", rads_to_dph(rec["w_est"] - rec["w_ref"]), "tab:purple"))
        for label, x, color in curves:
            a = allan_deviation(x[m], tau0)
            ax.loglog(a.tau, a.adev, "o-", ms=3, color=color, label=label)
        ax.legend(loc="best")
    ax.set(xlabel="averaging time tau [s]", ylabel="Allan deviation [deg/h]",
           title=f"{title}: Allan deviation, segment {best['label']!r}".strip(": "))
    ax.grid(alpha=0.3, which="both")
    paths.append(save_figure(fig, folder / PLOTS[3]))
    return paths
