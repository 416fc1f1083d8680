"""Random fusion problems shared by the fusion tests (seeded)."""

from __future__ import annotations

import numpy as np

from ratetable.fusion import SensorModel
from ratetable.stats import Normal, PolyGaussian, UniformNormal


def random_law(rng: np.random.Generator, scale: float = 1.0):
    """A random law of the three families, multimodal mixtures included."""
    kind = rng.integers(3)
    if kind == 0:
        return UniformNormal(scale * rng.uniform(0.0, 10.0), scale * rng.uniform(0.3, 1.5))
    if kind == 1:
        k = int(rng.integers(2, 4))
        w = rng.dirichlet(np.ones(k))
        w = np.maximum(w, 0.05)
        w = w / w.sum()
        m = scale * rng.uniform(-6.0, 6.0, k)
        m -= np.dot(w, m)
        return PolyGaussian(tuple(w), tuple(m), tuple(scale * rng.uniform(0.3, 1.5, k)))
    return Normal(0.0, scale * rng.uniform(0.5, 3.0))


def random_problem(rng: np.random.Generator, n_samples: int, magnitude: bool = True):
    """Sensors (2-4, maybe one magnitude sensor) and readings at random true rates."""
    n = int(rng.integers(2, 5))
    sensors = []
    for i in range(n):
        mag = magnitude and i == n - 1 and rng.random() < 0.3
        sensors.append(SensorModel(f"s{i}", random_law(rng, float(rng.uniform(0.5, 3.0))),
                                   kind="magnitude" if mag else "rate"))
    w = rng.uniform(-15.0, 15.0, n_samples)
    y = np.empty((n_samples, n))
    for i, s in enumerate(sensors):
        hw = np.abs(w) if s.kind == "magnitude" else w
        y[:, i] = hw + s.law.rvs(n_samples, rng)
    return sensors, w, y


def wide_problem(rng: np.random.Generator, n_samples: int):
    """A sharp random law beside 1-2 laws 30-1e4x wider (the first of them normal), and readings at random
    true rates: ``(sensors, y)``."""
    scale = float(rng.uniform(0.5, 3.0))
    sensors = [SensorModel("sharp", random_law(rng, scale))]
    for j in range(int(rng.integers(1, 3))):
        ratio = 10.0 ** rng.uniform(1.5, 4.0)
        law = Normal(0.0, ratio * scale) if j == 0 else random_law(rng, ratio * scale)
        sensors.append(SensorModel(f"wide{j}", law))
    w = rng.uniform(-15.0, 15.0, n_samples) * scale
    return sensors, np.column_stack([w + s.law.rvs(n_samples, rng) for s in sensors])


def exact_loglik(sensors, y_row, w):
    """Summed exact log-likelihood (the laws' own logpdf) at rates ``w`` (1-D)."""
    tot = np.zeros_like(w)
    for s, yi in zip(sensors, y_row):
        hw = np.abs(w) if s.kind == "magnitude" else w
        tot += s.law.logpdf(yi - hw)
    return tot
