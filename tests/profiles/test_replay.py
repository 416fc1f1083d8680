"""Limits hold along the motion, not only at the nodes: dense FMU replays through zero rate.

Reference: the compiled FMU driven by the profile's ``v_ff`` as the format defines it (linear
between nodes), integrated interval by interval by Radau at rtol 1e-10, sampled densely; the jerk
is the derivative of the FMU's output ``a`` along the FMU's derivatives (conftest.dense_replay).
Every case ramps through zero rate, where the friction flips (``tanh(w/w_eps)``, ``w_eps`` =
1e-3 rad/s: about 0.05-0.2 ms at these accelerations, less than the OCP's node spacing; the
profiles get nodes microseconds apart there, ratetable.profiles.flip).

Tolerances (issue 13): current and acceleration within 0.1 % of their limits, jerk within 5 %,
the CSV's own finite-difference jerk within 1 %, ``phi_ref`` equal to the integral of ``w_ref``
within 0.01 arcsec.
"""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.profiles import Limits, dwell, min_jerk, min_time, sine
from ratetable.profiles.inverse import steady_state
from ratetable.units import ARCSEC, DEG

#: The benchmark's limits: 0.9 V_max, 0.9 I_max, 1200 deg/s^2, 20000 deg/s^3.
A_MAX, J_MAX = 1200 * DEG, 20000 * DEG
W = 2.0  # rad/s, 115 deg/s

CASES = {
    "min-time-up": lambda p, lim: min_time(p, -W, W, lim, warm=False),
    "min-time-down": lambda p, lim: min_time(p, W, -W, lim, warm=False),
    "min-jerk-up": lambda p, lim: min_jerk(p, -W, W, 0.4, lim, warm=False),
    "min-jerk-down": lambda p, lim: min_jerk(p, W, -W, 0.4, lim, warm=False),
    # short holds and one sine cycle: the crossings are what is tested, and each node costs a Radau solve
    "dwell-up": lambda p, lim: dwell(p, 1.0, 0.05, lim, w0=-1.0, warm=False),
    "dwell-down": lambda p, lim: dwell(p, -1.0, 0.05, lim, w0=1.0, warm=False),
    "sine": lambda p, lim: sine(p, 1.0, 2.0, 1, lim, ramp=0.25, warm=False),
    # the four changes above meet every limit in closed form (the S-curve, the quintic: profiles/closed_form.py);
    # the OCP's own solutions of two of them, through zero rate too
    "min-time-up-ocp": lambda p, lim: min_time(p, -W, W, lim, warm=False, method="ocp"),
    "min-jerk-down-ocp": lambda p, lim: min_jerk(p, W, -W, 0.4, lim, warm=False, method="ocp"),
}


def phi_integral_error(prof, per_interval=8):
    """Largest ``|phi_ref(t) - phi_ref(t_0) - int_{t_0}^t w_ref|`` over dense times [rad].

    The integral of the interpolated ``w_ref`` (a cubic per interval) by 3-point Gauss-Legendre
    on each piece between sample points: exact for the format's interpolant.
    """
    g, wg = np.polynomial.legendre.leggauss(3)
    err = 0.0
    acc = float(prof.phi_ref[0])
    for k in range(len(prof) - 1):
        tt = np.linspace(prof.t[k], prof.t[k + 1], per_interval + 1)
        for a, b in zip(tt[:-1], tt[1:]):
            tg = 0.5 * (a + b) + 0.5 * (b - a) * g
            acc += 0.5 * (b - a) * float(np.dot(wg, prof.w(tg)))
            err = max(err, abs(float(prof(b).phi_ref) - acc))
    return err


def csv_jerk(prof):
    """The CSV's finite-difference jerks: ``diff(a_ref)/diff(t)`` and the second divided difference of ``w_ref``."""
    t, w, a = prof.t, prof.w_ref, prof.a_ref
    h = np.diff(t)
    mean_a = np.diff(w) / h
    return np.diff(a) / h, 2 * np.diff(mean_a) / (h[1:] + h[:-1])


@pytest.fixture(scope="module")
def limits(plant):
    return Limits.from_plant(plant, a_max=A_MAX, j_max=J_MAX)


@pytest.fixture(scope="module")
def replays(plant, limits, dense_replay):
    cache = {}

    def get(name):
        if name not in cache:
            res = CASES[name](plant, limits)
            prof = res.profile
            w0 = float(prof.w_ref[0])
            x0 = [float(prof.phi_ref[0]), w0, float(steady_state(plant, w0, float(prof.phi_ref[0])).i[0])]
            cache[name] = (res, dense_replay(prof, x0))
        return cache[name]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_limits_hold_along_the_replayed_motion(replays, limits, name):
    res, rp = replays(name)
    prof = res.profile
    assert prof.w_ref.min() < 0 < prof.w_ref.max() and np.any(np.diff(np.sign(rp.x[1])) != 0)
    peak_i = np.max(np.abs(rp.x[2])) / limits.i_max
    peak_a = np.max(np.abs(rp.a)) / limits.a_max
    peak_j = np.max(np.abs(rp.j)) / limits.j_max
    j_lin, j_herm = csv_jerk(prof)
    peak_fd = max(np.max(np.abs(j_lin)), np.max(np.abs(j_herm))) / limits.j_max
    e_phi = phi_integral_error(prof) / ARCSEC
    report = (f"{name}: current {peak_i:.5f}, acceleration {peak_a:.5f}, jerk {peak_j:.4f}, "
              f"CSV jerk {peak_fd:.4f} of their limits; phi_ref - int w_ref {e_phi:.3g} arcsec")
    print(report)
    assert peak_i <= 1.001, report
    assert peak_a <= 1.001, report
    assert peak_j <= 1.05, report
    assert peak_fd <= 1.01, report
    assert e_phi <= 0.01, report


@pytest.mark.slow
@pytest.mark.parametrize("name", ["min-jerk-up", "min-jerk-down"])
def test_min_jerk_joins_with_zero_jerk_along_the_motion(replays, name):
    """The ends' jerk 0 holds over the first and last interval, not only at the end nodes."""
    res, rp = replays(name)
    t = rp.t
    T = res.profile.duration
    peak = np.max(np.abs(rp.j))
    # the quintic's jerk is 60 s dw/T^2 near s = 0 against a peak of 5.77 dw/T^2: 0.026 of it at s = 1/400
    ends = (t <= t[0] + T / 400) | (t >= t[-1] - T / 400)
    assert np.max(np.abs(rp.j[ends])) < 0.05 * peak, np.max(np.abs(rp.j[ends])) / peak
