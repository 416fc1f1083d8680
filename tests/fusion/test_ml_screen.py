"""ML's ``screen="bounds"`` (the C default) against the grid screen (``screen="exhaustive"``, the reference).

The bounds screen certifies, from each table's curvature maxima, that the
summed log-likelihood is concave on a few pieces of the bracket and then
needs no grid (python/ratetable/data/fusion_kernel.c, docs/fusion.md).  On
random problems -- multimodal mixtures, flat-topped uniform-normal laws,
magnitude sensors, laws 30x to 1e4x wider than the sharpest, and the bundled
example suite (encoder trimodal mixture, gyro and accelerometer
uniform-normal laws of very different widths) at random scales -- it must:

* solve the same rows, and the rows it does not certify exactly as the grid;
* never return a worse maximum: log-likelihood at least the reference's
  minus 1e-6 nats (the tables' own error is ~1e-7 nats);
* where both find the same maximum (log-likelihoods within 1e-6 nats), put
  the estimate within 1e-3 of the sharpest law's feature scale of the
  reference's;
* give interval ends that are level crossings: the table likelihood at an
  end that is not the bracket's end is within 1e-5 nats of
  ``l* - chi2_1(0.95)/2``; where an end differs from the reference's by more
  than 1e-3 feature scales, the reference's end is off the level by more than
  1e-5 nats (up to 0.1 nats beside wide laws: five Newton/bisection steps
  from a screen point) or is a farther crossing of a multimodal likelihood
  (or the estimates differ); ends agree in >= 80 % of the certified rows;
* equal the streaming path bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ratetable.fusion import MaximumLikelihoodFusion, SensorModel
from ratetable.fusion._likelihood import Likelihood
from ratetable.fusion.gating import gate_batch
from ratetable.fusion.io import read_sensors
from ratetable.fusion.ml import HALF_CHI2_95
from tests.fusion.cases import random_problem, wide_problem

SENSORS = Path(__file__).resolve().parents[2] / "python" / "ratetable" / "data" / "sensors_example.toml"
N_CONFIGS, N_SAMPLES = 40, 200


def _wide(rng):
    return wide_problem(rng, N_SAMPLES)


def _suite(rng):
    """The bundled example sensors, each law stretched by its own random factor (widths 1e-2..1e2 apart),
    at rates near and away from 0 (the centripetal sensor sees |w|)."""
    base, _ = read_sensors(SENSORS)
    sensors = [SensorModel(s.name, s.law.scaled(float(10.0 ** rng.uniform(-1.0, 1.0))), kind=s.kind)
               for s in base]
    w = rng.choice([0.0, 1e-3, 1.0]) * rng.uniform(-1.0, 1.0, N_SAMPLES)
    y = np.column_stack([(np.abs(w) if s.kind == "magnitude" else w) + s.law.rvs(N_SAMPLES, rng) for s in sensors])
    return sensors, y


def _random(rng):
    sensors, _, y = random_problem(rng, N_SAMPLES)
    return sensors, y


def _compare(sensors, y):
    """(certified rows, rows whose interval ends agree, rows compared) for one configuration."""
    ref = MaximumLikelihoodFusion(sensors, screen="exhaustive")
    blk = MaximumLikelihoodFusion(sensors)
    assert blk.screen == "bounds"
    a, b = ref.fuse(y), blk.fuse(y)
    cert = blk.certified(y)
    solved = np.isfinite(a.w)
    np.testing.assert_array_equal(solved, np.isfinite(b.w))
    assert not np.any(cert & ~solved)
    # uncertified rows: the grid screen itself
    grid = solved & ~cert
    for name in ("w", "lo", "hi", "loglik"):
        np.testing.assert_array_equal(getattr(a, name)[grid], getattr(b, name)[grid])
    c = cert
    feat = np.min(blk.features)
    # never a worse maximum
    assert np.all(b.loglik[c] >= a.loglik[c] - 1e-6), np.max(a.loglik[c] - b.loglik[c])
    same = c & (np.abs(b.loglik - a.loglik) <= 1e-6)
    dw = np.abs(b.w - a.w)[same] / feat
    assert np.all(dw <= 1e-3), f"estimate off the reference's by {dw.max():.3g} feature scales"
    # interval ends: level crossings of the table likelihood, unless at the bracket's end
    ones = np.ones_like(y, bool)
    used, _, lo, hi = gate_batch(y, np.ones_like(y), ones, blk._a, blk._b, blk._mag)
    idx = np.flatnonzero(c)
    n_agree = 0
    if idx.size:
        lik = Likelihood(blk.tables, blk._mag, y[idx], np.ones_like(y[idx]), used[idx])
        level = lik.value(b.w[idx]) - HALF_CHI2_95
        agree = np.ones(idx.size, bool)
        for end, ref_end, edge in ((b.lo[idx], a.lo[idx], lo[idx]), (b.hi[idx], a.hi[idx], hi[idx])):
            gap = np.abs(lik.value(end) - level)
            inner = end != edge
            assert np.all(gap[inner] <= 1e-5), f"interval end off its level by {gap[inner].max():.3g} nats"
            near = np.abs(end - ref_end) <= 1e-3 * feat
            agree &= near
            # where the ends differ, the reference's is the one off the level (not converged, or another
            # crossing of a multimodal likelihood: then the bounds' end is nearer the estimate)
            ref_gap = np.abs(lik.value(ref_end) - level)
            nearer = np.abs(end - b.w[idx]) < np.abs(ref_end - b.w[idx])
            bad = ~near & ~(ref_gap > 1e-5) & ~nearer & (np.abs(b.w - a.w)[idx] <= 1e-3 * feat)
            assert not bad.any(), (end[bad], ref_end[bad], gap[bad], ref_gap[bad])
        n_agree = int(agree.sum())
    # streaming equals batch
    for i in range(0, y.shape[0], 17):
        e = blk.update(list(y[i]))
        for name in ("w", "lo", "hi", "loglik"):
            x, r = getattr(e, name), getattr(b, name)[i]
            assert (np.isnan(x) and np.isnan(r)) or x == r, (name, x, r)
    return int(c.sum()), n_agree, int(solved.sum())


@pytest.mark.parametrize("family, make, min_cert", [
    ("random multimodal", _random, 0.3),
    ("laws 30x-1e4x wider", _wide, 0.3),
    ("example suite, scaled", _suite, 0.5),
])
def test_bounds_screen_equals_the_grid_screen(family, make, min_cert):
    rng = np.random.default_rng({"random multimodal": 1, "laws 30x-1e4x wider": 2}.get(family, 3))
    n_cert = n_agree = n_solved = 0
    for _ in range(N_CONFIGS):
        c, g, s = _compare(*make(rng))
        n_cert, n_agree, n_solved = n_cert + c, n_agree + g, n_solved + s
    assert n_solved >= 0.8 * N_CONFIGS * N_SAMPLES
    # the bounds path must carry a good share of the rows (else this test checks nothing)
    assert n_cert >= min_cert * n_solved, (family, n_cert, n_solved)
    assert n_agree >= 0.8 * n_cert, (family, n_agree, n_cert)


def test_bench_workload_is_certified():
    """The bundled suite at 100 deg/s (bench/fusion.py's workload): every sample solved by the bounds."""
    sensors, _ = read_sensors(SENSORS)
    rng = np.random.default_rng(4)
    w = np.radians(100.0)
    y = np.column_stack([(abs(w) if s.kind == "magnitude" else w) + s.law.rvs(2000, rng) for s in sensors])
    assert MaximumLikelihoodFusion(sensors).certified(y).all()


def test_screen_is_checked():
    from ratetable.errors import FusionError

    sensors, _ = read_sensors(SENSORS)
    with pytest.raises(FusionError, match="screen must be one of"):
        MaximumLikelihoodFusion(sensors, screen="fast")
    with pytest.raises(FusionError, match="needs backend='c'"):
        MaximumLikelihoodFusion(sensors, screen="bounds", backend="numpy")
    assert MaximumLikelihoodFusion(sensors, backend="numpy").screen == "exhaustive"


def test_one_call_chunks_equal_the_row_path():
    """``fuse``'s one-call path for chunks of valid readings (gate, solve, residuals in C) against the
    general row path (numpy gate bookkeeping, then the solve): the same bits, with inconsistent readings
    (full gate for those rows) and missing ones (the whole chunk on the row path) mixed in."""
    rng = np.random.default_rng(6)
    for k in range(20):
        sensors, y = _random(rng)
        y[::13, 0] += 1e3
        if k % 4 == 0:
            y[7::50, -1] = np.nan
        fast, rows = MaximumLikelihoodFusion(sensors), MaximumLikelihoodFusion(sensors)
        assert fast._fuse_valid is not None
        rows._fuse_valid = None  # the general path only
        a, b = fast.fuse(y), rows.fuse(y)
        for name in ("w", "lo", "hi", "loglik", "status", "residual", "flags"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
