"""Harmonic series fit of dA0: exactness, FMU convention, standard errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.calibration import fit_harmonics
from ratetable.errors import ConfigError
from ratetable.sensors import dA0

A = (3e-7, -1e-7, 0.5e-7, 0.2e-7)
B = (-2e-7, 0.0, 1e-7, -0.4e-7)


def test_noise_free_series_is_recovered_exactly_in_the_sensor_convention():
    phi = 2 * math.pi * np.arange(36) / 36
    y = dA0(phi, A, B) + 4e-7  # the sensors' dA0 (the FMU's equation) plus a prism zero
    fit = fit_harmonics(phi, y, 4)
    np.testing.assert_allclose(fit.A, A, atol=1e-20)
    np.testing.assert_allclose(fit.B, B, atol=1e-20)
    assert fit.c0 == pytest.approx(4e-7, abs=1e-20)
    grid = np.linspace(0, 2 * math.pi, 101)
    np.testing.assert_allclose(fit(grid), dA0(grid, A, B) + 4e-7, atol=1e-20)
    p = fit.fmu_params(4)
    assert p["enc_A[1]"] == pytest.approx(A[0]) and p["enc_B[3]"] == pytest.approx(B[2])
    # amplitude/phase: A cos + B sin = amp cos(k phi - psi)
    k = 2
    ref = fit.amplitude[k - 1] * np.cos(k * grid - fit.phase[k - 1])
    np.testing.assert_allclose(ref, A[k - 1] * np.cos(k * grid) + B[k - 1] * np.sin(k * grid), atol=1e-20)


def test_standard_errors_match_the_closed_form_and_the_scatter():
    # equally spaced points, equal errors s: se(A_k) = s sqrt(2/m), se(c0) = s/sqrt(m);
    # over 400 seeded noisy fits the spread of A_1 matches the stated se within 10 %
    m, s = 24, 1e-8
    phi = 2 * math.pi * np.arange(m) / m
    rng = np.random.default_rng(3)
    a1, chi2 = [], []
    for _ in range(400):
        fit = fit_harmonics(phi, dA0(phi, A, B) + s * rng.standard_normal(m), 4, sigma=np.full(m, s))
        a1.append(fit.A[0])
        chi2.append(fit.chi2)
    np.testing.assert_allclose(fit.A_se, s * math.sqrt(2 / m), rtol=1e-10)
    assert fit.c0_se == pytest.approx(s / math.sqrt(m), rel=1e-10)
    assert np.std(a1) == pytest.approx(s * math.sqrt(2 / m), rel=0.1)
    assert np.mean(a1) == pytest.approx(A[0], abs=4 * s * math.sqrt(2 / m) / math.sqrt(400))
    assert np.mean(chi2) == pytest.approx(m - 9, rel=0.1)  # E[chi2] = dof


def test_missing_harmonic_shows_in_the_fit_chi2():
    m, s = 36, 1e-8
    phi = 2 * math.pi * np.arange(m) / m
    y = dA0(phi, A, B) + 20 * s * np.cos(6 * phi) + s * np.random.default_rng(1).standard_normal(m)
    assert fit_harmonics(phi, y, 4, sigma=np.full(m, s)).p_value < 1e-6
    assert fit_harmonics(phi, y - 20 * s * np.cos(6 * phi), 4, sigma=np.full(m, s)).p_value > 1e-3


@pytest.mark.parametrize(
    "args",
    [
        (np.arange(9.0), np.zeros(9), 4),  # 9 points, 9 coefficients
        (np.arange(12.0), np.zeros(11), 2),
        (np.arange(12.0), np.full(12, np.nan), 2),
        (np.arange(12.0), np.zeros(12), -1),
    ],
)
def test_bad_inputs(args):
    with pytest.raises(ConfigError):
        fit_harmonics(*args)
    with pytest.raises(ConfigError, match="sigma"):
        fit_harmonics(np.arange(12.0), np.zeros(12), 2, sigma=np.zeros(12))


def test_calibration_as_an_encoder_grade():
    # the identified laws and series, packaged for the virtual sensors / fusion:
    # a bimodal face gets a 2-component law centred about 0, a normal face a
    # normal one, and the harmonics are the fit's
    from ratetable.calibration import PrismTruth, analyse_prism, synth_prism
    from ratetable.units import ARCSEC, DEG

    truth = PrismTruth(faces=12, repeats=400)
    res = analyse_prism(synth_prism(truth, rng=2), max_components=2, n_starts=2)
    g = res.encoder_grade("cal")
    np.testing.assert_allclose(g.harmonics_A, res.harmonics.A)
    for i, a in enumerate(res.angles):
        law = g.random_law.law_at(a + 1 * DEG)  # inside the face's sector
        assert law == res.face_law(i)
        assert abs(law.mean()) < 0.05 * ARCSEC
        # the mixture exactly where the face's law says so (Pearson rejects the normal law and BIC picks K >= 2)
        if res.faces[i].multimodal:
            assert law.n_components == 2 and law.means[1] - law.means[0] > 0.15 * ARCSEC
        else:
            assert law.n_components == 1
    bimodal = truth.bimodal()
    assert np.mean([g.random_law.law_at(a).n_components == 2 for a in res.angles] == bimodal) >= 0.8
