"""The numeric helpers' maps (profiles/inverse.py ``mapped``) and the vectorised stiffness against the plain
evaluations they replace: a shared parameter vector passed once gives the values of the map that broadcasts
it, bit for bit, within and beyond one chunk; the batched eigenvalues equal the column-by-column ones."""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.profiles import inverse
from ratetable.profiles.inverse import MAP_CHUNK, mapped


def _states(rng, n):
    return np.vstack([rng.uniform(0, 2 * np.pi, n), rng.uniform(-6, 6, n), rng.uniform(-9.5, 9.5, n)])


@pytest.mark.parametrize("n", [7, MAP_CHUNK + 300])
def test_shared_parameters_equal_the_broadcast_map(plant, n):
    rng = np.random.default_rng(n)
    x, v = _states(rng, n), rng.uniform(-45, 45, (1, n))
    P = np.repeat(plant.p[:, None], n, 1)
    for fn, args in ((plant.accel, (x,)), (plant.jerk, (x, v)), (plant.f_v, (x, v))):
        shared = np.asarray(mapped(fn, n)(*args, plant.p))
        full = np.asarray(fn.map(n, "serial")(*args, P))  # every column given: the plain map
        assert np.array_equal(shared, full), fn.name()
    inv = inverse._inverse_function(plant.f_v, plant.accel, len(plant.p))
    a = (x[:1], x[1:2], 3 * x[2:3], 30 * v)
    got = mapped(inv, n)(*a, plant.p)
    ref = inv.map(n, "serial")(*a, P)
    for g, r in zip(got, ref):
        assert np.array_equal(np.asarray(g), np.asarray(r), equal_nan=True)


def test_vectorised_stiffness_equals_column_by_column(plant):
    rng = np.random.default_rng(11)
    x, v = _states(rng, 64), rng.uniform(-45, 45, 64)
    jac = plant.state_jacobian()
    ref = np.array([np.max(np.abs(np.linalg.eigvals(np.asarray(jac(x[:, k], v[k], plant.p)[0])))) for k in range(64)])
    got = plant.stiffness(x, v)
    # the current's fold-back makes the stiffness vary over decades: a check that could fail on a mixed-up column
    assert np.ptp(np.log10(ref)) > 0.3
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("n", [inverse.UNROLLED_BELOW - 1, MAP_CHUNK + 500])
def test_inverse_dynamics_equals_the_unrolled_newton_bit_for_bit(plant, n):
    # the Newton iterations for v stop per column where an iterate repeats (a fixed point or a cycle):
    # the values of the unrolled function (all _NEWTON_V iterations) to the bit, NaN where either is NaN
    # (below UNROLLED_BELOW columns the unrolled function itself runs)
    rng = np.random.default_rng(5)
    phi, w = rng.uniform(0, 2 * np.pi, n), rng.uniform(-6, 6, n)
    a, j = rng.uniform(-40, 40, n), rng.uniform(-3000, 3000, n)
    a[:3] = [1e4, -1e4, 0.0]  # out of the amplifier's reach, and a rest
    w[2] = 0.0
    got = inverse.inverse_dynamics(plant, phi, w, a, j)
    unrolled = inverse._inverse_function(plant.f_v, plant.accel, len(plant.p))
    ref = [np.asarray(r).ravel() for r in unrolled.map(n, "serial")(phi[None], w[None], a[None], j[None],
                                                                      np.repeat(plant.p[:, None], n, 1))]
    for g, r in zip((got.i, got.di, got.v), ref):
        assert np.array_equal(g, r, equal_nan=True)
    assert 0 < np.isnan(got.v).sum() < n  # both branches are exercised
    assert np.array_equal(inverse.inverse_current(plant, phi, w, a), ref[0], equal_nan=True)
