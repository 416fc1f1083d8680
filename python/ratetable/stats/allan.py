"""Allan deviation of a rate series: the one implementation of the product.

For rate samples ``y_k`` [rad/s] at interval ``tau0`` [s], the angle
``x_i = tau0 * sum_{j<i} y_j`` (``x_0 = 0``, ``N + 1`` points) and averaging
time ``tau = m tau0``, the overlapping Allan variance is

    sigma^2(tau) = sum_{i=0}^{N-2m} (x_{i+2m} - 2 x_{i+m} + x_i)^2 / (2 tau^2 (N + 1 - 2m))

-- half the mean square difference of consecutive means over ``tau``,
using every start ``i`` (IEEE Std 1554-2005 / 952-1997 for gyros: the slope
-1/2 region is angle random walk, the flat bottom the bias instability).
It is the statistic the run plots show and the fusion-over-time study
uses.  ``allantools.oadev(y, rate=1/tau0, data_type="freq")`` is the
independent reference it is tested against (tests/stats/test_allan.py); we
do not depend on allantools at run time because its package requires
Sphinx and pytest to install.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ratetable.errors import ConfigError

__all__ = ["AllanDeviation", "allan_deviation", "octave_factors"]


@dataclass(frozen=True)
class AllanDeviation:
    """``tau`` [s], ``adev`` [units of the series], ``n`` (terms averaged per point), each of shape (k,)."""

    tau: np.ndarray
    adev: np.ndarray
    n: np.ndarray

    def edf_interval(self, z: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """A rough ``z``-sigma band ``adev (1 -+ z / sqrt(n))`` (the terms overlap, so this is optimistic)."""
        rel = z / np.sqrt(np.maximum(self.n, 1))
        return self.adev * np.maximum(1 - rel, 0.0), self.adev * (1 + rel)


def octave_factors(n: int, max_fraction: float = 1 / 3) -> np.ndarray:
    """Averaging factors ``m = 1, 2, 4, ...`` up to ``max_fraction * n`` samples."""
    if n < 3:
        return np.empty(0, dtype=int)
    top = max(1, int(math.floor(n * max_fraction)))
    return 2 ** np.arange(int(math.floor(math.log2(top))) + 1)


def allan_deviation(y: ArrayLike, tau0: float, m: ArrayLike | None = None) -> AllanDeviation:
    """Overlapping Allan deviation of the rate series ``y`` sampled every ``tau0`` seconds.

    Parameters
    ----------
    y : rate samples, shape (N,), finite.
    tau0 : sample interval [s], > 0.
    m : averaging factors (default :func:`octave_factors`); each needs ``2 m <= N``.
    """
    y = np.asarray(y, dtype=float)
    if y.ndim != 1:
        raise ConfigError(f"Allan deviation needs a 1-D series, got shape {y.shape}")
    if not (tau0 > 0 and math.isfinite(tau0)):
        raise ConfigError(f"Allan deviation: tau0 must be a positive number of seconds, got {tau0!r}")
    if not np.all(np.isfinite(y)):
        raise ConfigError("Allan deviation: the series has non-finite values")
    n = y.size
    ms = octave_factors(n) if m is None else np.asarray(m, dtype=int)
    if ms.size and (ms.min() < 1 or 2 * ms.max() > n):
        raise ConfigError(f"Allan deviation: factors must be 1 <= m <= N/2 = {n // 2}, got {ms.tolist()}")
    x = np.concatenate([[0.0], np.cumsum(y) * tau0])  # angle, N + 1 points
    taus, adev, terms = [], [], []
    for mi in ms.tolist():
        tau = mi * tau0
        # x_{i+2m} - 2 x_{i+m} + x_i, i = 0 .. N - 2m
        d = x[2 * mi:] - 2.0 * x[mi:-mi] + x[:-2 * mi]
        taus.append(tau)
        adev.append(math.sqrt(float(np.dot(d, d)) / (2.0 * tau * tau * d.size)))
        terms.append(d.size)
    return AllanDeviation(np.array(taus), np.array(adev), np.array(terms, dtype=int))
