"""The smoothed model the OCP runs on near zero rate (ratetable.profiles.flip), against hand values.

The replays of tests/profiles/test_replay.py check what matters (the real FMU meets the limits);
these check the pieces by hand: which parameters change, by how much, and the current margin from
the friction law of fmu/readme.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.profiles import Limits
from ratetable.profiles.flip import FLIP_INTERVALS, region, smoothed_plant, tightened
from ratetable.profiles.inverse import inverse_dynamics


def friction(P, w, w_eps, w_S):
    """The readme's bearing friction torque [N.m], typed by hand."""
    return -(P["c_v"] * w + (P["T_C"] + (P["T_S"] - P["T_C"]) * np.exp(-(w / w_S) ** 2)) * np.tanh(w / w_eps))


def test_smoothed_model_raises_only_the_low_speed_scales(plant):
    P = plant.params()
    lim = Limits.from_plant(plant, a_max=20.0, j_max=300.0)
    sm = smoothed_plant(plant, lim)
    # the smoothed flip takes FLIP_INTERVALS electrical time constants at a_max
    assert sm.w_min == pytest.approx(FLIP_INTERVALS * P["L"] / P["R"] * 20.0, rel=1e-2)
    changed = {k for k, v in sm.plant.params().items() if v != P[k]}
    assert changed == {"w_eps", "w_S"}
    assert sm.plant.param("w_eps") == sm.plant.param("w_S") == sm.w_min
    # the real current exceeds the smoothed one by at most the frictions' difference over kt
    w = np.linspace(-1.0, 1.0, 400001)
    hand = np.max(np.abs(friction(P, w, P["w_eps"], P["w_S"]) - friction(P, w, sm.w_min, sm.w_min))) / P["kt"]
    assert sm.di_max == pytest.approx(hand, rel=1e-3)
    assert tightened(lim, sm).i_max == pytest.approx(lim.i_max - hand, rel=1e-6)


def test_no_smoothing_when_the_scales_are_already_wide(plant):
    wide = plant.with_params({"w_eps": 1.0, "w_S": 1.0})
    assert smoothed_plant(wide, Limits.from_plant(wide, a_max=20.0)) is None


def test_only_intervals_near_zero_rate_are_compensated(plant):
    lim = Limits.from_plant(plant, a_max=20.0, j_max=300.0)
    sm = smoothed_plant(plant, lim)
    t = np.linspace(0.0, 0.2, 201)
    w = -2.0 + 20.0 * t  # through zero at t = 0.1 s
    phi = -2.0 * t + 10.0 * t**2
    inv = inverse_dynamics(sm.plant, phi, w, 20.0, 0.0)
    mask = region(plant, sm.plant, lim, np.vstack([phi, w, inv.i]), inv.v)
    t_mid = 0.5 * (t[1:] + t[:-1])
    # compensated: around the crossing, within a few w_min either side; elsewhere the models agree
    assert mask[np.abs(w[:-1]) < sm.w_min].all()
    assert not mask[np.abs(-2.0 + 20.0 * t_mid) > 10 * sm.w_min].any()


# --- the compensated motion (compensate, _motion) against the method it replaced -----------------------------
import casadi as ca  # noqa: E402

from ratetable.profiles import flip  # noqa: E402
from ratetable.profiles.refine import graded_rows, graded_times  # noqa: E402


def _through_zero(plant, sm):
    """Nodes (t, x, v) of a motion through zero rate on the smoothed model (its inverse: the OCP's kind of data)."""
    T, dw = 0.4, 2.0
    t = np.linspace(0.0, T, 401)
    s = t / T
    w = -dw / 2 + dw * (10 * s**3 - 15 * s**4 + 6 * s**5)
    a = dw / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
    j = dw / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    phi = -dw / 2 * t + dw * T * (2.5 * s**4 - 3 * s**5 + s**6)
    inv = inverse_dynamics(sm.plant, phi, w, a, j)
    return t, np.vstack([phi, w, inv.i]), inv.v


def _cvodes_motion(smooth, t, x, v, idx):
    """The method before: one CVODES run (rtol 1e-12) per interval from its start node, SAMPLES + 1 points."""
    xs, s, q = ca.SX.sym("x", 3), ca.SX.sym("s"), ca.SX.sym("q", 3 + len(smooth.p))
    ode = q[2] * smooth.f_v(xs, q[0] + (q[1] - q[0]) * s, q[3:])
    grid = np.linspace(0.0, 1.0, flip.SAMPLES + 1)
    integ = ca.integrator("ref", "cvodes", {"x": xs, "t": s, "p": q, "ode": ode}, 0.0, grid[1:],
                          {"abstol": 1e-14, "reltol": 1e-12})
    out = np.empty((3, idx.size, flip.SAMPLES + 1))
    for r, k in enumerate(idx):
        out[:, r, 0] = x[:, k]
        out[:, r, 1:] = np.array(integ(x0=x[:, k], p=np.r_[v[k], v[k + 1], t[k + 1] - t[k], smooth.p])["xf"])
    return out


def test_rk4_motion_matches_a_tight_cvodes_run(plant):
    lim = Limits.from_plant(plant, a_max=20.0, j_max=300.0)
    sm = smoothed_plant(plant, lim)
    t, x, v = _through_zero(plant, sm)
    idx = np.flatnonzero(region(plant, sm.plant, lim, x, v))
    assert 10 < idx.size < t.size - 1
    ts, X, D = flip._motion(sm.plant, t, x, v, idx)
    ref = _cvodes_motion(sm.plant, t, x, v, idx)
    corr = x[:, idx + 1] - ref[:, :, -1]  # the node mismatch both spread linearly over the interval
    ref += corr[:, :, None] * np.linspace(0.0, 1.0, flip.SAMPLES + 1)
    scale = np.max(np.abs(x), axis=1)[:, None, None]
    # stated tolerance: 1e-9 of each state's scale (measured 4e-10 on the bench's motions); the spread
    # correction (the nodes' own integration error) is far larger, so the method is not what limits the motion
    assert np.max(np.abs(X - ref) / scale) < 1e-9
    assert np.max(np.abs(corr)) > 1e3 * np.max(np.abs(X - ref))
    # the derivatives: the model's along the states plus the correction's slope (against a finite difference)
    fd = np.diff(ref, axis=2) / np.diff(ts, axis=1)[None]
    mid = 0.5 * (D[:, :, 1:] + D[:, :, :-1])
    assert np.max(np.abs(mid - fd) / np.max(np.abs(D), axis=(1, 2))[:, None, None]) < 1e-4


def test_graded_rows_are_graded_times_row_by_row_bit_for_bit():
    rng = np.random.default_rng(3)
    R, S = 60, 129
    ts = np.sort(rng.uniform(0, 1, (R, S)), axis=1) * rng.uniform(1e-4, 2e-3, (R, 1)) + rng.uniform(0, 1, (R, 1))
    # flat rows (the base density alone) and rows with a pulse as the friction flip gives
    rho = np.exp(-((ts - ts[:, 64:65]) / 2e-5) ** 2) * rng.choice([0.0, 1e4, 1e6, 1e7], (R, 1))
    base = 4.0 / (ts[:, -1] - ts[:, 0])
    rows, tn = graded_rows(ts, rho, base)
    counts = np.bincount(rows, minlength=R)
    assert counts.min() == 5 and counts.max() > 20
    for r in range(R):
        assert np.array_equal(tn[rows == r], graded_times(ts[r], rho[r], base[r]))


def test_compensated_nodes_are_those_of_the_row_by_row_loop(plant):
    # the loop compensate ran before (graded_times and the Hermite cubic per interval, then the nodes
    # assembled interval by interval), on the same motion: the same nodes and states, bit for bit
    lim = Limits.from_plant(plant, a_max=20.0, j_max=300.0)
    sm = smoothed_plant(plant, lim)
    t, x, v = _through_zero(plant, sm)
    tt, phi, w, a, vv, peaks = flip.compensate(plant, sm, lim, t, x, v, "test")
    mask = region(plant, sm.plant, lim, x, v)
    idx = np.flatnonzero(mask)
    ts, xs, dxs = flip._motion(sm.plant, t, x, v, idx)
    from ratetable.profiles.refine import flip_density

    j_nodes = np.asarray(flip.mapped(sm.plant.jerk, t.size)(x, v[None, :], sm.plant.p)).ravel()
    a_nodes = np.asarray(flip.mapped(sm.plant.accel, t.size)(x, sm.plant.p)).ravel()
    eps = flip.FLIP_JERK_FRACTION * flip._scales(lim, a_nodes, j_nodes)[1]
    rho = flip_density(plant, xs[0].ravel(), xs[1].ravel(), dxs[1].ravel(), eps).reshape(ts.shape)
    t_out, x_out = [t[:1]], [x[:, :1]]
    for r, k in enumerate(idx):
        tn = graded_times(ts[r], rho[r], flip.BASE_NODES / (t[k + 1] - t[k]))[1:-1]
        jj = np.clip(np.searchsorted(ts[r], tn, side="right") - 1, 0, ts.shape[1] - 2)
        t_out.append(tn)
        x_out.append(flip._hermite(tn, ts[r, jj], ts[r, jj + 1], xs[:, r, jj], xs[:, r, jj + 1], dxs[:, r, jj],
                                   dxs[:, r, jj + 1]))
        t_out.append(t[k + 1:k + 2])
        x_out.append(x[:, k + 1:k + 2])
    # the uncompensated nodes between, in order
    ref_t = np.concatenate([t] + t_out)
    ref_x = np.hstack([x] + x_out)
    _, first = np.unique(ref_t, return_index=True)
    assert np.array_equal(tt, ref_t[first])
    assert np.array_equal(np.vstack([phi, w]), ref_x[:2, first])
    assert tt.size > t.size + 3 * idx.size
