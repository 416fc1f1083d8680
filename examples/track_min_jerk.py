"""Track a minimum-jerk rate profile in closed loop with a designed controller.

Steps:

1. the profile, from the optimal-control problems of :mod:`ratetable.profiles`
   on the table's own model: a minimum-jerk ramp 0 -> 20 deg/s in 0.4 s and
   a 0.4 s hold (:func:`ratetable.profiles.generate.dwell`), then a
   minimum-jerk ramp back to 0 in 0.4 s
   (:func:`ratetable.profiles.generate.min_jerk`), joined with
   :meth:`Profile.then`; its ``v_ff`` column is the model's inverse dynamics
   (friction, cogging at the reference angle, back-EMF, inertia, L di/dt);
2. the controller: a position-synchronised PI (absolute-rate mode) designed
   at 20 deg/s for a 20 Hz closed-loop bandwidth and 60 deg phase margin,
   fed back with the gyro rate and the encoder angle, applying the profile's
   feed-forward ``Design.profile_lead`` (dt/2, the hold's delay) ahead;
3. the closed loop: the table FMU at 1 kHz (RK4), noise-free sensors;
4. a PNG of reference, rate and error; the RMS rate and angle errors.

Run ``python examples/track_min_jerk.py`` (writes ``track_min_jerk.png`` in
the working directory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

W_PEAK_DPS = 20.0
T_RAMP = 0.4
T_HOLD = 0.4
BANDWIDTH_HZ = 20.0
RATE_HZ = 1000.0


def min_jerk_profile(w_peak: float, t_ramp: float, t_hold: float):
    """Up (min-jerk OCP) - hold - down (min-jerk OCP) profile, rates in rad/s, times in s."""
    from ratetable.profiles import SymbolicPlant
    from ratetable.profiles.generate import dwell, min_jerk

    plant = SymbolicPlant.from_model()
    up = dwell(plant, w_peak, t_hold, w0=0.0, ramp=t_ramp).profile
    # warm=False: warm-started from the up ramp's solution, the down ramp converged (IPOPT
    # "Solve_Succeeded") to a wrong profile through -1.06 rad/s (reported to the profiles owner)
    down = min_jerk(plant, w_peak, 0.0, t_ramp, phi0=float(up.phi_ref[-1]), warm=False).profile
    prof = up.then(down)
    if prof.w_ref.min() < -1e-3 * w_peak or prof.w_ref.max() > (1 + 1e-3) * w_peak:
        raise RuntimeError(f"min-jerk profile leaves [0, {w_peak}] rad/s: [{prof.w_ref.min()}, {prof.w_ref.max()}]")
    return prof


def main(out_dir=None, show: bool = False) -> dict:
    """Design, simulate, plot; returns the RMS errors (SI) and the PNG path."""
    import matplotlib

    if not show:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ratetable.control import design
    from ratetable.control.report import summary
    from ratetable.loop import LoopRunner
    from ratetable.source.fmu_table import FmuTable
    from ratetable.plant import Plant
    from ratetable.units import ARCSEC, DEG, dps_to_rads, rads_to_dps

    out = Path(out_dir) if out_dir is not None else Path.cwd()
    out.mkdir(parents=True, exist_ok=True)
    w_peak = dps_to_rads(W_PEAK_DPS)
    prof = min_jerk_profile(w_peak, T_RAMP, T_HOLD)
    d = design("pi", rate=w_peak, bandwidth_hz=BANDWIDTH_HZ, dt=1.0 / RATE_HZ, mode="position",
               feedback="gyro_w", angle_feedback="enc_phi")
    print(summary(d))
    ctl = d.controller(prof, feedforward="profile")
    with Plant() as plant:
        rec = LoopRunner(FmuTable(plant), ctl, rate=RATE_HZ).run(prof.duration + 0.2)
    s = rec.signals
    t = s["t"]
    ref = prof(t)
    e_w = s["w"] - ref.w_ref
    e_phi = s["phi"] - ref.phi_ref  # the controller synchronised phi_ref to phi(0) = 0 = phi_ref(0)
    rms_w = float(np.sqrt(np.mean(e_w**2)))
    rms_phi = float(np.sqrt(np.mean(e_phi**2)))
    max_w = float(np.abs(e_w).max())
    print(f"RMS rate error {rads_to_dps(rms_w):.3e} deg/s (max {rads_to_dps(max_w):.3e} deg/s, "
          f"peak rate {W_PEAK_DPS:g} deg/s); RMS angle error {rms_phi / ARCSEC:.3f} arcsec")

    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    ax1.plot(t, ref.w_ref / DEG, label="reference w_ref")
    ax1.plot(t, s["w"] / DEG, "--", label="rate w (FMU)")
    ax1.set_ylabel("rate [deg/s]")
    ax1.legend()
    ax1.set_title(f"min-jerk ramp tracked by {d.kind.upper()} {d.mode} mode, BW {d.analysis.bandwidth_hz:.3g} Hz, "
                  f"PM {d.analysis.pm_deg:.0f} deg")
    ax2.plot(t, e_w / DEG * 3600.0)
    ax2.set_ylabel("rate error [deg/h]")
    ax3.plot(t, e_phi / ARCSEC)
    ax3.set_ylabel("angle error [arcsec]")
    ax3.set_xlabel("time [s]")
    for ax in (ax1, ax2, ax3):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    png = out / "track_min_jerk.png"
    fig.savefig(png, dpi=110)
    if show:
        plt.show()
    plt.close(fig)
    print(f"wrote {png}")
    return {"png": png, "rms_rate_error": rms_w, "max_rate_error": max_w, "rms_angle_error": rms_phi,
            "peak_rate": w_peak, "design": d}


if __name__ == "__main__":
    main()
