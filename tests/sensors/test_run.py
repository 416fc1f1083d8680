"""Virtual sensor runs: reproducibility, per-step == batch, stated laws, FMU names."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from ratetable.sensors import (
    ENCODER_03,
    NOISE_INPUTS,
    TACTICAL_GYRO,
    AccelerometerGrade,
    GyroGrade,
    SensorRun,
    SensorSuite,
    dA0,
)
from ratetable.errors import ConfigError
from ratetable.sensors.run import BLOCK
from ratetable.units import ARCSEC, DEG

FMU_PARAMS = {"b_g", "M_g", "mis_g", "b_t", "M_t", "K_t", "b_c", "M_c", "K_c"} | {
    f"enc_{c}[{k}]" for c in "AB" for k in range(1, 5)
}


def test_params_and_noise_names_match_the_fmu_interface():
    run = SensorRun(seed=1)
    assert set(run.params) == FMU_PARAMS
    assert set(run.noise(0, 0.0)) == set(NOISE_INPUTS) == {"n_enc", "n_gyro", "n_at", "n_ac"}
    assert set(run.noise_batch(5, phi=0.0)) == set(NOISE_INPUTS)


def test_same_seed_same_run_whatever_else_draws():
    a = SensorRun(seed=42)
    np.random.default_rng(0).random(1000)  # other consumers of randomness
    np.random.seed(5)
    b = SensorRun(seed=np.random.SeedSequence(42))
    assert a.params == b.params
    phi = np.linspace(0, 7, 3000)
    na, nb = a.noise_batch(3000, phi=phi), b.noise_batch(3000, phi=phi)
    for k in NOISE_INPUTS:
        np.testing.assert_array_equal(na[k], nb[k])
    assert SensorRun(seed=43).params != a.params


def test_per_step_equals_batch_in_any_order():
    run = SensorRun(seed=7)
    n = BLOCK + 100  # spans a block boundary
    phi = np.linspace(0.0, 3.0, n)
    batch = SensorRun(seed=7).noise_batch(n, phi=phi)
    order = np.random.default_rng(1).permutation(n)[:400]
    for k in order:
        step = run.noise(int(k), float(phi[k]))
        for name in NOISE_INPUTS:
            assert step[name] == batch[name][k]
    part = SensorRun(seed=7).noise_batch(100, start=BLOCK - 30, phi=phi[BLOCK - 30 : BLOCK + 70])
    for name in NOISE_INPUTS:
        np.testing.assert_array_equal(part[name], batch[name][BLOCK - 30 : BLOCK + 70])


def test_a_sensor_stream_does_not_depend_on_the_other_sensors():
    base = SensorSuite()
    other = dataclasses.replace(base, gyro=TACTICAL_GYRO)
    a, b = SensorRun(base, seed=3), SensorRun(other, seed=3)
    for name in ("b_t", "M_t", "b_c", "M_c"):
        assert a.params[name] == b.params[name]
    np.testing.assert_array_equal(a.noise_batch(100)["n_at"], b.noise_batch(100)["n_at"])
    # different roles with the same grade draw differently
    assert a.params["b_t"] != a.params["b_c"]


def test_gyro_error_across_runs_follows_the_stated_uniform_normal_law():
    # grade with d comparable to sigma so the law is far from normal
    grade = GyroGrade("test", bias_bound=5e-5, arw=1e-5 * math.sqrt(1e-3), sf_bound=1e-4)
    suite = SensorSuite(gyro=grade, T0=1e-3)
    law = grade.error_law(suite.T0)
    runs = [SensorRun(suite, seed=s) for s in range(1500)]
    err = np.array([r.params["b_g"] + r.noise(0, 0.0)["n_gyro"] for r in runs])
    assert stats.kstest(err, law.cdf).pvalue > 1e-3
    # and is not normal: excess kurtosis of the law is -2 d^4 / 15 / var^2 = -0.957, s.e. sqrt(24/n)
    k_law = -2 * grade.bias_bound**4 / 15 / law.var() ** 2
    assert stats.kurtosis(err) == pytest.approx(k_law, abs=4 * math.sqrt(24 / err.size))
    assert k_law < -0.9
    dm = np.array([r.params["M_g"] - 1 for r in runs])
    assert stats.kstest(dm, stats.uniform(-1e-4, 2e-4).cdf).pvalue > 1e-3


def test_within_run_noise_is_white_gaussian_with_the_stated_sigma():
    acc = AccelerometerGrade("test", bias_bound=1e-4, noise_rw=3e-6)
    suite = SensorSuite(acc_t=acc, T0=2e-3)
    n = SensorRun(suite, seed=11).noise_batch(50_000)["n_at"]
    sigma = acc.noise_sigma(2e-3)
    assert np.std(n) == pytest.approx(sigma, rel=0.02)
    assert stats.kstest(n / sigma, "norm").pvalue > 1e-3
    lag1 = np.corrcoef(n[:-1], n[1:])[0, 1]
    assert abs(lag1) < 4 / math.sqrt(n.size)


def test_encoder_noise_is_quantised_and_follows_the_angle_law():
    run = SensorRun(seed=5)
    enc = ENCODER_03
    for phi0, ncomp in ((90 * DEG, 1), (200 * DEG, 2)):
        phi = np.full(20_000, phi0) + np.linspace(0, 1e-4, 20_000)  # stays inside the sector
        e = run.noise_batch(phi.size, phi=phi)["n_enc"]
        reading = phi + dA0(phi, enc.harmonics_A, enc.harmonics_B) + e
        steps = reading / enc.quantum
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
        law = enc.error_law(phi0)
        assert law.n_components == ncomp
        assert stats.kstest(e, law.cdf).pvalue > 1e-3
    assert np.std(e) == pytest.approx(enc.error_law(200 * DEG).std(), rel=0.03)
    assert np.std(e) / ARCSEC < 0.3


def test_readings_apply_the_fmu_sensor_equations():
    """All four readings against the Modelica model's own output equations (compiled by pymoca).

    Rewritten: the old test checked gyro_w and acc_c only, against a hand formula without
    cos(mis_g) that passed because the bundled grades have no misalignment.  Here every
    scale factor, mounting coefficient, misalignment and bias is drawn non-zero (grades with
    large bounds), the encoder has its harmonics, and the reference is the causalised
    Modelica model: ``enc_phi``, ``gyro_w``, ``acc_t``, ``acc_c`` evaluated at the same
    state, acceleration (the model's own ``a``), parameters and noise inputs.
    """
    import casadi as ca

    from ratetable.compiler.build import table_model

    gyro = GyroGrade("test-gyro", bias_bound=1e-3, arw=1e-6, sf_bound=0.05, mis_bound=0.3)
    acc = AccelerometerGrade("test-acc", bias_bound=1e-3, noise_rw=1e-5, sf_bound=0.05, mount_bound=0.1)
    suite = SensorSuite(gyro=gyro, acc_t=acc, acc_c=acc)
    run = SensorRun(suite, seed=2)
    p = run.params
    # every error term is really there (a missing term shows as a relative error of >= 1e-6)
    assert abs(math.cos(p["mis_g"]) - 1) > 1e-6 and min(abs(p[k]) for k in ("b_g", "b_t", "b_c")) > 1e-7
    assert min(abs(p[k] - 1) for k in ("M_g", "M_t", "M_c", "K_t", "K_c")) > 1e-6
    assert ENCODER_03.harmonics_A[0] != 0

    model = table_model()
    names = ["a", "enc_phi", "gyro_w", "acc_t", "acc_c"]
    f = ca.Function("y", [ca.vertcat(*model.x), ca.vertcat(*model.u), ca.vertcat(*model.p)],
                    [ca.vertcat(*[model.variables[n] for n in names])])
    pv = dict(zip(model.p_names, model.p_default))
    pv.update(p)
    pvec = np.array([pv[n] for n in model.p_names])
    rng = np.random.default_rng(0)
    n = 200
    phi = rng.uniform(0, 2 * math.pi, n)
    w = rng.uniform(-3, 3, n)
    i_m = rng.uniform(-5, 5, n)
    nz = SensorRun(suite, seed=2).noise_batch(n, phi=phi)
    ref = np.zeros((n, len(names)))
    for k in range(n):
        u = {"v_cmd": 0.0, "tau_dist": 0.0, **{q: nz[q][k] for q in NOISE_INPUTS}}
        ref[k] = np.asarray(f([phi[k], w[k], i_m[k]], [u[q] for q in model.u_names], pvec)).ravel()
    a = ref[:, 0]
    assert np.std(a) > 1.0  # the acceleration varies: acc_t is really compared
    y = run.readings(phi, w, a, r=pv["r"])
    for j, name in enumerate(names[1:], start=1):
        np.testing.assert_allclose(y[name], ref[:, j], rtol=1e-13, atol=1e-15 * np.max(np.abs(ref[:, j])),
                                   err_msg=name)


def test_bias_of_is_the_reading_less_the_rate_term_and_the_white_noise():
    """``SensorRun.bias_of``: the draw plus the long-time terms.  A gyro grade whose wander (bias instability
    B = 20 sigma over tau 0.01-10 s, rate random walk) dwarfs its white noise sigma per sample: the reading
    at rest less ``bias_of`` has the white noise's s.d. (2 %, 40,000 samples: the s.d.'s own error ~0.4 %)
    and no lag-1 correlation (4 / sqrt(n)), while the reading less the draw alone is ~20 x wider.  Without
    the long-time terms ``bias_of`` is the draw ``b_g``; a channel that is not a gyro/accelerometer is
    refused by name."""
    gyro = GyroGrade("test-wander", bias_bound=1e-3, arw=1e-6, bias_instability=2e-5 * math.sqrt(1e-3) * 1e3,
                     rrw=1e-5, flicker_taus=(0.01, 10.0))
    T0, n = 1e-3, 40_000
    run = SensorRun(SensorSuite(gyro=gyro, T0=T0), seed=4)
    sigma = gyro.noise_sigma(T0)
    y = run.readings(np.zeros(n), np.zeros(n), np.zeros(n), r=0.1)["gyro_w"]
    res = y - run.bias_of("gyro", n)
    assert np.std(res) == pytest.approx(sigma, rel=0.02)
    assert abs(np.mean(res)) < 4 * sigma / math.sqrt(n)
    assert abs(np.corrcoef(res[:-1], res[1:])[0, 1]) < 4 / math.sqrt(n)
    assert np.std(y - run.params["b_g"]) > 5 * sigma
    # chunks agree with the whole (the term of step k depends only on seed, sensor, k)
    np.testing.assert_array_equal(run.bias_of("gyro", 100, start=1234), run.bias_of("gyro", n)[1234:1334])
    flat = SensorRun(SensorSuite(gyro=gyro, T0=T0, long_time=False), seed=4)
    np.testing.assert_array_equal(flat.bias_of("gyro", 10), np.full(10, flat.params["b_g"]))
    with pytest.raises(ConfigError, match="'encoder' is not a gyro or accelerometer"):
        run.bias_of("encoder", 10)
