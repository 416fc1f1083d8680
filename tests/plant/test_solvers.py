"""Solvers against scipy on the hand-written ODE; zero-order hold exactly at step boundaries."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ratetable.plant import Plant
from _support import physics

DT = 1e-3


def _reference(params, v_of_t, t_end, switch_times, rtol=1e-12):
    """solve_ivp of the hand-written ODE, restarted at every input change."""
    edges = [0.0, *switch_times, t_end]
    x = np.zeros(3)
    for a, b in zip(edges[:-1], edges[1:]):
        u = {"v_cmd": v_of_t(a), "tau_dist": 0.0}
        x = solve_ivp(lambda _t, z: physics.rhs(z, u, params), (a, b), x, method="DOP853",
                      rtol=rtol, atol=1e-16).y[:, -1]
    return x


def test_c_and_python_rk4_do_the_same_arithmetic(table_fmu):
    xs = []
    for backend in ("c", "python"):
        with Plant(table_fmu, solver="rk4", backend=backend, max_step=2.5e-4) as p:
            for k in range(80):
                p.set_inputs(v_cmd=3.0 * np.cos(30 * k * DT), tau_dist=0.01)
                p.step(DT)
            xs.append(p.x)
    np.testing.assert_allclose(xs[0], xs[1], rtol=1e-14, atol=0)


def test_input_change_takes_effect_exactly_at_the_step_boundary(table_fmu):
    """v_cmd: 0 V, then 2 V from step k = 37 on (t = 37 ms), CVode at tight tolerance."""
    k_switch, n = 37, 60
    t_sw = k_switch * DT
    with Plant(table_fmu, solver="cvode", rtol=1e-12, atol=1e-15) as p, \
            Plant(table_fmu, solver="cvode", rtol=1e-12, atol=1e-15) as q:
        params = p.parameters
        for k in range(n):
            if k == k_switch:
                x_before = p.x
                p.set_inputs(v_cmd=2.0)
                # setting an input does not move the state...
                np.testing.assert_array_equal(p.x, x_before)
                # ...and up to the boundary the run equals one without the change
                np.testing.assert_array_equal(p.x, q.x)
            p.step(DT)
            q.step(DT)
        x_end = p.x
        assert not np.array_equal(p.x, q.x)
    v = lambda t: 2.0 if t >= t_sw else 0.0  # noqa: E731
    x_ref = _reference(params, v, n * DT, [t_sw])
    err = np.abs(x_end - x_ref) / np.abs(x_ref)
    assert err.max() < 1e-8
    # a switch a tenth of a step early or late is clearly distinguishable
    for shift in (-0.1 * DT, 0.1 * DT):
        x_shift = _reference(params, lambda t: 2.0 if t >= t_sw + shift else 0.0, n * DT, [t_sw + shift])
        assert (np.abs(x_shift - x_ref) / np.abs(x_ref)).max() > 1e3 * err.max()


def test_noise_inputs_appear_in_the_outputs_read_right_after(table_fmu):
    with Plant(table_fmu) as p:
        p.set_inputs(v_cmd=1.0)
        for _ in range(10):
            p.step(DT)
        y0 = p.outputs()
        p.set_inputs(n_enc=3e-6, n_gyro=-2e-5, n_at=1e-4, n_ac=-1e-4)
        y1 = p.outputs()
    assert y1["enc_phi"] - y0["enc_phi"] == pytest.approx(3e-6, rel=1e-9)
    assert y1["gyro_w"] - y0["gyro_w"] == pytest.approx(-2e-5, rel=1e-9)
    assert y1["acc_t"] - y0["acc_t"] == pytest.approx(1e-4, rel=1e-9)
    assert y1["acc_c"] - y0["acc_c"] == pytest.approx(-1e-4, rel=1e-9)
    assert y1["phi"] == y0["phi"] and y1["w"] == y0["w"]


@pytest.mark.parametrize("solver,tol", [("cvode", 1e-8), ("rk4", 2.5e-7)])
def test_open_loop_voltage_steps_match_scipy(table_fmu, solver, tol):
    """Steps of 0, 5, -3, 1 V every 25 ms, 100 ms in all.

    RK4 tolerance (was 1e-5): measured 8.4e-8 at max_step 2.5e-4 s (h / (L/R) = 0.25); 3x that for
    libm/compiler differences.  The error of an order-4 method scales as h^4, so a regression to
    twice the step (16x) or to a lower-order scheme fails, where 1e-5 let a 100x regression pass.
    CVODE (rtol 1e-11): measured 4.7e-10; 1e-8 is 100 x rtol, CVODE's usual global-error scale.
    """
    levels = [0.0, 5.0, -3.0, 1.0]
    v = lambda t: levels[min(int(round(t / DT)) // 25, 3)]  # noqa: E731
    with Plant(table_fmu, solver=solver, rtol=1e-11, atol=1e-15, max_step=2.5e-4) as p:
        params = p.parameters
        for k in range(100):
            p.set_inputs(v_cmd=v(k * DT))
            p.step(DT)
        x = p.x
    x_ref = _reference(params, v, 0.1, [0.025, 0.05, 0.075])
    assert (np.abs(x - x_ref) / np.abs(x_ref)).max() < tol
