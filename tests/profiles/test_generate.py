"""Generated profiles: limits at every node and on an FMU replay, time bounds by hand, errors.

References that do not come from the code under test:

* the FMU replay (compiled C model, scipy Radau at rtol 1e-10) of the
  profile's own ``v_ff``;
* the integrator error of the OCP, estimated by step halving (Richardson,
  ROS2 is order 2): the replay may differ from the profile by at most a few
  times that estimate;
* hand formulas from fmu/readme.md for the time lower bound (current-limited
  acceleration) and for the feasibility of a hand S-curve (upper bound).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.profiles import InfeasibleProfileError, Limits, dwell, min_jerk, min_time, sine
from ratetable.profiles.inverse import inverse_dynamics, steady_state
from ratetable.profiles.kinematics import scurve
from ratetable.profiles.ocp import _interval_function

from _support.hand_inverse import hand_inverse

LIM_RTOL = 1e-6


# --- hand physics (fmu/readme.md), for the bounds ------------------------------------------------------
def hand_accel_bound(P, i_max):
    """|a| <= (kt i_max + sum |T_cog|) / J while speeding up (friction opposes the motion)."""
    return (P["kt"] * i_max + sum(abs(P[f"T_cog[{k}]"]) for k in (1, 2, 3))) / P["J"]


def assert_feasible_by_hand(P, lim: Limits, tr):
    i, v = hand_inverse(P, tr.phi, tr.w, tr.a, tr.j)
    assert np.all(np.isfinite(v)), "hand S-curve needs more than the amplifier's voltage asymptote"
    assert np.max(np.abs(i)) <= lim.i_max and np.max(np.abs(v)) <= lim.v_max
    assert np.max(np.abs(tr.a)) <= lim.a_max * (1 + 1e-12) and np.max(np.abs(tr.j)) <= lim.j_max * (1 + 1e-12)


# --- checks shared by the OCP profiles -------------------------------------------------------------------
def assert_nodes_within_limits(res):
    lim = res.limits
    ocp = res.ocp[-1]
    for name, val in (("voltage", ocp.v), ("current", np.r_[ocp.x[2], ocp.sub[0]]),
                      ("acceleration", np.r_[ocp.a, ocp.sub[1]]), ("jerk", np.r_[ocp.j, ocp.sub[2]]),
                      ("rate", ocp.x[1])):
        assert np.max(np.abs(val)) <= lim.value(name) * (1 + LIM_RTOL), name


def integrator_error(plant, res):
    """Richardson estimate of the OCP's global state error at the nodes: (4/3) |x_h - x_{h/2}|."""
    ocp = res.ocp[-1]
    N = ocp.x.shape[1] - 1
    h = np.diff(ocp.t)
    out = []
    for n_sub in (ocp.n_sub, 2 * ocp.n_sub):
        F = _interval_function(plant, n_sub)
        x = ocp.x[:, 0].copy()
        xs = [x]
        for k in range(N):
            x = np.asarray(F(x, ocp.v[k], ocp.v[k + 1], h[k])[0]).ravel()
            xs.append(x)
        out.append(np.array(xs).T)
    return 4.0 / 3.0 * np.abs(out[0] - out[1]), out[0]


def check_replay(plant, replay, res, x0):
    """The FMU driven by v_ff follows the profile within the OCP integrator's accuracy; limits hold there too."""
    ocp = res.ocp[-1]
    # the OCP ran on ocp.plant (near zero rate a copy with smoothed friction, profiles/flip.py); its
    # motion is the one the real table is to fly, and the real current is what gives its acceleration
    err, x_h = integrator_error(ocp.plant, res)
    # the profile's nodes are the integrator's trajectory (continuity constraints, IPOPT tolerance)
    scale = np.max(np.abs(ocp.x), axis=1, keepdims=True)
    assert np.all(np.abs(ocp.x - x_h) <= 1e-6 * scale + 1e-9), np.max(np.abs(ocp.x - x_h), axis=1)
    h = ocp.T / (ocp.t.size - 1)
    rp = replay(res.profile, x0, t_eval=ocp.t, max_step=h)
    x_real = ocp.x.copy()
    x_real[2] = inverse_dynamics(plant, ocp.x[0], ocp.x[1], ocp.a, 0.0).i
    # global errors accumulate and change sign: compare with the running maximum of the estimate
    tol = 3 * np.maximum.accumulate(err, axis=1) + 1e-6 * scale
    dev = np.abs(rp.x - x_real)
    assert np.all(dev <= tol), (np.max(dev, axis=1), np.max(err, axis=1))
    lim = res.limits
    e_i = np.max(err[2])
    assert np.max(np.abs(rp.x[2])) <= lim.i_max * (1 + LIM_RTOL) + 3 * e_i
    e_a = np.max(np.abs(np.diff(err[1]))) / h  # rate error's slope bounds a's error
    if math.isfinite(lim.a_max):
        assert np.max(np.abs(rp.a)) <= lim.a_max * (1 + LIM_RTOL) + 3 * e_a + 1e-3 * lim.a_max
    assert abs(rp.x[1, -1] - ocp.x[1, -1]) <= 3 * np.max(err[1]) + 1e-6 * scale[1, 0]
    return rp, err


@pytest.fixture(scope="module")
def P(plant):
    return plant.params()


# --- minimum time -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mt_current(plant):
    """0 -> 5 rad/s with the default limits (0.9 V_max, 0.9 I_max; no acceleration or jerk limit).

    Solved cold: the warm-start store is per process, so a warm solve here would depend on which
    tests ran before (and the warm-start test below compares against this cold solution).  The OCP
    itself: by default this request gets the bang-bang closed form (tests/profiles/test_closed_form.py).
    """
    return min_time(plant, 0.0, 5.0, warm=False, method="ocp")


def test_min_time_current_limited_between_hand_bounds(plant, P, mt_current):
    # the current limit binds: the S-curve does not reach the lower bound, so the OCP is solved
    assert mt_current.profile.meta["method"] == "OCP" and mt_current.ocp
    lim = mt_current.limits
    T = mt_current.profile.duration
    T_lb = 5.0 / hand_accel_bound(P, lim.i_max)
    # hand S-curve: 22 rad/s2, acceleration ramps of 10 ms; feasible by the readme's equations
    tr = scurve(0.0, 5.0, 22.0, 2200.0, n=2001)
    assert_feasible_by_hand(P, lim, tr)
    assert T_lb < T < tr.duration, (T_lb, T, tr.duration)
    # the library's own bracket agrees with the hand one
    lo, hi = mt_current.bounds
    assert lo <= T <= hi and lo == pytest.approx(T_lb, rel=2e-3)


def test_min_time_current_limited_meets_limits_on_nodes_and_fmu(plant, replay, mt_current):
    assert_nodes_within_limits(mt_current)
    x0 = [0.0, 0.0, float(steady_state(plant, 0.0).i[0])]
    _rp, err = check_replay(plant, replay, mt_current, x0)
    # accuracy itself: the rate is reproduced to 0.1 % of the change (a fact about the discretisation)
    assert np.max(err[1]) < 1e-3 * 5.0
    # the current limit is the binding one: used to within 0.1 %
    assert mt_current.peaks["current"] > 0.999 * mt_current.limits.i_max


def test_min_time_acceleration_and_jerk_limited_equals_scurve(plant, P, replay):
    lim = Limits.from_plant(plant, a_max=20.0, j_max=1000.0)
    # the OCP itself (by default this request gets the closed-form S-curve: tests/profiles/test_closed_form.py)
    res = min_time(plant, 0.0, 2.5, lim, method="ocp")
    assert res.profile.meta["method"] == "OCP"
    T = res.profile.duration
    # a and j bind: hand lower bound = hand S-curve time (when the S-curve is feasible) = 2.5/20 + 20/1000
    tr = scurve(0.0, 2.5, 20.0, 1000.0, n=2001)
    assert_feasible_by_hand(P, lim, tr)
    T_s = 2.5 / 20.0 + 20.0 / 1000.0
    assert tr.duration == pytest.approx(T_s, rel=1e-12)
    # equal within the discretisation (limits enforced at nodes and substeps, ROS2 of order 2)
    assert T == pytest.approx(T_s, rel=1e-3)
    assert_nodes_within_limits(res)
    x0 = [0.0, 0.0, float(steady_state(plant, 0.0).i[0])]
    check_replay(plant, replay, res, x0)


def test_min_time_warm_start_reproduces_cold_solution(plant, mt_current):
    warm = min_time(plant, 0.0, 5.0, method="ocp")
    assert warm.ocp[0].warm and warm.ocp[-1].success
    assert warm.profile.duration == pytest.approx(mt_current.profile.duration, rel=1e-6)
    assert warm.iterations <= mt_current.iterations


# --- minimum jerk ----------------------------------------------------------------------------------------
def test_min_jerk_is_the_quintic_and_replays(plant, replay):
    dw, T = 3.0, 0.25
    # the OCP itself (by default the quintic is returned in closed form: tests/profiles/test_closed_form.py)
    res = min_jerk(plant, 0.0, dw, T, method="ocp")
    assert res.profile.meta["method"] == "OCP"
    assert res.profile.duration == pytest.approx(T, rel=1e-12)
    ocp = res.ocp[-1]
    assert ocp.x[1, -1] == pytest.approx(dw, rel=1e-8) and abs(ocp.a[-1]) < 1e-6 and abs(ocp.j[-1]) < 1e-4
    # the objective int (dj/dt)^2 dt depends on the motion only (the table is flat in its angle), and with
    # w, a, j given at both ends its minimiser is the quintic smoothstep, cost 720 dw^2/T^5 (calculus of
    # variations: w^(6) = 0); no limit binds here, so the solution is the quintic within the discretisation
    snap2 = np.sum(np.diff(ocp.j) ** 2 / np.diff(ocp.t))
    assert snap2 == pytest.approx(720 * dw**2 / T**5, rel=1e-2), snap2 / (dw**2 / T**5)
    s = ocp.t / T
    np.testing.assert_allclose(ocp.x[1], dw * (10 * s**3 - 15 * s**4 + 6 * s**5), rtol=0, atol=1e-3 * dw)
    assert_nodes_within_limits(res)
    x0 = [0.0, 0.0, float(steady_state(plant, 0.0).i[0])]
    check_replay(plant, replay, res, x0)


# --- dwell and sine ---------------------------------------------------------------------------------------
def test_low_rate_dwell_carries_friction_and_cogging_feed_forward(plant, replay):
    w = 0.01  # rad/s, 0.57 deg/s: cogging period 2 pi / (32 w) = 20 s
    res = dwell(plant, w, 25.0, w0=w)
    prof = res.profile
    assert not res.ocp and prof.duration == 25.0
    assert np.all(prof.w_ref == w)
    # v_ff varies with the cogging torque (amplitude ~ R T_cog[1] / kt = 6.7 mV)
    assert np.ptp(prof.v_ff) > 2 * 0.005 * plant.param("R") / plant.param("kt") * 0.8
    x0 = [0.0, w, float(np.asarray(steady_state(plant, w, 0.0).i)[0])]
    rp = replay(prof, x0, max_step=0.05)
    # open loop on the FMU, the rate stays within 0.5 % of the dwell rate (requirement; v_ff is exact at
    # the nodes and linear between them)
    assert np.max(np.abs(rp.x[1] - w)) < 5e-3 * w
    # without the cogging feed-forward (mean voltage) the rate error is far larger
    from ratetable.profiles import Profile

    flat = Profile(prof.t, prof.phi_ref, prof.w_ref, prof.a_ref, np.full(len(prof), prof.v_ff.mean()))
    rp0 = replay(flat, x0, max_step=0.05)
    assert np.max(np.abs(rp0.x[1] - w)) > 10 * np.max(np.abs(rp.x[1] - w))


def test_sine_profile_has_the_requested_rate_and_replays(plant, replay):
    A, f, n = 0.3, 2.0, 2
    res = sine(plant, A, f, n, ramp=0.25)
    prof = res.profile
    t0 = float(prof.meta["sine_start"].split()[0])
    tq = t0 + np.linspace(0, n / f, 257)
    np.testing.assert_allclose(prof(tq).w_ref, A * np.sin(2 * np.pi * f * (tq - t0)), rtol=0, atol=1e-6 * A)
    assert prof.w_ref[-1] == pytest.approx(0.0, abs=1e-9) and prof.duration == pytest.approx(0.5 + n / f)
    for r in res.ocp:
        assert r.success
    peaks = res.peaks
    for name in ("voltage", "current"):
        assert peaks[name] <= res.limits.value(name) * (1 + LIM_RTOL)
    x0 = [0.0, 0.0, float(steady_state(plant, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=tq)
    assert np.max(np.abs(rp.x[1] - prof(tq).w_ref)) < 2e-3 * A


# --- infeasible requests -----------------------------------------------------------------------------------
def test_infeasible_requests_name_the_binding_limit(plant):
    lim = Limits.from_plant(plant, a_max=20.0, j_max=400.0)
    with pytest.raises(InfeasibleProfileError, match="acceleration.*jerk") as e:
        min_jerk(plant, 0.0, 5.0, 0.2, lim)
    assert set(e.value.binding) == {"acceleration", "jerk"}
    with pytest.raises(InfeasibleProfileError, match="voltage") as e:
        min_time(plant, 0.0, 40.0, lim)  # back-EMF 1.5 V.s/rad x 40 rad/s > 43.2 V
    assert e.value.binding == ("voltage",)
    with pytest.raises(InfeasibleProfileError, match=r"current \|i\| <= 9 A") as e:
        sine(plant, 1.0, 5.0, 2)  # needs J A 2 pi f / kt = 10.5 A
    assert "current" in e.value.binding
    weak = Limits.from_plant(plant, i_max=0.01)  # 0.015 N.m < Coulomb friction 0.02 N.m
    with pytest.raises(InfeasibleProfileError, match="current") as e:
        min_time(plant, 0.0, 1.0, weak)
    assert e.value.binding == ("current",)
    with pytest.raises(InfeasibleProfileError, match="rate"):
        dwell(plant, 2.0, 1.0, Limits.from_plant(plant, w_max=1.0), w0=2.0)


def test_down_ramp_after_up_ramp_stays_between_the_rates(plant):
    """Regression: a down ramp warm-started from an up ramp once converged through -1.06 rad/s."""
    w, T = 0.349, 0.25
    up = min_jerk(plant, 0.0, w, T)
    down = min_jerk(plant, w, 0.0, T, phi0=float(up.profile.phi_ref[-1]))
    for r in (up, down):
        assert -1e-3 * w < r.profile.w_ref.min() and r.profile.w_ref.max() < (1 + 1e-3) * w
    prof = up.profile.then(down.profile)
    assert prof.duration == pytest.approx(2 * T)


def test_quintic_from_is_the_time_reversed_ramp():
    # the exit ramp's guess (kinematics.quintic_from): starts at (w0, a0, j = 0), ends at rest at w1; checked
    # against its own derivatives and integral by finite differences / the trapezoid rule, not its formulas
    from scipy.integrate import cumulative_trapezoid

    from ratetable.profiles.kinematics import quintic_from

    w0, a0, w1, T, phi0 = 0.3, -4.0, -0.2, 0.4, 1.5
    q = quintic_from(w0, a0, w1, T, n=40001, phi0=phi0)
    assert (q.t[0], q.t[-1]) == (0.0, T)
    assert abs(q.w[0] - w0) < 1e-15 and abs(q.a[0] - a0) < 1e-12 and abs(q.j[0]) < 1e-9
    assert abs(q.w[-1] - w1) < 1e-15 and abs(q.a[-1]) < 1e-12 and abs(q.j[-1]) < 1e-9
    h = q.t[1] - q.t[0]
    assert np.abs(np.gradient(q.w, h)[1:-1] - q.a[1:-1]).max() < 1e-6 * np.abs(q.a).max()
    assert np.abs(np.gradient(q.a, h)[1:-1] - q.j[1:-1]).max() < 1e-6 * np.abs(q.j).max()
    assert np.abs(phi0 + cumulative_trapezoid(q.w, q.t, initial=0.0) - q.phi).max() < 1e-9
