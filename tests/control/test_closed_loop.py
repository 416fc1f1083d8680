"""Designed controllers in the closed loop with the FMU (LoopRunner, RK4, noise-free sensors).

Small-step test.  The table is ramped to w0 = 0.5 rad/s and held; at t = 1 s
the reference steps by dw = 1e-3 rad/s.  The response to the step is the
difference of this run and the same run without the step (the ramp
transient, friction at w0 and the cogging ripple itself cancel), compared
over 0.3 s (> 30 closed-loop time constants at 20 Hz) with the step
response of the discrete closed loop ``Design.closed_loop`` times dw.  The
feed-forward is off: the linear closed loop models the feedback path only
(the model feed-forward adds its own path d v_ff / d w_ref).

* Cogging off (``T_cog = 0`` in the model and the FMU): what remains is RK4
  (4 substeps per period on the 1 ms electrical pole, local error
  ~(h lambda)^5 / 120 ~ 1e-5 relative) and second-order terms, which vanish
  here (friction is linear at w0: Stribeck term exp(-(w0/w_S)^2) = 0,
  tanh(w0/w_eps) = 1).  Tolerance 1e-5 dw.
* Cogging on (defaults): the two runs' angles drift apart by dw t, and the
  cogging stiffness (<= sum_k k N_cog T_cog[k] = 0.38 N.m/rad) turns that
  into a torque difference ~0.38 dw t, at the ripple frequency N_cog w0 =
  16 rad/s, where the loop's torque-to-rate gain is |w/tau| ~ 0.011
  (rad/s)/(N.m) (s / (J s^2 + kt/R (kp s + ki)) at the 20 Hz PI).  After
  0.3 s that is ~1.3e-3 dw: an LTV effect the frozen linearisation cannot
  contain.  Tolerance 2e-3 dw.
"""

from __future__ import annotations

from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

from ratetable.control import (LQRController, ModelPIController, PIDController, PositionPIController, design,
                               design_lqr, design_pi, linearise)
from ratetable.control.design import lqr_state_space, pi_state_space
from ratetable.loop import Controller, LoopRunner
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable

DT = 1e-3
W0, DW, T_STEP = 0.5, 1e-3, 1.0
BW = 20.0


def ramp(t):
    return W0 * min(t / 0.5, 1.0)


def stepped(t):
    return ramp(t) + (DW if t >= T_STEP - 1e-12 else 0.0)


NO_COG = {"T_cog[1]": 0.0, "T_cog[2]": 0.0, "T_cog[3]": 0.0}


@pytest.fixture(scope="module")
def plant(table_fmu):
    with Plant(table_fmu) as p:
        yield p


@pytest.fixture(scope="module")
def lin():
    return linearise(W0, 0.0)


def _design(lin, name):
    if name == "pi-rate":
        return design_pi(lin, DT, bandwidth_hz=BW, feedback="w")
    if name == "pi-position":
        return design_pi(lin, DT, bandwidth_hz=BW, feedback="w", angle_feedback="phi", mode="position")
    if name == "pid-rate":
        return design_pi(lin, DT, bandwidth_hz=BW, feedback="w", td_ratio=0.5)
    return design_lqr(lin, DT, bandwidth_hz=BW, feedback="w")


@pytest.mark.parametrize("cogging, tol", [(False, 1e-5), (True, 2e-3)])
@pytest.mark.parametrize("name", ["pi-rate", "pi-position", "pid-rate", "lqr-rate"])
def test_fmu_small_step_matches_linear_discrete_prediction(table_fmu, name, cogging, tol):
    params = {} if cogging else NO_COG
    d = _design(linearise(W0, 0.0, params), name)
    with Plant(table_fmu, parameters=params) as p:
        runs = [LoopRunner(FmuTable(p), d.controller(ref, feedforward="none", params=params)).run(T_STEP + 0.3)
                for ref in (ramp, stepped)]
    k0 = int(round(T_STEP / DT))
    y = (runs[1].signals["w"] - runs[0].signals["w"])[k0:]
    pred = ct.step_response(d.closed_loop, T=np.arange(y.size) * DT).outputs.ravel() * DW
    err = float(np.abs(y - pred).max())
    assert err < tol * DW, f"{name}: max |FMU - linear| = {err / DW:.3g} dw"
    # the step did happen and settled (the comparison is not of two zeros)
    assert y[-1] == pytest.approx(DW, rel=2e-3)


def _dist(t):
    return 0.05 if t >= 0.8 else 0.0


def test_lqr_integral_action_removes_steady_error_under_constant_torque(plant, lin):
    d = design_lqr(lin, DT, bandwidth_hz=BW, feedback="w")
    assert d.analysis.stable
    rec = LoopRunner(FmuTable(plant, tau_dist=_dist), d.controller(ramp, feedforward="model")).run(2.4)
    t, e = rec.signals["t"], rec.signals["w"] - rec.signals["w_ref"]
    peak = np.abs(e[(t > 0.8) & (t < 1.2)]).max()
    steady = abs(e[t >= 2.0].mean())
    # the mean over 0.4 s of the cogging ripple (amplitude ~5e-6 rad/s, period 2 pi / (N_cog w0) = 0.39 s)
    # is < 1.5e-6 rad/s; a proportional-only loop would keep tau R / (kt k_w) ~ 1e-3 rad/s
    assert steady < 5e-6
    assert peak > 100 * 5e-6


def _angle_error(rec):
    # the controller's reference angle: phi(0) + sum_{j<k} dt w_ref_j (phi(0) = 0)
    w_ref = rec.signals["w_ref"]
    phi_ref = np.concatenate([[0.0], np.cumsum(w_ref[:-1]) * DT])
    return phi_ref - rec.signals["phi"]


def test_position_pi_holds_the_predicted_angle_error_under_constant_torque(plant, lin):
    """Steady state: ki (phi_ref - phi) supplies the extra voltage R tau / kt that cancels tau."""
    d = design_pi(lin, DT, bandwidth_hz=BW, feedback="w", angle_feedback="phi", mode="position")
    rec = LoopRunner(FmuTable(plant, tau_dist=_dist), d.controller(ramp, feedforward="model")).run(2.4)
    t = rec.signals["t"]
    e_phi = _angle_error(rec)[t >= 2.0].mean()
    p = lin.params
    predicted = -p["R"] * 0.05 / (p["kt"] * d.gains["ki"])
    # cogging ripple of the angle error ~ 5e-6 / 16 rad = 3e-7 rad, 1 % of the prediction
    assert e_phi == pytest.approx(predicted, rel=2e-2)
    # the rate is still exactly on reference on average
    assert abs((rec.signals["w"] - rec.signals["w_ref"])[t >= 2.0].mean()) < 5e-6


def test_lqr_position_mode_keeps_the_angle_in_step(plant, lin):
    d = design_lqr(lin, DT, bandwidth_hz=BW, feedback="w", angle_feedback="phi", mode="position")
    rec = LoopRunner(FmuTable(plant, tau_dist=_dist), d.controller(ramp, feedforward="model")).run(2.4)
    t = rec.signals["t"]
    e = _angle_error(rec)
    peak = np.abs(e[(t > 0.8) & (t < 1.6)]).max()
    assert abs(e[t >= 2.0].mean()) < 1e-2 * peak


def _random_measurements(n, rng):
    return [{"w": rng.normal(), "phi": rng.normal(), "i_motor": rng.normal()} for _ in range(n)]


@pytest.mark.parametrize("kind, mode", [("pi", "rate"), ("pi", "position"), ("pid", "rate"), ("pid", "position"),
                                        ("lqr", "rate"), ("lqr", "position")])
def test_runtime_law_is_the_analysed_state_space(kind, mode):
    """Unclamped and without feed-forward, each controller's output equals its design state space."""
    rng = np.random.default_rng(3)
    n = 200
    ms = _random_measurements(n, rng)
    r = rng.normal(size=n)
    ref = lambda t: float(r[int(round(t / DT))])  # noqa: E731
    if kind == "pi":
        kp, ki = 40.0, 900.0
        cls = ModelPIController if mode == "rate" else PositionPIController
        c = cls(ref, DT, kp=kp, ki=ki, v_limit=1e9, feedback="w", angle_feedback="phi", feedforward="none")
        K = pi_state_space(kp, ki, DT, mode)
        ys = ["w"] if mode == "rate" else ["w", "phi"]
    elif kind == "pid":
        kp, ki, kd, tf = 40.0, 900.0, 0.3, 4e-4
        cw = 0.7  # a reference weight strictly between the two extremes exercises both paths
        c = PIDController(ref, DT, mode=mode, kp=kp, ki=ki, kd=kd, t_filter=tf, d_weight=cw, v_limit=1e9,
                          feedback="w", angle_feedback="phi", feedforward="none")
        K = pi_state_space(kp, ki, DT, mode, kd, tf, cw)
        ys = ["w"] if mode == "rate" else ["w", "phi"]
    else:
        gains = dict(k_w=60.0, k_i=0.2, k_z=1500.0) if mode == "rate" else dict(k_phi=2000.0, k_w=50.0, k_i=0.2,
                                                                                k_z=3e4)
        c = LQRController(ref, DT, mode=mode, v_limit=1e9, feedback="w", angle_feedback="phi", feedforward="none",
                          **gains)
        Kv = [gains[k] for k in (("k_w", "k_i", "k_z") if mode == "rate" else ("k_phi", "k_w", "k_i", "k_z"))]
        K = lqr_state_space(Kv, np.ones(len(Kv) - 1), DT, mode)
        ys = ["w", "i_motor"] if mode == "rate" else ["phi", "w", "i_motor"]
    assert isinstance(c, Controller) and c.dt == DT  # the loop's protocol
    c.reset()
    v = np.array([c.update(k * DT, ms[k]) for k in range(n)])
    U = np.array([[r[k]] + [ms[k][y] for y in ys] for k in range(n)]).T
    # the position laws synchronise phi_ref to the first measured angle: the state space starts there
    x0 = np.zeros(K.nstates)
    if mode == "position":
        x0[0] = ms[0]["phi"]
    if kind == "pid":
        x0[2] = ms[0]["w"] - cw * r[0]  # u_{-1} = u_0: no derivative kick at the first sample
    ref_v = ct.forced_response(K, T=np.arange(n) * DT, U=U, X0=x0).outputs.ravel()
    np.testing.assert_allclose(v, ref_v, rtol=1e-9, atol=1e-9 * np.abs(ref_v).max())


def test_feedback_selection_gyro_and_fused_rate(table_fmu, lin):
    """The loop regulates the fed-back signal: a gyro with scale factor M_g holds w = w_ref / M_g;
    a fused rate w_est equal to the true rate reproduces true-rate feedback exactly."""
    m_g = 1.01
    runs = {}
    with Plant(table_fmu, parameters={"M_g": m_g}) as p:
        for fb in ("w", "gyro_w", "w_est"):
            d = design_pi(lin, DT, bandwidth_hz=BW, feedback=fb)
            # a streaming estimator (ratetable.estimators.stream) whose estimate is the true rate
            est = SimpleNamespace(update=lambda m: SimpleNamespace(w=m["w"])) if fb == "w_est" else None
            runs[fb] = LoopRunner(FmuTable(p), d.controller(ramp, feedforward="model"), estimator=est).run(1.2)
    t = runs["w"].signals["t"]
    late = t >= 0.9
    assert runs["w"].signals["w"][late].mean() == pytest.approx(W0, rel=1e-5)
    assert runs["gyro_w"].signals["w"][late].mean() == pytest.approx(W0 / m_g, rel=1e-5)
    np.testing.assert_array_equal(runs["w_est"].signals["w"], runs["w"].signals["w"])


@pytest.mark.parametrize("kind, mode", [("pi", "position"), ("pid", "rate"), ("lqr", "rate"), ("lqr", "position")])
def test_anti_windup_limits_the_overshoot_of_a_saturating_step(table_fmu, kind, mode):
    """A 0 -> 4 rad/s step saturates the 45 V clamp (~0.15 s at the 9.2 A current limit).

    With back-calculation (t_track = 50 ms) the overshoot is less than half of what the same
    law gives with the back-calculation switched off (t_track = 1e6 s: the integrating state,
    or the reference angle, winds up), and the rate settles on the reference.
    """
    d = design(kind, rate=2.0, bandwidth_hz=BW, mode=mode, feedback="w")
    ref = lambda t: 0.0 if t < 0.05 else 4.0  # noqa: E731
    over = {}
    with Plant(table_fmu) as p:
        for tt in (0.05, 1e6):
            rec = LoopRunner(FmuTable(p), d.controller(ref, feedforward="model", t_track=tt)).run(1.5)
            w = rec.signals["w"]
            assert np.abs(rec.signals["v_cmd"]).max() == pytest.approx(45.0)  # it did saturate
            over[tt] = w.max() / 4.0 - 1.0
            if tt == 0.05:
                assert w[-1] == pytest.approx(4.0, rel=1e-4)
    assert over[0.05] < 0.5 * over[1e6], over
