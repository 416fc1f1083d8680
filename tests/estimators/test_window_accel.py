"""The window estimator's bounded-acceleration motion model (``accel_max``, ``[fusion] window_accel_max``).

* A bound 10 x above the largest acceleration of the unbounded solution leaves the solution as it is, to
  IPOPT's tolerance (objective within 1e-7 nats, rates and the identified gyro term ``b + s w`` within
  1e-6 gyro noise s.d., the accelerometer bias within 1e-6 of its bound), batch and streaming.
* An active bound (0.3 x that largest acceleration, on 5-sample windows) holds at every sample to 1e-9
  relative, is reached, and the product's objective is the constrained optimum: the window's negative
  log-likelihood typed by hand (``test_window._nll_by_hand``) minimised over the two first angles and
  the accelerations in ``[-a_max, a_max]`` (the angles built forward from them: the bound a box) and the
  parameters in their bounds, by L-BFGS-B from 30 random starts; the product's objective is within
  1e-6 nats of the best start's and its rates within 0.05 gyro noise s.d. of it.
* ``accel_max`` and ``[fusion] window_accel_max`` refuse non-positive and non-finite values, naming them;
  the key reaches the estimator the composition root builds, summary.json names it and ``ratetable
  replay`` reproduces ``w_est`` bit for bit from the run's config.toml.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from ratetable.errors import ConfigError
from ratetable.estimators import EncoderRate, GyroRate, TangentialRate
from ratetable.estimators.window import WindowModel, WindowRateEstimator, window_ml
from ratetable.sensors import ENCODER_03, ENCODER_5, MEMS_GYRO, SERVO_ACCELEROMETER, SensorSuite
from ratetable.units import DEG
from tests.estimators.test_window import R_ACC, _frames, _nll_by_hand, _window_data

T, N, Q = 1e-3, 5, 1e-2
SG = MEMS_GYRO.noise_sigma(T)
D = np.array([MEMS_GYRO.bias_bound, MEMS_GYRO.sf_bound, SERVO_ACCELEROMETER.bias_bound])


def _case(seed, phi0_deg):
    suite = SensorSuite(gyro=MEMS_GYRO, encoder=ENCODER_03, T0=T, long_time=False)
    frames, _ = _frames(suite, seed, phi0_deg * DEG, 1.0 * DEG, N)
    sensors = [EncoderRate(ENCODER_03, T), GyroRate(MEMS_GYRO, T), TangentialRate(SERVO_ACCELEROMETER, T, R_ACC)]
    return frames, sensors


def _x_phys(sol):
    """The product's solution as the hand likelihood's unknowns: phi[-1 .. n] (ghosts from its rate and
    acceleration at the ends) and (b, s, c)."""
    n = len(sol.phi)
    return np.concatenate([[sol.phi[0] - T * sol.w[0]], sol.phi,
                           [2 * sol.phi[n - 1] - sol.phi[n - 2] + T**2 * sol.a[n - 1]],
                           [sol.params["b_gyro"], sol.params["s_gyro"], sol.params["c_tangential"]]])


@pytest.mark.parametrize("seed, phi0_deg", [(1, 20.0), (2, 90.0), (3, 200.0)])
def test_a_loose_bound_leaves_the_solution_unchanged(seed, phi0_deg):
    frames, sensors = _case(seed, phi0_deg)
    free = window_ml(frames, sensors, T0=T, accel_psd=Q)
    a_max = 10 * float(np.max(np.abs(free.a)))
    bnd = window_ml(frames, sensors, T0=T, accel_psd=Q, accel_max=a_max)
    assert free.status == bnd.status == "Solve_Succeeded"
    assert abs(bnd.nll - free.nll) < 1e-7, bnd.nll - free.nll
    assert np.max(np.abs(bnd.w - free.w)) < 1e-6 * SG
    # at this constant rate only b + s w is identified (test_window): b and s alone may slide along the ridge
    bsw = [s.params["b_gyro"] + s.params["s_gyro"] * s.w.mean() for s in (free, bnd)]
    assert abs(bsw[1] - bsw[0]) < 1e-6 * SG, (bsw[1] - bsw[0]) / SG
    assert abs(bnd.params["c_tangential"] - free.params["c_tangential"]) < 1e-6 * D[2]


def test_a_loose_bound_leaves_the_streaming_rate_unchanged():
    suite = SensorSuite(gyro=MEMS_GYRO, encoder=ENCODER_5, T0=T, long_time=False)
    frames, _ = _frames(suite, 7, 0.4, 0.5 * DEG, 40)
    sensors = [EncoderRate(ENCODER_5, T), GyroRate(MEMS_GYRO, T)]
    free = WindowRateEstimator(sensors, T0=T, every=10)
    w_free = np.array([free.update(f).w for f in frames])
    a_max = 10 * max(float(np.max(np.abs(free.last_solution.a))), 1e-3)
    bnd = WindowRateEstimator(sensors, T0=T, every=10, accel_max=a_max)
    w_bnd = np.array([bnd.update(f).w for f in frames])
    assert bnd.solves == free.solves == 4 and bnd.failed == free.failed == 0
    assert bnd.stats()["accel_max"] == a_max and free.stats()["accel_max"] is None
    assert np.max(np.abs(w_bnd - w_free)) < 1e-6 * SG, np.max(np.abs(w_bnd - w_free)) / SG


@pytest.mark.parametrize("seed, phi0_deg", [(1, 20.0), (2, 90.0), (3, 200.0)])
def test_an_active_bound_holds_and_is_the_constrained_optimum(seed, phi0_deg):
    frames, sensors = _case(seed, phi0_deg)
    free = window_ml(frames, sensors, T0=T, accel_psd=Q)
    a_max = 0.3 * float(np.max(np.abs(free.a)))
    sol = window_ml(frames, sensors, T0=T, accel_psd=Q, accel_max=a_max)
    assert sol.status == "Solve_Succeeded"
    x_prod = _x_phys(sol)
    a_prod = (x_prod[2:N + 2] - 2 * x_prod[1:N + 1] + x_prod[:N]) / T**2
    # the same accelerations from the absolute angles (~3.5 rad: a few ulps / T^2 of roundoff)
    assert np.allclose(a_prod, sol.a, rtol=0, atol=8 * np.finfo(float).eps * np.max(np.abs(sol.phi)) / T**2)
    assert np.max(np.abs(sol.a)) <= a_max * (1 + 1e-9), np.max(np.abs(sol.a)) / a_max - 1
    assert np.max(np.abs(sol.a)) >= a_max * (1 - 1e-6)  # the bound is reached: the test tests something
    data = _window_data(frames, ENCODER_03)
    f_prod = _nll_by_hand(x_prod, T, Q, data, MEMS_GYRO, SERVO_ACCELEROMETER)[0]
    assert f_prod > _nll_by_hand(_x_phys(free), T, Q, data, MEMS_GYRO, SERVO_ACCELEROMETER)[0] + 1e-2

    # brute force, its own formulation: the unknowns are the two first angles (about the readings, in
    # encoder s.d.), the accelerations over the bound alpha[k] = a[k] / a_max and the parameters over theirs,
    # the angles built forward, phi[k+1] = 2 phi[k] - phi[k-1] + T^2 a_max alpha[k]: the bound is a box,
    # held exactly by L-BFGS-B (SLSQP on the angles with linear constraints stopped at "positive directional
    # derivative" ~1e-7 outside the bound on this conditioning)
    z = data[0]
    se = math.sqrt(ENCODER_03.error_law().var())
    p0 = np.zeros(N + 2)
    L = np.zeros((N + 2, N + 2))  # phi = p0 + L @ y[: N + 2], y = (u[-1], u[0], alpha[0 .. n-1])
    p0[0], p0[1] = z[0] - (z[1] - z[0]), z[0]
    L[0, 0] = L[1, 1] = se
    for k in range(N):
        p0[k + 2] = 2 * p0[k + 1] - p0[k]
        L[k + 2] = 2 * L[k + 1] - L[k]
        L[k + 2, 2 + k] += T**2 * a_max

    def phys(y):
        return np.concatenate([p0 + L @ y[: N + 2], D * y[N + 2:]])

    def obj(y):
        f, g = _nll_by_hand(phys(y), T, Q, data, MEMS_GYRO, SERVO_ACCELEROMETER)
        return f, np.concatenate([L.T @ g[: N + 2], D * g[N + 2:]])

    y1 = np.random.default_rng(0).uniform(-1, 1, N + 5)
    # central differences, steps well above the roundoff of the ~3.5 rad angles (T^2 a_max ~ 4e-9 rad)
    h = np.concatenate([[1e-4] * 2, [1e-3] * N, [1e-6] * 3])
    num = np.array([(obj(y1 + hk * e)[0] - obj(y1 - hk * e)[0]) / (2 * hk) for hk, e in zip(h, np.eye(N + 5))])
    assert np.allclose(num, obj(y1)[1], rtol=1e-4, atol=1e-4 * np.abs(num).max())
    bounds = [(None, None)] * 2 + [(-1, 1)] * (N + 3)
    rng = np.random.default_rng(100 + seed)
    best = None
    for _ in range(30):
        y0 = np.concatenate([rng.uniform(-4, 4, 2), rng.uniform(-1, 1, N + 3)])
        r = minimize(obj, y0, jac=True, method="L-BFGS-B", bounds=bounds,
                     options={"maxiter": 5000, "ftol": 1e-15, "gtol": 1e-10})
        if best is None or r.fun < best.fun:
            best = r
    assert best is not None
    assert f_prod <= best.fun + 1e-6, (f_prod, best.fun)
    xb = phys(best.x)
    wb = (xb[1:N + 1] - xb[:N]) / T
    assert np.max(np.abs(wb - sol.w)) < 0.05 * SG, (wb - sol.w) / SG


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, True])
def test_accel_max_is_checked(bad):
    sensors = [EncoderRate(ENCODER_5, T), GyroRate(MEMS_GYRO, T)]
    with pytest.raises(ConfigError, match="accel_max must be finite and > 0"):
        WindowModel(sensors, T0=T, accel_max=bad)
    with pytest.raises(ConfigError, match="accel_max must be finite and > 0"):
        WindowRateEstimator(sensors, T0=T, accel_max=bad)


@pytest.mark.parametrize("value, got", [("0.0", "0.0"), ("-2.5", "-2.5"), ("inf", "inf"), ("nan", "nan"),
                                        ('"1"', "'1'")])
def test_config_key_is_checked(value, got):
    import re
    import tomllib

    from ratetable.config.schema import validate

    with pytest.raises(ConfigError, match=r"^run\.toml: \[fusion\] window_accel_max: must .*got " + re.escape(got)):
        validate(tomllib.loads(f"[fusion]\nwindow_accel_max = {value}\n"), source="run.toml")


def test_config_key_reaches_the_estimator(table_fmu):
    """``[fusion] window_accel_max`` [rad/s^2] is the built estimator's bound (absent: none)."""
    import tomllib

    from ratetable.compose import build_run
    from ratetable.config.schema import validate

    body = ('[loop]\nfeedback = "w_est"\n[fusion]\nestimator = "window"\n{}'
            '[reference]\nsegments = [{{rate_dps = 1.0, duration = 0.3}}]\n')
    for line, want in (("window_accel_max = 2.5\n", 2.5), ("", None)):
        cfg = validate(tomllib.loads(body.format(line)), source="run.toml")
        run = build_run(cfg, fmu_path=table_fmu)
        try:
            assert run.estimator.model.accel_max == want
        finally:
            run.source.close()


def test_run_with_the_bound_names_it_and_replays(tmp_path, capsys):
    """``ratetable run`` with ``window_accel_max``: summary.json's ``fusion`` names the bound, and ``ratetable
    replay`` (which rebuilds the estimator from the run's resolved config.toml) gives ``w_est`` bit for bit."""
    import json

    from ratetable.cli import main
    from tests.cli.test_run_fused import CONFIG, only_run_dir

    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text(CONFIG.format(method="pm").replace('method = "pm"',
                                                           'estimator = "window"\nwindow_accel_max = 1.0'))
    out = tmp_path / "runs"
    assert main(["run", str(cfg_file), "--out", str(out), "--no-progress"]) == 0
    run_dir = only_run_dir(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["fusion"]["accel_max"] == 1.0 and summary["fusion"]["failed_solves"] == 0
    import tomllib

    assert tomllib.loads((run_dir / "config.toml").read_text())["fusion"]["window_accel_max"] == 1.0
    capsys.readouterr()
    assert main(["replay", str(run_dir), "--out", str(tmp_path / "replay"), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "w_est:" in printed and "bit-identical" in printed
