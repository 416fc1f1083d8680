"""Closed-form optima (profiles/closed_form.py): the S-curve and the quintic when they meet every limit.

References, independent of the module:

* the hand formulas of the kinematics (``T = dw/A + A/J``, the quintic smoothstep ``10 s^3 - 15 s^4 + 6 s^5``
  and ``kinematics.quintic_to``), evaluated at the profile's nodes;
* the OCP's own solution of the same request (``method="ocp"``): an optimiser over the model, whose
  discretised optimum lies within its discretisation of the proven one;
* the hand inverse dynamics of fmu/readme.md (``tests/_support/hand_inverse.py``) for the voltage step at a
  jerk corner (``L J dj / kt``).

The dense FMU replays of these profiles (limits between the nodes, through zero rate) are in
test_replay.py, whose min-time and min-jerk cases take this path.
"""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.profiles import Limits, dwell, min_jerk, min_time, sine
from ratetable.profiles.closed_form import (BANG_BANG, CORNER_GAP, JERK_LIMITED, plateau_pieces, quintic_pieces,
                                           scurve_pieces)
from ratetable.profiles.inverse import steady_state
from ratetable.profiles.least_snap import LEAST_SNAP, least_snap_pieces
from ratetable.profiles.kinematics import quintic_to, scurve, smoothstep
from ratetable.units import DEG

from _support.hand_inverse import hand_inverse

A_MAX, J_MAX = 1200 * DEG, 20000 * DEG  # the benchmark's limits


@pytest.fixture(scope="module")
def lim(plant):
    return Limits.from_plant(plant, a_max=A_MAX, j_max=J_MAX)


@pytest.fixture(scope="module")
def P(plant):
    return plant.params()


def test_quintic_meets_its_six_end_values_and_the_hand_ramps():
    w0, a0, j0, w1, a1, j1, T = 0.3, -2.0, 15.0, -0.4, 1.5, -4.0, 0.35
    (pc,) = quintic_pieces(w0, a0, j0, w1, a1, j1, T, phi0=0.2)
    ends = np.array(pc.at(np.array([0.0, T])))
    np.testing.assert_allclose(ends[1:, 0], [w0, a0, j0], rtol=1e-12)
    np.testing.assert_allclose(ends[1:, 1], [w1, a1, j1], rtol=1e-11)
    # phi is the integral of w (trapezoid on a fine grid), a and j its derivatives (finite differences)
    t = np.linspace(0.0, T, 20001)
    phi, w, a, j = pc.at(t)
    from scipy.integrate import cumulative_trapezoid

    np.testing.assert_allclose(phi, 0.2 + cumulative_trapezoid(w, t, initial=0.0), atol=1e-10)
    np.testing.assert_allclose(np.gradient(w, t)[1:-1], a[1:-1], atol=1e-6 * np.max(np.abs(a)))
    np.testing.assert_allclose(np.gradient(a, t)[1:-1], j[1:-1], atol=1e-5 * np.max(np.abs(j)))
    # the hand ramps: smoothstep (rest to rest) and quintic_to (rest to a1)
    for ref, args in ((smoothstep(0.1, 2.0, 0.4, n=101), (0.1, 0.0, 0.0, 2.0, 0.0, 0.0, 0.4)),
                      (quintic_to(0.1, 2.0, 3.0, 0.4, n=101), (0.1, 0.0, 0.0, 2.0, 3.0, 0.0, 0.4))):
        got = quintic_pieces(*args)[0].at(ref.t)
        for g, r in zip(got, (ref.phi, ref.w, ref.a, ref.j)):
            np.testing.assert_allclose(g, r, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dw", [4.0, -0.5])  # the acceleration limit reached, and not (jerk only)
def test_scurve_pieces_are_the_hand_scurve(dw):
    A, J = 20.0, 350.0
    pieces = scurve_pieces(1.0, 1.0 + dw, A, J, phi0=0.3)
    T = abs(dw) / A + A / J if abs(dw) >= A * A / J else 2 * np.sqrt(abs(dw) / J)
    assert pieces[-1].t1 == pytest.approx(T, rel=1e-14)
    assert len(pieces) == (3 if abs(dw) >= A * A / J else 2)
    for pc in pieces:
        t = np.linspace(pc.t0, pc.t1, 33)[1:-1]
        ref = scurve(1.0, 1.0 + dw, A, J, t=t, phi0=0.3)
        for g, r in zip(pc.at(t), (ref.phi, ref.w, ref.a, ref.j)):
            np.testing.assert_allclose(g, r, rtol=1e-12, atol=1e-12)


def test_min_time_where_the_scurve_reaches_the_bound_is_the_scurve(plant, P, lim):
    """The bench's limits (1200 deg/s^2, 20000 deg/s^3) bind for 0 -> 200 deg/s: the S-curve, no OCP."""
    w1 = 200 * DEG
    res = min_time(plant, 0.0, w1, lim)
    prof = res.profile
    assert prof.meta["method"].startswith("closed form") and not res.ocp and res.iterations == 0
    T_hand = w1 / A_MAX + A_MAX / J_MAX
    assert prof.duration == pytest.approx(T_hand, rel=1e-13)
    assert res.bounds[0] == pytest.approx(T_hand, rel=1e-13)
    ref = scurve(0.0, w1, A_MAX, J_MAX, t=prof.t)
    np.testing.assert_allclose(prof.w_ref, ref.w, rtol=0, atol=1e-12 * w1)
    np.testing.assert_allclose(prof.a_ref, ref.a, rtol=0, atol=1e-9 * A_MAX)
    # the limits it presses on are met exactly; the others with room
    assert res.peaks["acceleration"] == pytest.approx(A_MAX, rel=1e-12)
    assert res.peaks["jerk"] == pytest.approx(J_MAX, rel=1e-12)
    assert res.peaks["current"] < lim.i_max and res.peaks["voltage"] < lim.v_max
    # v_ff is the hand inverse dynamics of the S-curve at the nodes (the jerk of the phase each node is in)
    j_nodes = np.r_[np.diff(prof.a_ref) / np.diff(prof.t), 0.0]
    j_nodes[-1] = j_nodes[-2]
    i_h, v_h = hand_inverse(P, prof.phi_ref, prof.w_ref, prof.a_ref, j_nodes)
    np.testing.assert_allclose(prof.v_ff, v_h, rtol=1e-6, atol=1e-9)
    # at each interior jerk corner two nodes CORNER_GAP apart carry the voltage step L J dj / kt
    gaps = np.flatnonzero(np.isclose(np.diff(prof.t), CORNER_GAP, rtol=1e-6))
    assert gaps.size == 2  # +J -> 0 and 0 -> -J
    step = P["L"] * P["J"] * J_MAX / P["kt"]
    for k in gaps:
        assert abs(prof.v_ff[k + 1] - prof.v_ff[k]) == pytest.approx(step, rel=2e-2)


def test_the_ocp_of_the_same_request_differs_by_its_discretisation_only(plant, lim):
    """The closed form's time is the lower bound itself; the OCP of the same request (its discretised
    optimum: limits at nodes and substeps, ROS2 steps) lands within its discretisation of it.  Measured:
    4e-5 to 1.3e-4 slower from rest; on a random request through zero rate once 4.6e-6 *faster* (the
    integrator's error lets the discrete problem gain what the continuous one cannot), so the test allows
    1e-3 either way rather than claiming the OCP is never faster."""
    w1 = -120 * DEG
    closed = min_time(plant, 0.0, w1, lim, warm=False)
    ocp = min_time(plant, 0.0, w1, lim, warm=False, method="ocp")
    assert closed.profile.meta["method"].startswith("closed form") and ocp.profile.meta["method"] == "OCP"
    T_c, T_o = closed.profile.duration, ocp.profile.duration
    assert T_c == pytest.approx(closed.bounds[0], rel=1e-13)
    assert abs(T_o / T_c - 1) <= 1e-3, (T_o / T_c - 1)


def test_min_jerk_within_the_limits_is_the_quintic(plant, lim):
    w1, T = 150 * DEG, 0.5
    res = min_jerk(plant, 0.0, w1, T, lim)
    prof = res.profile
    assert prof.meta["method"].startswith("closed form") and not res.ocp
    ref = smoothstep(0.0, w1, T, t=prof.t)
    np.testing.assert_allclose(prof.w_ref, ref.w, rtol=0, atol=1e-12 * w1)
    np.testing.assert_allclose(prof.a_ref, ref.a, rtol=0, atol=1e-12 * w1 / T)
    # the OCP's discretised objective on the same request is the quintic's 720 dw^2 / T^5 within its
    # discretisation (test_generate: 1 %), never markedly below the proven optimum
    ocp = min_jerk(plant, 0.0, w1, T, lim, warm=False, method="ocp").ocp[-1]
    snap2 = np.sum(np.diff(ocp.j) ** 2 / np.diff(ocp.t))
    assert snap2 >= 0.99 * 720 * w1**2 / T**5


def _sampled(pieces, n=4001):
    return [np.concatenate([np.asarray(pc.at(np.linspace(pc.t0, pc.t1, n))[q]) for pc in pieces]) for q in range(4)]


@pytest.mark.parametrize("dw, T", [(5.236, 0.4), (5.236, 0.4386), (-4.9, 0.41)])
def test_plateau_meets_its_conditions(dw, T):
    """The acceleration-limited min-jerk motion: rest to rest, |a| <= A touched (a boundary arc for
    r = |dw|/(A T) >= 0.6, a point at T/2 below), a, j, dj/dt continuous at the joins, and for the
    boundary arc the hand cost 2 A^2/tau^3 int_0^1 (12 - 48 y + 36 y^2)^2 dy = 38.4 A^2 / tau^3."""
    A = A_MAX
    pieces = plateau_pieces(0.3, 0.3 + dw, T, A, phi0=0.1)
    phi, w, a, j = _sampled(pieces)
    assert w[0] == pytest.approx(0.3, abs=1e-15) and w[-1] == pytest.approx(0.3 + dw, rel=1e-12)
    for v in (a[0], a[-1], j[0], j[-1]):
        assert abs(v) < 1e-9 * A
    assert np.max(np.abs(a)) == pytest.approx(A, rel=1e-12)
    assert np.all(np.abs(a) <= A * (1 + 1e-12))
    r = abs(dw) / (A * T)
    assert (len(pieces) == 3) == (r > 0.6)
    for p, q in zip(pieces[:-1], pieces[1:]):
        left = [x[0] for x in p.at(np.array([p.t1]))]
        right = [x[0] for x in q.at(np.array([q.t0]))]
        np.testing.assert_allclose(left, right, rtol=1e-12, atol=1e-12)
    if r > 0.6:
        tau = pieces[0].t1
        assert tau == pytest.approx(1.25 * (T - abs(dw) / A), rel=1e-12)
        # int (dj/dt)^2 dt over the rises: dj/dt is the third derivative of the rate polynomial
        P = np.polynomial.polynomial
        cost = 0.0
        for pc in (pieces[0], pieces[-1]):
            d3 = P.polyder(np.asarray(pc.c), 3)
            cost += P.polyval(pc.t1 - pc.t0, P.polyint(P.polymul(d3, d3)))
        assert cost == pytest.approx(38.4 * A**2 / tau**3, rel=1e-9)
    assert plateau_pieces(0.0, 1.0, 1.0, A) is None  # the quintic is within the limit: nothing to do
    assert plateau_pieces(0.0, A * T, T, A) is None  # no motion fits


def test_an_acceleration_limited_min_jerk_is_the_plateau_and_the_ocp_agrees(plant, lim):
    """0 -> 300 deg/s in 0.4 s: the quintic would peak at 1.875 dw/T = 1406 deg/s^2 > 1200.  The closed form
    presses on the limit; the OCP's solution (its discretisation) lies within 1e-3 of the change from it,
    and its discretised cost is not below 0.99 x the closed form's."""
    w1, T = 300 * DEG, 0.4
    res = min_jerk(plant, 0.0, w1, T, lim)
    assert res.profile.meta["method"] == "closed form: quintic rises to the acceleration limit" and not res.ocp
    assert res.peaks["acceleration"] == pytest.approx(A_MAX, rel=1e-9)
    ocp = min_jerk(plant, 0.0, w1, T, lim, warm=False, method="ocp")
    tq = np.linspace(0.0, T, 801)
    assert np.max(np.abs(res.profile(tq).w_ref - ocp.profile(tq).w_ref)) < 1e-3 * w1
    tau = 1.25 * (T - w1 / A_MAX)
    o = ocp.ocp[-1]
    assert np.sum(np.diff(o.j) ** 2 / np.diff(o.t)) >= 0.99 * 38.4 * A_MAX**2 / tau**3


def test_a_plateau_beyond_the_jerk_limit_is_the_least_snap_motion_near_the_ocp(plant):
    """The same request with a jerk limit of 9000 deg/s^3: the plateau needs 11380 deg/s^3, so neither closed
    form applies; the least-snap QPs (profiles/least_snap.py) hold the jerk limit at their check points.
    Reference: the OCP of the same request (nodes 0.67 ms apart).  The least-snap motion's snap is constant
    over 3.1 ms knots (128), so it cannot turn into the jerk-limited arcs as sharply: its cost is above the
    OCP's, by 0.37 % measured (0.67 % at 4 ms, 0.13 % at 2 ms, 0 at 1 ms at 28x the time); allowed 1 %."""
    tight = Limits.from_plant(plant, a_max=A_MAX, j_max=9000 * DEG)
    w1, T = 300 * DEG, 0.4
    res = min_jerk(plant, 0.0, w1, T, tight)
    assert res.profile.meta["method"] == LEAST_SNAP and not res.ocp
    for name in ("jerk", "acceleration", "current", "voltage"):
        assert res.peaks[name] <= tight.value(name) * (1 + 1e-6), name
    assert res.peaks["jerk"] == pytest.approx(tight.j_max, rel=1e-4)  # pressed on
    ocp = min_jerk(plant, 0.0, w1, T, tight, warm=False, method="ocp")
    assert ocp.profile.meta["method"] == "OCP" and ocp.ocp[-1].success
    tq = np.linspace(0.0, T, 801)
    assert np.max(np.abs(res.profile(tq).w_ref - ocp.profile(tq).w_ref)) < 1e-3 * w1
    o = ocp.ocp[-1]
    c_ocp = np.sum(np.diff(o.j) ** 2 / np.diff(o.t))
    # the least-snap motion's own cost (its spline: the profile's nodes only sample it)
    c_ls = least_snap_pieces(plant, tight, (0.0, 0.0, 0.0, 0.0), (w1, 0.0, 0.0), T)[0].cost()
    assert 0.99 * c_ocp <= c_ls <= 1.01 * c_ocp, c_ls / c_ocp - 1


def test_dwell_and_sine_ramps_take_the_closed_form(plant, lim):
    d = dwell(plant, 100 * DEG, 0.2, lim, ramp=0.3)
    assert not d.ocp and d.profile.w_ref[-1] == pytest.approx(100 * DEG, rel=1e-12)
    s = sine(plant, 0.5, 2.0, 1, lim, ramp=0.25)
    assert not s.ocp
    t0 = float(s.profile.meta["sine_start"].split()[0])
    tq = t0 + np.linspace(0.0, 0.5, 65)
    np.testing.assert_allclose(s.profile(tq).w_ref, 0.5 * np.sin(2 * np.pi * 2.0 * (tq - t0)), atol=1e-6 * 0.5)


def test_bad_method_is_refused(plant):
    with pytest.raises(ConfigError, match="method must be one of auto, ocp"):
        min_time(plant, 0.0, 1.0, method="fast")
    with pytest.raises(ConfigError, match="'quick'"):
        min_jerk(plant, 0.0, 1.0, 0.5, method="quick")


# --- the bang-bang voltage: minimum time where the current and voltage limits bind -------------------------
@pytest.fixture(scope="module")
def default_limits(plant):
    return Limits.from_plant(plant)  # 0.9 V_max, 0.9 I_max; no acceleration or jerk limit (the CLI's default)


@pytest.mark.parametrize("w0, w1, phi0", [(0.0, 5.0, 0.0), (2.0, -2.0, 0.7)])  # from rest; through zero rate
def test_bang_bang_min_time_is_below_the_ocp_within_one_interval(plant, P, default_limits, w0, w1, phi0):
    """With the default limits the current binds: the S-curve cannot reach the bound, and the minimum
    principle's bang-bang voltage (``+-v_max``, the current held at ``+-i_max`` between) is returned.

    References: the hand equations (every node is at the voltage limit or holds the current at its limit,
    and the switch from ``+v_max`` to ``-v_max`` happens once), the hand lower bound, and the OCP of the
    same request, whose voltage is linear between its nodes so it cannot switch within less than an
    interval ``h``: it must be slower, by less than ``h/2`` (measured 0.004-0.19 ``h`` on twelve requests).
    """
    lim = default_limits
    res = min_time(plant, w0, w1, lim, phi0=phi0, warm=False)
    prof = res.profile
    assert prof.meta["method"] == BANG_BANG and not res.ocp
    T = prof.duration
    assert T >= res.bounds[0] and res.bounds[1] is None
    s = np.sign(w1 - w0)
    # the hand current of the motion (it does not depend on the jerk)
    i_n = hand_inverse(P, prof.phi_ref, prof.w_ref, prof.a_ref, 0.0)[0]
    # the ends: the rate reached with zero acceleration
    assert prof.w_ref[-1] == pytest.approx(w1, abs=1e-12 * abs(w1 - w0)) and abs(prof.a_ref[-1]) < 1e-9
    # every node: the voltage at a limit, or the current held at its limit (hand inverse of the motion)
    at_v = np.isclose(np.abs(prof.v_ff), lim.v_max, rtol=1e-9)
    at_i = np.isclose(s * i_n, lim.i_max, rtol=1e-8)
    assert np.all(at_v | at_i), np.flatnonzero(~(at_v | at_i))
    assert np.all(np.abs(prof.v_ff) <= lim.v_max * (1 + 1e-12)) and np.all(np.abs(i_n) <= lim.i_max * (1 + 1e-8))
    # the sign of the voltage changes once: towards w1 first, then the stop
    sv = np.sign(prof.v_ff[at_v])
    assert sv[0] == s and sv[-1] == -s and np.count_nonzero(np.diff(sv)) == 1
    # the OCP of the same request
    ocp = min_time(plant, w0, w1, lim, phi0=phi0, warm=False, method="ocp")
    T_o, N = ocp.profile.duration, int(ocp.profile.meta["N"])
    assert T <= T_o * (1 + 1e-6) and T_o - T <= 0.5 * T_o / N, ((T_o - T) / (T_o / N))


def test_bang_bang_profile_is_what_the_fmu_flies(plant, default_limits, replay):
    """The FMU (built from the Modelica source) driven by the profile's v_ff follows its rate and current:
    the profile's motion is the model's response to its voltage, not a kinematic curve."""
    w0, w1 = -1.0, 3.0
    res = min_time(plant, w0, w1, default_limits, warm=False)
    prof = res.profile
    assert prof.meta["method"] == BANG_BANG
    x0 = [0.0, w0, float(steady_state(plant, w0, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=prof.t)
    dw = abs(w1 - w0)
    assert np.max(np.abs(rp.x[1] - prof.w_ref)) < 1e-6 * dw, np.max(np.abs(rp.x[1] - prof.w_ref)) / dw
    assert np.max(np.abs(rp.x[2])) <= default_limits.i_max * (1 + 1e-4)
    assert abs(rp.a[-1]) < 1e-4 * res.peaks["acceleration"], rp.a[-1]


def test_bang_bang_under_a_jerk_limit_goes_to_the_s_curve_or_the_ocp(plant):
    """The bang-bang's voltage steps are a jerk of ~1.2e5 rad/s^3: under a jerk limit it is never used."""
    lim = Limits.from_plant(plant, j_max=20000 * DEG)
    res = min_time(plant, 0.0, 1.0, lim, warm=False)
    assert res.profile.meta["method"] != BANG_BANG
    assert res.peaks["jerk"] <= lim.j_max * (1 + 1e-6)


@pytest.mark.parametrize("w0, w1", [(0.0, 200 * DEG), (5.0, 0.0)])  # up from rest; down to rest
def test_jerk_limited_min_time_where_the_current_binds(plant, P, w0, w1, replay):
    """A jerk limit (20000 deg/s^3) and no acceleration limit: the jerk limit up to the current limit, the
    current held (then the voltage limit), the jerk limit down.  Not a theorem: the OCP of the same request
    is the reference (its limits at nodes and substeps, its voltage linear between nodes): it must not be
    faster, and within half an interval (measured 0.09-0.10 h here, 0.09-0.44 h on six requests at two
    jerk limits).  The hand equations: the current at its limit on the arc; the FMU flies ``v_ff``."""
    lim = Limits.from_plant(plant, j_max=20000 * DEG)
    res = min_time(plant, w0, w1, lim, warm=False)
    prof = res.profile
    assert prof.meta["method"] == JERK_LIMITED and not res.ocp
    s = np.sign(w1 - w0)
    assert res.peaks["jerk"] == pytest.approx(lim.j_max, rel=1e-9)
    assert res.peaks["current"] == pytest.approx(lim.i_max, rel=1e-9)
    assert prof.w_ref[-1] == pytest.approx(w1, abs=1e-12 * abs(w1 - w0)) and abs(prof.a_ref[-1]) < 1e-9
    # the hand current: at the limit on one unbroken stretch of nodes (the arc), never above it
    i_n = s * hand_inverse(P, prof.phi_ref, prof.w_ref, prof.a_ref, 0.0)[0]
    held = np.isclose(i_n, lim.i_max, rtol=1e-8)
    k_held = np.flatnonzero(held)
    assert np.all(i_n <= lim.i_max * (1 + 1e-8)) and k_held.size > 10 and np.all(np.diff(k_held) == 1)
    # the rise and the stop: the hand S-curve's kinematics (a = J t from rest; a falls at J to zero)
    rise = prof.t < prof.t[k_held[0]]
    np.testing.assert_allclose(prof.a_ref[rise], s * lim.j_max * prof.t[rise], rtol=1e-9, atol=1e-9)
    ocp = min_time(plant, w0, w1, lim, warm=False, method="ocp")
    T, T_o, N = prof.duration, ocp.profile.duration, int(ocp.profile.meta["N"])
    assert T >= res.bounds[0]
    assert T <= T_o * (1 + 1e-6) and T_o - T <= 0.5 * T_o / N, ((T_o - T) / (T_o / N))
    x0 = [0.0, w0, float(steady_state(plant, w0, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=prof.t)
    # v_ff is linear between nodes, the rise's voltage is not (the back-EMF, the amplifier's fold-back near
    # the current limit): nodes are added until the line misses it by <= 1e-5 v_max (closed_form.V_TOL), and
    # the FMU's rate then stays within 1e-5 of the change (measured 2.4e-6 from rest; 1.0e-5 before the
    # nodes were added)
    assert np.max(np.abs(rp.x[1] - prof.w_ref)) < 1e-5 * abs(w1 - w0), np.max(np.abs(rp.x[1] - prof.w_ref))
    assert np.max(np.abs(rp.x[2])) <= lim.i_max * (1 + 1e-4)


@pytest.mark.parametrize("w0, w1", [(-93.41 * DEG, -225.23 * DEG), (75.9 * DEG, 209.56 * DEG)])
def test_a_jerk_limited_rise_that_meets_the_voltage_limit_first(plant, w0, w1, replay):
    """From a rate away from rest under 20000 deg/s^3, the back-EMF and the amplifier's fold-back leave the
    rise less voltage: it reaches ``v_max`` before (or as) the current reaches ``i_max``.  Found by the bench
    from random starts: the first raised ValueError in the root finder (a held arc whose event held at its
    first point), the second broke the voltage limit (43.44 V) and went to the OCP.  Now the rise ends at the
    voltage limit, ``v = v_max`` until the current reaches its limit, and on as before.  The OCP of the same
    request: not faster, within half an interval (measured 0.10 and 0.10 h); the FMU flies ``v_ff``."""
    lim = Limits.from_plant(plant, j_max=20000 * DEG)
    res = min_time(plant, w0, w1, lim, warm=False)
    prof = res.profile
    assert prof.meta["method"] == JERK_LIMITED and not res.ocp
    for name in ("voltage", "current", "jerk"):
        assert res.peaks[name] <= lim.value(name) * (1 + 1e-6), name
    assert res.peaks["voltage"] == pytest.approx(lim.v_max, rel=1e-9)
    assert prof.w_ref[-1] == pytest.approx(w1, abs=1e-12 * abs(w1 - w0)) and abs(prof.a_ref[-1]) < 1e-9
    ocp = min_time(plant, w0, w1, lim, warm=False, method="ocp")
    T, T_o, N = prof.duration, ocp.profile.duration, int(ocp.profile.meta["N"])
    assert res.bounds[0] <= T <= T_o * (1 + 1e-6) and T_o - T <= 0.5 * T_o / N, ((T_o - T) / (T_o / N))
    x0 = [0.0, w0, float(steady_state(plant, w0, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=prof.t)
    assert np.max(np.abs(rp.x[1] - prof.w_ref)) < 1e-5 * abs(w1 - w0), np.max(np.abs(rp.x[1] - prof.w_ref))
    assert np.max(np.abs(rp.x[2])) <= lim.i_max * (1 + 1e-4)


@pytest.mark.parametrize("w0, w1, start", [
    (-160.58 * DEG, 60.66 * DEG, "held"), (274.33 * DEG, -279.06 * DEG, "held"),
    # the rise reaches the current limit inside the flip's zone: the current held a little, then the descent
    (-64.0 * DEG, 150.0 * DEG, "held"),
    # ... or so near zero rate that the descent starts on the rise, before the current reaches its limit
    (-60.0 * DEG, 200.0 * DEG, "rise"), (59.9 * DEG, -150.0 * DEG, "rise")])
def test_a_jerk_limited_change_through_zero_rate_goes_round_the_flip(plant, P, w0, w1, start, replay):
    """Through zero rate under 20000 deg/s^3 the held current cannot follow the friction's flip (its
    acceleration drops by ~2 T_S / J within ~0.2 ms: a jerk of ~1600 rad/s^3).  The held arc stops short of
    the flip, the jerk limit takes the acceleration down to where the current-limited acceleration falls at
    the jerk limit on the foot of the drop, and the current is held on from there.  Where the rise reaches
    the current limit near zero rate, the descent starts there or on the rise itself (a request drawn like
    the random-start bench's, -65 -> 235 deg/s, held the current through the flip at 1615 rad/s^3 and went
    to the OCP, 4.8 s).  Not derived: the OCP of the same request (where those went before, 2-7 s) must not
    be faster, and is slower by less than one interval (measured 0.26-0.76 h on eleven requests: it has to
    place the descent on its grid); the hand current stays within the limit at every node; the FMU flies
    ``v_ff`` through the flip."""
    from ratetable.profiles.closed_form import Piece, jerk_limited_pieces
    from ratetable.profiles.generate import _start_state

    pieces = jerk_limited_pieces(plant, Limits.from_plant(plant, j_max=20000 * DEG),
                                 _start_state(plant, 0.0, w0)[0], w1)
    # the descent from the rise: a second polynomial piece right after it; else a held arc comes between
    assert isinstance(pieces[1], Piece) == (start == "rise"), [type(q).__name__ for q in pieces]
    lim = Limits.from_plant(plant, j_max=20000 * DEG)
    res = min_time(plant, w0, w1, lim, warm=False)
    prof = res.profile
    assert prof.meta["method"] == JERK_LIMITED and not res.ocp
    assert res.peaks["jerk"] == pytest.approx(lim.j_max, rel=1e-9)
    assert res.peaks["current"] == pytest.approx(lim.i_max, rel=1e-9)
    i_n = hand_inverse(P, prof.phi_ref, prof.w_ref, prof.a_ref, 0.0)[0]
    assert np.max(np.abs(i_n)) <= lim.i_max * (1 + 1e-8)
    # the descent: near zero rate the current leaves its limit (the acceleration below the held one)
    near = np.abs(prof.w_ref) < 0.02
    assert near.any() and np.min(np.abs(i_n[near])) < lim.i_max * (1 - 1e-4)
    ocp = min_time(plant, w0, w1, lim, warm=False, method="ocp")
    T, T_o, N = prof.duration, ocp.profile.duration, int(ocp.profile.meta["N"])
    assert res.bounds[0] <= T <= T_o * (1 + 1e-6) and T_o - T <= T_o / N, ((T_o - T) / (T_o / N))
    x0 = [0.0, w0, float(steady_state(plant, w0, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=prof.t)
    assert np.max(np.abs(rp.x[1] - prof.w_ref)) < 1e-5 * abs(w1 - w0), np.max(np.abs(rp.x[1] - prof.w_ref))
    assert np.max(np.abs(rp.x[2])) <= lim.i_max * (1 + 1e-4)


def test_the_root_in_a_step_whose_event_holds_at_its_start_is_zero():
    from ratetable.profiles.closed_form import _root_in_step

    assert _root_in_step(lambda d: 1.0 + d, 1e-3) == 0.0
    assert _root_in_step(lambda d: d - 4e-4, 1e-3) == pytest.approx(4e-4, abs=1e-14)
    assert _root_in_step(lambda d: -1.0, 1e-3) == 1e-3  # the step saw it, the single step not: its end


def test_the_bracketed_root_finder_against_the_hand_roots():
    """``_bracketed_root`` (regula falsi, Illinois) on functions with known roots, one of them flat on one side
    (plain regula falsi stalls there) and one with ``-inf`` at the left end (the flip's descent search)."""
    import math

    from ratetable.profiles.closed_form import EVENT_XTOL, _bracketed_root

    for g, lo, hi, root in ((lambda t: t**3 - 2.0, 0.0, 2.0, 2.0 ** (1 / 3)),
                            (lambda t: math.exp(40 * (t - 0.3)) - 1.0, 0.0, 1.0, 0.3),
                            (lambda t: -math.inf if t < 0.1 else t - 0.25, 0.0, 1.0, 0.25)):
        assert abs(_bracketed_root(g, lo, hi) - root) <= 2 * EVENT_XTOL
    with pytest.raises(ValueError, match="no sign change"):
        _bracketed_root(lambda t: t + 1.0, 0.0, 1.0)
