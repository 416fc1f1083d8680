"""The compiled ML kernel computes what the plain-Python streaming path computes.

The kernel (python/ratetable/data/fusion_kernel.c) is a translation of
``MaximumLikelihoodFusion._solve_one``; with the same settings (the grid
screen, ``screen="exhaustive"``) both must return the same estimate, interval
and log-likelihood (floating-point identical operations: tolerance 1e-12
relative) on random multimodal problems with magnitude sensors, batch and
streaming.  The kernel's default ``screen="bounds"`` is checked against the
grid screen in tests/fusion/test_ml_screen.py.
"""

from __future__ import annotations

import numpy as np

from ratetable.fusion import MaximumLikelihoodFusion
from tests.fusion.cases import random_problem


def test_kernel_equals_python_reference():
    rng = np.random.default_rng(11)
    n_cmp = 0
    for _ in range(25):
        sensors, _, y = random_problem(rng, 80)
        c = MaximumLikelihoodFusion(sensors, backend="c", screen="exhaustive")
        py = MaximumLikelihoodFusion(sensors, backend="numpy", grid_spacing=c.grid_spacing)
        batch = c.fuse(y)
        for i, row in enumerate(y):
            ref = py.update(list(row))
            got = c.update(list(row))
            for name in ("w", "lo", "hi", "loglik"):
                r, b, s = getattr(ref, name), getattr(batch, name)[i], getattr(got, name)
                if np.isnan(r):
                    assert np.isnan(b) and np.isnan(s)
                    continue
                tol = 1e-12 * max(1.0, abs(r))
                assert abs(b - r) <= tol and abs(s - r) <= tol, (name, r, b, s)
                n_cmp += 1
    assert n_cmp > 5000


def test_kernel_without_interval():
    rng = np.random.default_rng(12)
    sensors, _, y = random_problem(rng, 200)
    a = MaximumLikelihoodFusion(sensors, interval=False).fuse(y)
    b = MaximumLikelihoodFusion(sensors).fuse(y)
    np.testing.assert_array_equal(a.w, b.w)
    assert np.all(np.isnan(a.lo)) and np.all(np.isfinite(b.lo[np.isfinite(b.w)]))


def test_pm_kernel_matches_numpy_quadrature():
    """PM in C sizes its grids per sample, numpy per chunk: the same integral to quadrature accuracy.

    Tolerance 1e-2 posterior standard deviations on the mean: both backends
    differ from a 10x finer quadrature by up to 4e-3 sd on these problems
    (magnitude sensors: the |w| cusp and mirrored modes); streaming equals
    batch exactly in C.
    """
    from ratetable.fusion import PosteriorMeanFusion

    rng = np.random.default_rng(0)
    for _ in range(20):
        sensors, _, y = random_problem(rng, 200)
        c = PosteriorMeanFusion(sensors).fuse(y)
        ref = PosteriorMeanFusion(sensors, backend="numpy").fuse(y)
        sd = ref.extra["posterior_sd"]
        ok = np.isfinite(ref.w)
        assert np.array_equal(ok, np.isfinite(c.w))
        assert np.max(np.abs(c.w - ref.w)[ok] / sd[ok]) < 1e-2
        np.testing.assert_allclose(c.extra["posterior_sd"][ok], sd[ok], rtol=1e-2)
        block = PosteriorMeanFusion(sensors)
        st = np.array([block.update(list(r)).w for r in y[:40]])
        np.testing.assert_array_equal(st, c.w[:40])


def test_native_gate_equals_numpy_gate():
    from ratetable.fusion.gating import gate_batch

    rng = np.random.default_rng(21)
    n_bad = 0
    for _ in range(30):
        sensors, w, y = random_problem(rng, 300)
        block = MaximumLikelihoodFusion(sensors)
        y = y.copy()
        y[rng.random(y.shape) < 0.05] = np.nan
        k = rng.random(y.shape[0]) < 0.1  # inconsistent readings in 10 % of the rows
        y[k, 0] += 40.0 * float(block.features.max() + (block._b - block._a).max())
        s = np.exp(rng.uniform(-0.3, 0.3, y.shape))
        valid = np.isfinite(y)
        yv = np.where(valid, y, 0.0)
        ref = gate_batch(yv, s, valid, block._a, block._b, block._mag)
        got = gate_batch(yv, s, valid, block._a, block._b, block._mag, native=True)
        for r, g in zip(ref, got):
            np.testing.assert_array_equal(r, g)
        n_bad += int((ref[0] != valid).any(axis=1).sum())
    assert n_bad > 100  # the full gate was exercised
