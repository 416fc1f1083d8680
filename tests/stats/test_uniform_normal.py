"""UniformNormal specifics: closed forms, limits and maximum-likelihood fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ratetable.stats import Normal, UniformNormal


def test_density_formula_matches_seed_eq3():
    d, s, loc = 0.8, 0.3, 0.1
    law = UniformNormal(d, s, loc)
    x = np.linspace(-2, 2, 81)
    # p(x) = (1/(2d)) [Phi((x-loc+d)/s) - Phi((x-loc-d)/s)]
    ref = (stats.norm.cdf((x - loc + d) / s) - stats.norm.cdf((x - loc - d) / s)) / (2 * d)
    np.testing.assert_allclose(law.pdf(x), ref, rtol=1e-12, atol=1e-300)


def test_limits():
    x = np.linspace(-3, 3, 13)
    # d -> 0: the normal law
    np.testing.assert_allclose(UniformNormal(1e-7, 1.0).pdf(x), Normal(0, 1).pdf(x), rtol=1e-9)
    np.testing.assert_allclose(UniformNormal(0.0, 1.0).logpdf(x), Normal(0, 1).logpdf(x), rtol=1e-14)
    # sigma -> 0: the uniform law (inside, away from the edges)
    inner = np.array([-0.5, 0.0, 0.7])
    np.testing.assert_allclose(UniformNormal(1.0, 1e-6).pdf(inner), 0.5, rtol=1e-12)


def test_logpdf_far_tail_asymptote():
    # for x >> d + sigma, log p ~ log Q(a)/(2d) with a=(x-d)/sigma; check monotone and finite 1000 sigma out
    law = UniformNormal(1.0, 0.01)
    x = np.array([2.0, 5.0, 10.0, 11.0])
    lp = law.logpdf(x)
    assert np.all(np.isfinite(lp)) and np.all(np.diff(lp) < 0)
    assert lp[-1] == pytest.approx(stats.norm.logsf((11.0 - 1.0) / 0.01) - np.log(2.0), rel=1e-9)


def test_ml_fit_recovers_parameters_when_well_identified():
    d, sigma = 1.0, 0.2
    truth = UniformNormal(d, sigma, loc=0.3)
    x = truth.rvs(20_000, rng=np.random.SeedSequence(7))
    fit = UniformNormal.fit(x)
    assert fit.d == pytest.approx(d, rel=0.02)
    assert fit.sigma == pytest.approx(sigma, rel=0.05)
    assert fit.loc == pytest.approx(0.3, abs=0.01)
    fixed = UniformNormal.fit(x - 0.3, floc=0.0)
    assert fixed.loc == 0.0 and fixed.d == pytest.approx(d, rel=0.02)


def test_ml_fit_when_weakly_identified():
    # d = sigma: the split between d and sigma is poorly determined (seeded
    # repeats at n = 2e4 scatter d by about +-12 %), but the fit must be the
    # likelihood maximum and get the total variance d^2/3 + sigma^2 right
    truth = UniformNormal(0.5, 0.5, loc=0.3)
    x = truth.rvs(20_000, rng=np.random.SeedSequence(7))
    fit = UniformNormal.fit(x)
    assert fit.loglik(x) >= truth.loglik(x)
    assert fit.var() == pytest.approx(truth.var(), rel=0.03)
    assert 0.25 < fit.d < 0.75


def _moment_estimate(x):
    """Method of moments, computed here from the cumulants: k4 = -2 d^4 / 15, var = d^2 / 3 + sigma^2."""
    mu = float(np.mean(x))
    var = float(np.mean((x - mu) ** 2))
    k4 = float(np.mean((x - mu) ** 4)) - 3 * var**2
    d = min((-7.5 * k4) ** 0.25, math.sqrt(3 * var) * 0.99) if k4 < 0 else 0.0
    return UniformNormal(d, math.sqrt(max(var - d**2 / 3, 1e-8 * var)), mu)


def test_ml_fit_beats_moment_start():
    """Rewritten: the old test never compared with the moment start it is named after.

    ML's log-likelihood is at least the moment estimate's (computed here, independently of the
    fit's own start).  At the global maximum it is also at least the truth's; 3 nats of slack
    are left for the optimiser (the old bound).  (Measured, not asserted: over 200 samples of n = 1000 the MSE of d is the same
    for ML and moments, ratio 1.00; ML's gain here is in likelihood, not in d.)
    """
    truth = UniformNormal(1.0, 0.3)
    x = truth.rvs(5000, rng=3)
    fit = UniformNormal.fit(x)
    mom = _moment_estimate(x)
    assert mom.d > 0.5  # the moment start is a real competitor (k4 < 0 here)
    assert fit.loglik(x) >= mom.loglik(x)
    assert fit.loglik(x) >= truth.loglik(x) - 3.0
    assert fit.loglik(x) > Normal.fit(x).loglik(x)
