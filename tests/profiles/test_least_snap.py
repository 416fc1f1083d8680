"""The least-snap motion (profiles/least_snap.py): minimum jerk where the quintic breaks the current limit.

References, independent of the module:

* the snap's integrals by the trapezoid rule on a fine grid (the QP's rows and the spline's states);
* the quintic, the unconstrained optimum: no motion with the same end values costs less, and with nothing
  binding the least-snap motion is the quintic to its knots' resolution;
* two hand closed forms that bracket the optimum under the current limit, steady to steady.  The
  acceleration the current limit allows, ``a_cur(w, phi) = (i_max - i_0(w, phi)) kt / J`` with ``i_0`` the
  hand current at zero acceleration (``tests/_support/hand_inverse.py``), lies between its least and its
  largest value over the rates on the way and all angles, ``A_lo <= a_cur <= A_hi``.  So ``|a| <= A_hi`` is a
  relaxation (its optimum costs no more than the true one) and the optimum under ``|a| <= A_lo`` is a
  feasible motion (it costs no less).  Both are the beam obstacle problem of ``plateau_pieces``: a quartic
  rise over ``tau = 1.25 (T - dw/A)``, ``A`` held, the mirror image, cost ``38.4 A^2 / tau^3``
  (``int_0^1 (12 - 48 y + 36 y^2)^2 dy = 19.2`` per quartic), written here from the formula;
* the OCP of the same request (``method="ocp"``), the previous path of these requests;
* the FMU, built from the Modelica source, flying the profile's ``v_ff``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from ratetable.profiles import Limits, min_jerk
from ratetable.profiles.closed_form import plateau_pieces, quintic_pieces
from ratetable.profiles.generate import _snap_cost
from ratetable.profiles.inverse import steady_state
from ratetable.profiles.least_snap import LEAST_SNAP, SnapSpline, free_motion, least_snap_pieces, snap_rows
from ratetable.units import DEG

from _support.hand_inverse import hand_inverse


@pytest.fixture(scope="module")
def lim(plant):
    return Limits.from_plant(plant)  # the CLI's default: 0.9 V_max, 0.9 I_max, no acceleration or jerk limit


@pytest.fixture(scope="module")
def P(plant):
    return plant.params()


def test_rows_and_spline_are_the_snaps_integrals():
    rng = np.random.default_rng(3)
    knots = np.linspace(0.0, 0.3, 41)
    s = rng.normal(0.0, 1e4, 40)
    z0 = np.array([0.4, -1.2, 3.0, 50.0])
    t = np.linspace(0.0, 0.3, 60001)
    # the reference: the piecewise-constant snap integrated four times on a 5 us grid whose cells the knots do
    # not cut (the rectangle rule at the cells' midpoints for the jerk, exact; then the trapezoid)
    tm = 0.5 * (t[1:] + t[:-1])
    snap = s[np.searchsorted(knots, tm) - 1]
    j = z0[3] + np.concatenate([[0.0], np.cumsum(snap * np.diff(t))])
    a = z0[2] + cumulative_trapezoid(j, t, initial=0.0)
    w = z0[1] + cumulative_trapezoid(a, t, initial=0.0)
    phi = z0[0] + cumulative_trapezoid(w, t, initial=0.0)
    spl = SnapSpline.from_snaps(knots, z0, s)
    got = spl.at(t)
    for g, r, scale in zip(got, (phi, w, a, j), (phi, w, a, j)):
        np.testing.assert_allclose(g, r, atol=1e-8 * np.max(np.abs(scale)))
    # the QP's rows: the free motion plus the snaps' linear part
    tc = np.sort(rng.uniform(0.0, 0.3, 50))
    fz = free_motion(z0, tc)
    for k, q in ((1, 3), (2, 2), (3, 1), (4, 0)):
        np.testing.assert_allclose(fz[q] + snap_rows(knots, tc, k) @ s, spl.at(tc)[q], rtol=1e-11,
                                   atol=1e-9 * np.max(np.abs(got[q])))
    assert spl.cost() == pytest.approx(np.sum(np.diff(knots) * s**2), rel=1e-14)


def test_with_nothing_binding_it_is_the_quintic(plant, lim):
    """0 -> 60 deg/s in 0.5 s: the quintic needs 2 A.  No motion costs less; the least-snap spline (4 ms
    knots, ``(h/T)^2 = 6.4e-5``: its snap is piecewise constant, the quintic's quadratic) costs at most 1e-3
    more and follows it to 1e-4 of the change (1.8e-5 measured)."""
    w1, T = 60 * DEG, 0.5
    (spl,) = least_snap_pieces(plant, lim, (0.0, 0.0, 0.0, 0.0), (w1, 0.0, 0.0), T)
    c_q = 720 * w1**2 / T**5
    assert c_q * (1 - 1e-12) <= spl.cost() <= c_q * (1 + 1e-3), spl.cost() / c_q - 1
    t = np.linspace(0.0, T, 1001)
    ref = quintic_pieces(0.0, 0.0, 0.0, w1, 0.0, 0.0, T)[0].at(t)
    assert np.max(np.abs(spl.at(t)[1] - ref[1])) < 1e-4 * w1
    end = spl.at(np.array([T]))
    assert end[1][0] == pytest.approx(w1, rel=1e-12) and abs(end[2][0]) < 1e-9 and abs(end[3][0]) < 1e-7


def _a_cur_range(P, lim, w0, w1):
    """(least, largest) acceleration towards w1 at the current limit over the rates on the way and all angles,
    from the hand current at zero acceleration."""
    s = np.sign(w1 - w0)
    W, PH = np.meshgrid(np.linspace(w0, w1, 801), np.linspace(0.0, 2 * np.pi, 1024, endpoint=False))
    i0 = hand_inverse(P, PH, W, 0.0, 0.0)[0]
    a = (lim.i_max - s * i0) * P["kt"] / P["J"]
    return float(a.min()), float(a.max())


def _plateau_cost(dw, T, A):
    tau = 1.25 * (T - abs(dw) / A)
    assert abs(dw) / (A * T) >= 0.6  # the held arc exists: the formula applies
    return 38.4 * A**2 / tau**3


# below ~120 deg/s: at 9 A the amplifier's fold-back (~20 V) and the back-EMF leave the voltage limit slack, so
# the plateau under A_lo is feasible (asserted) and only the current binds
@pytest.mark.parametrize("w0, w1, T", [(0.0, 110 * DEG, 0.115),  # from rest
                                       (-110 * DEG, 110 * DEG, 0.23),  # through zero rate
                                       (110 * DEG, -90 * DEG, 0.21)])  # down, through zero rate
def test_under_the_current_limit_it_lies_between_the_hand_bounds(plant, P, lim, w0, w1, T):
    res = min_jerk(plant, w0, w1, T, lim)
    prof = res.profile
    assert prof.meta["method"] == LEAST_SNAP and not res.ocp
    (spl,) = least_snap_pieces(plant, lim, (0.0, w0, 0.0, 0.0), (w1, 0.0, 0.0), T)
    A_lo, A_hi = _a_cur_range(P, lim, w0, w1)
    c_lo, c_hi = _plateau_cost(w1 - w0, T, A_hi), _plateau_cost(w1 - w0, T, A_lo)
    assert 720 * (w1 - w0) ** 2 / T**5 < c_lo  # the current limit binds
    # the plateau under A_lo is a feasible motion: its hand current and voltage within the limits (0.05 ms)
    t = np.linspace(0.0, T, 8001)
    feas = plateau_pieces(w0, w1, T, A_lo)
    mo = [np.concatenate(z) for z in zip(*(pc.at(t[(t >= pc.t0) & ((t < pc.t1) | (k == len(feas) - 1))])
                                            for k, pc in enumerate(feas)))]
    i_f, v_f = hand_inverse(P, *mo)
    assert np.max(np.abs(i_f)) <= lim.i_max * (1 + 1e-9) and np.max(np.abs(v_f)) <= lim.v_max
    assert c_lo <= spl.cost() <= c_hi * (1 + 1e-4), ((spl.cost() - c_lo) / c_lo, (c_hi - spl.cost()) / c_lo)
    # the hand current at the profile's nodes: within the limit, and pressed on it
    i_n = hand_inverse(P, prof.phi_ref, prof.w_ref, prof.a_ref, 0.0)[0]
    assert np.max(np.abs(i_n)) <= lim.i_max * (1 + 1e-6)
    assert np.max(np.abs(i_n)) >= lim.i_max * (1 - 1e-4)
    # and densely on the spline (0.05 ms), where the QP has no check point
    ph, w, a, j = spl.at(t)
    i_d, v_d = hand_inverse(P, ph, w, a, j)
    assert np.max(np.abs(i_d)) <= lim.i_max * (1 + 1e-5) and np.max(np.abs(v_d)) <= lim.v_max
    assert prof.w_ref[-1] == pytest.approx(w1, abs=1e-12 * abs(w1 - w0)) and abs(prof.a_ref[-1]) < 1e-8


def test_it_is_not_above_the_ocp(plant, lim):
    """-223 -> 149 deg/s in 0.445 s, through zero rate (the OCP took 95 IPOPT iterations, 8 s).  Measured on
    six such requests: the least-snap cost 1.5 % below to 0.07 % above the OCP's (whose current is checked at
    8 substeps per 0.74 ms interval, and whose solutions are local); allowed here 0.2 % above."""
    w0, w1, T = -223.4 * DEG, 149.2 * DEG, 0.445
    res = min_jerk(plant, w0, w1, T, lim)
    assert res.profile.meta["method"] == LEAST_SNAP
    (spl,) = least_snap_pieces(plant, lim, (0.0, w0, 0.0, 0.0), (w1, 0.0, 0.0), T)
    ocp = min_jerk(plant, w0, w1, T, lim, warm=False, method="ocp")
    c_ocp = _snap_cost(ocp.ocp[-1])
    assert spl.cost() <= c_ocp * (1 + 2e-3), spl.cost() / c_ocp - 1
    tq = np.linspace(0.0, T, 801)
    assert np.max(np.abs(res.profile(tq).w_ref - ocp.profile(tq).w_ref)) < 1e-2 * abs(w1 - w0)


def test_the_fmu_flies_it_through_zero_rate(plant, lim, replay):
    w0, w1, T = -200 * DEG, 230 * DEG, 0.42
    res = min_jerk(plant, w0, w1, T, lim)
    prof = res.profile
    assert prof.meta["method"] == LEAST_SNAP
    x0 = [0.0, w0, float(steady_state(plant, w0, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=prof.t)
    dw = abs(w1 - w0)
    err = np.max(np.abs(rp.x[1] - prof.w_ref))
    assert err < 1e-5 * dw, err / dw
    assert np.max(np.abs(rp.x[2])) <= lim.i_max * (1 + 1e-4)


def test_it_refuses_what_no_motion_can_do(plant, lim):
    """A change the current limit cannot make in the time: every QP is infeasible, so None (the caller's
    lower bound refuses such a request before)."""
    assert least_snap_pieces(plant, lim, (0.0, 0.0, 0.0, 0.0), (300 * DEG, 0.0, 0.0), 0.15) is None


@pytest.mark.parametrize("j_max, w0, w1, T", [(20000 * DEG, 264.944 * DEG, -242.5 * DEG, 0.5707),
                                               (np.inf, -256.165 * DEG, 254.543 * DEG, 0.54996)])
def test_through_zero_rate_the_rounds_settle_within_the_limits_between_check_points(plant, P, replay, j_max, w0,
                                                                                      w1, T):
    """Two requests through zero rate, drawn like the random-start bench's (other seeds).  Under 20000
    deg/s^3, 265 -> -242.5 deg/s in 0.571 s: the rounds stalled at a change of 2.6e-5 of the acceleration
    peak (above ``A_TOL``) and the OCP took it, 84 s; now the stall ends the rounds.  Under the default
    limits, -256 -> 254.5 deg/s in 0.55 s: with every check point kept once settled (a mend tried for the
    first) the motion had 9.000012 A between two of the flip's check points and went to the OCP, 10 s.  The
    least-snap motion: within the current (hand inverse densely, 0.05 ms, to the final check's 1e-6) and the
    jerk limit, at the end values, above the unconstrained quintic's cost (a relaxation), flown by the FMU."""
    lim = Limits.from_plant(plant, j_max=j_max)
    res = min_jerk(plant, w0, w1, T, lim)
    prof = res.profile
    assert prof.meta["method"] == LEAST_SNAP and not res.ocp
    (spl,) = least_snap_pieces(plant, lim, (0.0, w0, 0.0, 0.0), (w1, 0.0, 0.0), T)
    assert spl.cost() > 720 * (w1 - w0) ** 2 / T**5
    t = np.linspace(0.0, T, int(T / 5e-5) + 1)
    ph, w, a, j = spl.at(t)
    i_d, v_d = hand_inverse(P, ph, w, a, j)
    assert np.max(np.abs(i_d)) <= lim.i_max * (1 + 1e-6) and np.max(np.abs(v_d)) <= lim.v_max
    assert np.max(np.abs(j)) <= lim.j_max * (1 + 1e-6)
    i_n = hand_inverse(P, prof.phi_ref, prof.w_ref, prof.a_ref, 0.0)[0]
    assert lim.i_max * (1 - 1e-3) <= np.max(np.abs(i_n)) <= lim.i_max * (1 + 1e-6)  # the current binds
    assert prof.w_ref[-1] == pytest.approx(w1, abs=1e-12 * abs(w1 - w0)) and abs(prof.a_ref[-1]) < 1e-8
    x0 = [0.0, w0, float(steady_state(plant, w0, 0.0).i[0])]
    rp = replay(prof, x0, t_eval=prof.t)
    assert np.max(np.abs(rp.x[1] - prof.w_ref)) < 1e-5 * abs(w1 - w0)
