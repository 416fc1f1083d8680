"""Allan deviation: against allantools (independent), and against the white-noise law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.stats.allan import allan_deviation, octave_factors


def test_equals_allantools_overlapping_adev():
    allantools = pytest.importorskip("allantools")
    rng = np.random.default_rng(3)
    y = rng.normal(size=5000) * 1e-5 + np.linspace(0, 2e-6, 5000) + 1e-6 * np.sin(np.arange(5000) / 50)
    ours = allan_deviation(y, 1e-3)
    taus, adev, _, n = allantools.oadev(y, rate=1e3, data_type="freq", taus=ours.tau)
    np.testing.assert_allclose(taus, ours.tau, rtol=1e-12)
    np.testing.assert_allclose(ours.adev, adev, rtol=1e-10)
    np.testing.assert_array_equal(ours.n, n)


def test_white_rate_noise_falls_as_one_over_sqrt_tau():
    """White rate noise sigma per sample: adev(tau) = sigma sqrt(tau0 / tau) (angle random walk)."""
    rng = np.random.default_rng(7)
    sigma, tau0, n = 2e-5, 1e-3, 200_000
    a = allan_deviation(rng.normal(size=n) * sigma, tau0, m=[1, 10, 100, 1000])
    expected = sigma * np.sqrt(tau0 / a.tau)
    # relative error of an overlapping estimate ~ 1/sqrt(n/m) (0.0022 .. 0.07 here); allow 4 of them
    tol = 4.0 / np.sqrt(n / np.array([1, 10, 100, 1000]))
    assert np.all(np.abs(a.adev / expected - 1) < tol), (a.adev / expected - 1, tol)


def test_bad_input_named():
    with pytest.raises(ConfigError, match="tau0 must be a positive"):
        allan_deviation([1.0, 2.0, 3.0], 0.0)
    with pytest.raises(ConfigError, match="non-finite"):
        allan_deviation([1.0, math.nan, 3.0], 1.0)
    with pytest.raises(ConfigError, match=r"1 <= m <= N/2 = 1"):
        allan_deviation([1.0, 2.0, 3.0], 1.0, m=[2])
    assert octave_factors(2).size == 0 and octave_factors(100).tolist() == [1, 2, 4, 8, 16, 32]


def test_rate_random_walk_rises_as_sqrt_tau_over_3():
    """A discrete rate random walk ``y[k+1] = y[k] + K sqrt(tau0) w[k]``: the overlapping Allan variance is
    exactly ``K^2 (tau / 3 + tau0^2 / (6 tau))`` (the difference of consecutive means weights the increments
    by the triangle 1..m..1 / m, whose squares sum to m (2 m^2 + 1) / 3).  The mean over 300 independent
    series of 4096 samples is within 4 standard errors (their spread / sqrt(300)) at m = 1 .. 512."""
    rng = np.random.default_rng(11)
    K, tau0, n, reps = 3e-6, 1e-3, 4096, 300
    m = np.array([1, 8, 64, 512])
    av = np.array([allan_deviation(np.cumsum(rng.normal(size=n)) * K * math.sqrt(tau0), tau0, m=m).adev ** 2
                   for _ in range(reps)])
    tau = m * tau0
    exact = K**2 * (tau / 3 + tau0**2 / (6 * tau))
    se = av.std(axis=0, ddof=1) / math.sqrt(reps)
    assert np.all(np.abs(av.mean(axis=0) - exact) < 4 * se), (av.mean(axis=0) / exact, se / exact)
    assert np.all(se / exact < 0.1)  # the test can tell a factor 1.5 (e.g. tau / 2) from the law
