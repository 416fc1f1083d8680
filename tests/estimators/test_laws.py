"""Error laws of the per-sensor estimators against Monte Carlo of the sensor model.

The sensor model is :class:`ratetable.sensors.SensorRun` (per-run draws of
bias, scale factor and mounting; per-step noise; the FMU's sensor
equations).  Each test simulates many independent runs (or independent
samples within a run where nothing is run-constant), applies the estimator
and compares the empirical error with the law the estimator states:

* Kolmogorov-Smirnov: p-value above ``P_MIN`` (a correct law fails with
  probability ``P_MIN`` per test), or, where the law is a stated
  approximation, the KS distance below the approximation's size plus the
  1e-3-level critical value ``1.95/sqrt(n)``;
* standard deviation within ``STD_TOL`` (Monte Carlo error of a std at
  these n is below 1.5 %, 3 sigma < 4.5 %).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ratetable.estimators import CentripetalRate, EncoderRate, GyroRate, TangentialRate, uniform_sum_law
from ratetable.sensors import ENCODER_03, NAV_FOG, SERVO_ACCELEROMETER, TACTICAL_GYRO, SensorRun, SensorSuite
from ratetable.units import DEG

P_MIN = 1e-3
STD_TOL = 0.05
N_RUNS = 2500
R = 0.1  # m
T0 = 1e-3  # s
K = 100  # steps of integration (tau = 0.1 s)
EPS = 100 * DEG / (K * T0)  # rad/s^2: from rest to 100 deg/s in K steps


def _check(err, law, *, approx: float = 0.0):
    err = np.asarray(err)
    ks = stats.kstest(err, law.cdf)
    if approx == 0.0:
        assert ks.pvalue > P_MIN, f"KS p = {ks.pvalue:.2g} (D = {ks.statistic:.4f}) for {law}"
    else:
        crit = 1.95 / math.sqrt(err.size)
        assert ks.statistic < approx + crit, f"KS D = {ks.statistic:.4f} > {approx} + {crit:.4f} for {law}"
    ratio = err.std() / law.std()
    assert abs(ratio - 1.0) < STD_TOL, f"std ratio MC/law = {ratio:.3f} for {law}"


@pytest.fixture(scope="module", params=["tactical", "nav"])
def runs(request):
    """N_RUNS runs accelerating from rest at EPS for K steps; readings of every run."""
    gyro = TACTICAL_GYRO if request.param == "tactical" else NAV_FOG
    suite = SensorSuite(gyro=gyro, T0=T0)
    t = T0 * np.arange(1, K + 1)
    phi, w = 0.5 * EPS * t * t, EPS * t
    recs = [SensorRun(suite, seed=1000 + i).readings(phi, w, EPS, R) for i in range(N_RUNS)]
    out = {k: np.array([r[k] for r in recs]) for k in recs[0]}
    return suite, phi, w, out


def test_gyro_law_with_scale_factor_term(runs):
    suite, _, w, y = runs
    est = GyroRate(suite.gyro, T0)
    err = est.rate(y["gyro_w"][:, -1]) - w[-1]
    _check(err, est.law(w[-1]))
    # at rest the scale-factor term vanishes: bias + noise only
    law0 = est.law(0.0)
    assert law0.d == pytest.approx(suite.gyro.bias_bound)
    assert est.law(w[-1]).var() > law0.var()


def test_tangential_law_after_integration(runs):
    suite, _, w, y = runs
    est = TangentialRate(suite.acc_t, T0, R)
    wt = est.rate(y["acc_t"], 0.0)
    for k in (9, K - 1):  # after 10 ms and 100 ms: bias term grows as tau, noise as sqrt(tau)
        err = wt[:, k] - w[k]
        _check(err, est.law((k + 1) * T0, w[k]))


def test_centripetal_law_widens_as_one_over_w(runs):
    suite, _, w, y = runs
    est = CentripetalRate(suite.acc_c, T0, R)
    stds = {}
    for k in (K // 2 - 1, K - 1):  # 50 and 100 deg/s
        assert w[k] >= est.min_rate()
        err = est.rate(y["acc_c"][:, k]) - w[k]
        _check(err, est.law(w[k]))
        stds[k] = err.std()
    # the MC std itself falls as 1/w (noise and bias terms dominate the scale-factor term here)
    ratio = stds[K // 2 - 1] / stds[K - 1]
    assert ratio == pytest.approx(w[-1] / w[K // 2 - 1], rel=0.06)


def test_centripetal_invalid_below_min_rate():
    from ratetable.estimators import Conditions

    est = CentripetalRate(SERVO_ACCELEROMETER, T0, R)
    at = lambda w: Conditions(T0, w=w)  # noqa: E731  (the rate the law is stated at)
    frame = lambda a: {"acc_c": a}  # noqa: E731
    low = est.estimate(frame(SERVO_ACCELEROMETER.bias_bound), at(0.1 * est.min_rate()))
    assert not low.valid and "not valid" in low.note
    assert est.estimate(frame(-1e-3), at(2.0)).valid is False  # negative reading: no square root
    ok = est.estimate(frame(R * 4.0 / 9.80665), at(2.0))
    assert ok.valid and ok.w == pytest.approx(2.0, rel=1e-12) and ok.kind == "magnitude"
    # the streaming form agrees: an estimate exactly where it is valid
    assert est.observe(frame(R * 4.0 / 9.80665), at(2.0)) == ok.w
    assert est.observe(frame(SERVO_ACCELEROMETER.bias_bound), at(0.1 * est.min_rate())) is None
    assert est.observe(frame(-1e-3), at(2.0)) is None


def test_encoder_law_bimodal_sector(runs):
    suite, phi, w, y = runs
    est = EncoderRate(suite.encoder, T0)
    err = est.rate(y["enc_phi"][:, -2], y["enc_phi"][:, -1]) - w[-1]
    # the true mean rate over the last step is (phi[K-1] - phi[K-2]) / T0
    err = err + w[-1] - (phi[-1] - phi[-2]) / T0
    law = est.law(phi[-2], phi[-1], w[-1])
    assert law.n_components == 3  # bimodal angle error -> trimodal difference
    _check(err, law)


@pytest.mark.parametrize("T", [1e-3, 4e-3])
@pytest.mark.parametrize("phi0", [20 * DEG, 90 * DEG])  # bimodal and normal sectors
def test_encoder_law_scales_as_one_over_T0(T, phi0):
    # nothing is run-constant in the encoder's random error: independent pairs from one run
    suite = SensorSuite(T0=T)
    n = 4000
    w = 0.02  # rad/s
    # every pair at the same two angles (the steps' noise is independent; the angles stay in the sector)
    phi = np.tile([phi0, phi0 + w * T], n)
    y = SensorRun(suite, seed=7).readings(phi, w, 0.0, R)["enc_phi"]
    est = EncoderRate(suite.encoder, T)
    err = est.rate(y[0::2], y[1::2]) - w
    law = est.law(phi[0], phi[1], w)
    _check(err, law)
    ref = EncoderRate(suite.encoder, 1e-3).law(phi[0], phi[1], w)
    assert law.std() == pytest.approx(ref.std() * 1e-3 / T, rel=1e-9)


def test_encoder_clock_error():
    # true period T0 (1 + delta), delta ~ U[-b, b] per pair; b chosen so |w| b is 0.3 of the noise sigma
    suite = SensorSuite(T0=T0)
    est0 = EncoderRate(suite.encoder, T0)
    w = 1.0
    sig = min(est0.law(20 * DEG, 20 * DEG, w).sigmas)
    b = 0.3 * sig / w
    est = EncoderRate(suite.encoder, T0, clk_bound=b)
    n = 4000
    rng = np.random.default_rng(3)
    delta = rng.uniform(-b, b, n)
    p0 = np.full(n, 20 * DEG)  # same sector for every pair
    p1 = p0 + w * T0 * (1 + delta)
    phi = np.empty(2 * n)
    phi[0::2], phi[1::2] = p0, p1
    y = SensorRun(suite, seed=11).readings(phi, w, 0.0, R)["enc_phi"]
    err = est.rate(y[0::2], y[1::2]) - w
    law = est.law(p0[0], p1[0], w)
    assert law.var() == pytest.approx(est0.law(p0[0], p1[0], w).var() + (w * b) ** 2 / 3, rel=1e-9)
    _check(err, law)


def test_encoder_corrects_systematic_error():
    suite = SensorSuite(T0=T0)
    w = 0.5
    phi = 1.0 + w * T0 * np.arange(2 * 3000)  # 3 rad: across sectors, the systematic error varies
    y = SensorRun(suite, seed=5).readings(phi, w, 0.0, R)["enc_phi"]
    raw = EncoderRate(suite.encoder, T0, correct_systematic=False)
    cor = EncoderRate(suite.encoder, T0)
    # over a long baseline the random error averages out; the systematic error does not
    span = (phi[-1] - phi[0])
    e_raw = raw.rate(y[0], y[-1]) * T0 - span
    e_cor = cor.rate(y[0], y[-1]) * T0 - span
    assert abs(e_cor) < 0.5 * abs(e_raw)


@pytest.mark.parametrize("b2,sigma", [(1.0, 1e-3), (0.5, 0.1), (1.0, 1.0)])
def test_uniform_sum_law_approximation(b2, sigma):
    rng = np.random.default_rng(1)
    n = 200000
    x = rng.uniform(-1, 1, n) + rng.uniform(-b2, b2, n) + sigma * rng.standard_normal(n)
    law = uniform_sum_law((1.0, b2), sigma)
    assert law.var() == pytest.approx(1 / 3 + b2 * b2 / 3 + sigma * sigma, rel=1e-12)
    assert stats.kstest(x, law.cdf).statistic < 0.015
