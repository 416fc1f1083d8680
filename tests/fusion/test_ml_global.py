"""ML fusion finds the global maximum: comparison with a brute-force grid.

1e4 random multimodal cases (mixtures with separated components, flat-topped
uniform-normal laws, magnitude sensors), 50 sensor configurations of 200
samples each.  The brute force evaluates the laws' *exact* logpdf (not the
block's tables) on 4001 points of the bracket.  Both backends: the C kernel (default)
and the numpy reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from ratetable.fusion import MaximumLikelihoodFusion
from ratetable.fusion.gating import gate_batch
from tests.fusion.cases import random_problem

N_CONFIGS, N_SAMPLES, N_BRUTE = 50, 200, 4001


def _brute(sensors, y, lo, hi):
    """Exact summed log-likelihood on N_BRUTE points of [lo, hi] for every sample (vectorised)."""
    grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, N_BRUTE)[None, :]
    tot = np.zeros_like(grid)
    for i, s in enumerate(sensors):
        hw = np.abs(grid) if s.kind == "magnitude" else grid
        tot += s.law.logpdf(y[:, i:i + 1] - hw)
    return grid, tot


def _exact_at(sensors, y, w):
    tot = np.zeros_like(w)
    for i, s in enumerate(sensors):
        hw = np.abs(w) if s.kind == "magnitude" else w
        tot += s.law.logpdf(y[:, i] - hw)
    return tot


def _check(block, sensors, y):
    """Fuse ``y`` and compare with the brute force; returns (cases, position-checked cases, near-ties)."""
    est = block.fuse(y)
    ok = np.all(est.status == 0, axis=1)  # consistent samples (gating is tested elsewhere)
    y, w = y[ok], est.w[ok]
    ones = np.ones_like(y, bool)
    _, _, lo, hi = gate_batch(y, np.ones_like(y), ones, block._a, block._b, block._mag)
    grid, lb = _brute(sensors, y, lo, hi)
    best = lb.max(axis=1)
    w_brute = grid[np.arange(y.shape[0]), lb.argmax(axis=1)]
    # the block's screening resolution for these samples
    h_block = (hi - lo) / (block._grid_size(np.ones_like(y), ones, lo, hi) - 1)
    # 1) value: ML is not below the best brute-force point (table error < 1e-5 nats),
    #    except for a near-tie of two modes inside one screening cell
    gap = best - _exact_at(sensors, y, w)
    tied = gap > 1e-5
    assert np.all(gap[tied] <= 1e-3), f"ML below the brute-force maximum by {gap.max():.3g} nats"
    assert np.all(np.abs(w - w_brute)[tied] <= h_block[tied]), "ML in another cell than the global maximum"
    # 2) position: where the near-maximal set {l >= max - 1e-6} is one run of grid
    #    points, ML is its midpoint within the brute grid's resolution
    hb = (hi - lo) / (N_BRUTE - 1)
    near = lb >= best[:, None] - 1e-6
    idx = np.arange(N_BRUTE)
    first = np.where(near, idx, N_BRUTE).min(axis=1)
    last = np.where(near, idx, -1).max(axis=1)
    one_run = (near.sum(axis=1) == last - first + 1) & ~tied
    mid = lo + hb * 0.5 * (first + last)
    err = np.abs(w - mid)[one_run] / hb[one_run]
    assert np.all(err <= 2.0), f"ML off the brute-force maximiser by {err.max():.2f} grid steps"
    return y.shape[0], int(one_run.sum()), int(tied.sum())


def _totals(counts):
    n_cases, n_pos, n_tied = (sum(c[k] for c in counts) for k in range(3))
    assert n_cases >= 9000, n_cases
    assert n_pos >= 0.9 * n_cases, n_pos
    assert n_tied <= 1e-3 * n_cases, n_tied


@pytest.mark.slow  # 25-27 s per backend; runs by default (the marker is informational)
@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_ml_is_global_maximiser_on_1e4_random_cases(backend):
    rng = np.random.default_rng(20240605)
    counts = []
    for _ in range(N_CONFIGS):
        sensors, _, y = random_problem(rng, N_SAMPLES)
        counts.append(_check(MaximumLikelihoodFusion(sensors, interval=False, backend=backend), sensors, y))
    _totals(counts)


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_ml_is_global_maximiser_with_laws_100x_to_1e4x_wider(backend):
    """A sharp law (any family, multimodal included) beside laws 100x to 1e4x wider.

    The wide laws' tables are coarse on the sharp law's screening grid (a
    node per 6 to 600 screening cells); before the fix their nearest-node
    steps moved the screen's best point by more than the refinement's two
    cells (gaps up to 0.01 nats, positions off by up to 6 sharp features).
    1e4 cases, the tolerances of the test above.
    """
    from tests.fusion.cases import wide_problem

    rng = np.random.default_rng(20261217)
    counts = []
    for _ in range(N_CONFIGS):
        sensors, y = wide_problem(rng, N_SAMPLES)
        counts.append(_check(MaximumLikelihoodFusion(sensors, interval=False, backend=backend), sensors, y))
    _totals(counts)
