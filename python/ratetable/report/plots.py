"""PNG plots of a closed-loop recording (matplotlib, Agg backend: no display needed).

Three figures, rates in deg/s and errors in deg/h (converted by
:mod:`ratetable.units` here, at the edge):

* ``rate.png`` — reference, true rate (simulations only), fused estimate
  (when the run had one) and gyro reading;
* ``rate_error.png`` — ``w - w_ref`` (simulations only) and ``gyro_w - w_ref``; the vertical
  range is set from the settled parts of the segments, so start-up
  transients do not flatten the steady-state error to a line;
* ``electrical.png`` — command voltage and motor current.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ratetable._plotting import pyplot, save_figure
from ratetable.units import rads_to_dph, rads_to_dps

__all__ = ["plot_run", "load_for_plots", "PLOTS", "MAX_POINTS"]

#: Points per curve at most; a longer run is plotted as means over consecutive samples.
MAX_POINTS = 200_000
#: Columns the plots use.
PLOT_COLUMNS = ("t", "w_ref", "w", "gyro_w", "w_est", "v_cmd", "i_motor")

#: File names written by :func:`plot_run`.
PLOTS = ("rate.png", "rate_error.png", "electrical.png")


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


def plot_run(rec, windows: Sequence[dict], folder: str | Path, title: str = "") -> list[Path]:
    """Write :data:`PLOTS` into ``folder``; returns their paths."""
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
    _marks(ax, windows)
    ax.set(xlabel="t [s]", ylabel="rate [deg/s]", title=f"{title}: rate".strip(": "))
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, folder / PLOTS[0]))

    eg = rads_to_dph(rec["gyro_w"] - rec["w_ref"])
    e = rads_to_dph(rec["w"] - rec["w_ref"]) if truth else None
    settled = np.zeros(t.shape, bool)
    for w in windows:
        settled |= (t >= w["t_start"] + w["settle"]) & (t < w["t_end"])
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.plot(t, eg, lw=0.4, color="tab:orange", alpha=0.5, label="gyro_w - w_ref")
    if truth:
        ax.plot(t, e, lw=0.8, color="tab:blue", label="w - w_ref (true)")
    if settled.any():
        lo, hi = np.percentile(np.r_[e[settled] if truth else [], eg[settled]], [0.5, 99.5])
        pad = 0.5 * (hi - lo) + 1e-12
        ax.set_ylim(lo - pad, hi + pad)
    for w in windows:
        ax.axvspan(w["t_start"], w["t_start"] + w["settle"], color="0.9", zorder=0)
    ax.set(xlabel="t [s]", ylabel="rate error [deg/h]",
           title=f"{title}: rate error (grey: transients left out of the statistics)".strip(": "))
    ax.legend(loc="best")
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
    return paths
