"""Least-squares fusion: inverse-variance weighting (the paper's baseline).

    w_LSQ = sum_i (z_i / v_i) / sum_i (1 / v_i),   z_i = sgn_i (y_i - mu_i),
    v_i = Var(e_i),  sd(w_LSQ) = (sum_i 1/v_i)^(-1/2)

``mu_i`` is the law's mean (a known offset is removed).  A magnitude sensor
reads ``|w|``; its sign ``sgn_i`` is the sign of the least-squares estimate
of the rate sensors (``+1`` when there is none, and the sample is flagged
ambiguous).  Only the first two moments of each law are used: this is the
best *linear* unbiased estimator, optimal only for Gaussian laws.
"""

from __future__ import annotations

import math

import numpy as np

from ratetable.defaults import FUSION_LSQ
from ratetable.fusion.base import FusionBlock

__all__ = ["LeastSquaresFusion"]

#: Two-sided normal quantile of the reported 95 % interval.
_Z95 = 1.959963984540054


class LeastSquaresFusion(FusionBlock):
    """Inverse-variance weighted mean of the used readings."""

    method = "lsq"

    def __init__(self, sensors, *, gate: float = FUSION_LSQ["gate"]) -> None:
        super().__init__(sensors, gate=gate)
        self._mu = np.array([float(s.law.mean()) for s in self.sensors])
        self._var = np.array([float(s.law.var()) for s in self.sensors])
        self._mu_l, self._var_l = self._mu.tolist(), self._var.tolist()

    def _solve_batch(self, y, s, used, lo, hi):
        iv = np.where(used, 1.0 / (self._var[None, :] * s * s), 0.0)
        z = y - self._mu[None, :] * s
        rate = used & ~self._mag[None, :]
        ivr = np.where(rate, iv, 0.0)
        wr = np.sum(ivr * np.where(rate, z, 0.0), axis=1)
        sgn = np.where(wr < 0, -1.0, 1.0)
        z = np.where(self._mag[None, :], sgn[:, None] * z, z)
        tot = iv.sum(axis=1)
        w = np.sum(iv * np.where(used, z, 0.0), axis=1) / tot
        sd = 1.0 / np.sqrt(tot)
        return w, w - _Z95 * sd, w + _Z95 * sd, np.full(w.shape, np.nan)

    def _solve_one(self, y, s, used, lo, hi):
        num_r = 0.0
        for i in range(self.n):
            if used[i] and not self._mag_l[i]:
                num_r += (y[i] - self._mu_l[i] * s[i]) / (self._var_l[i] * s[i] * s[i])
        sgn = -1.0 if num_r < 0 else 1.0
        num = den = 0.0
        for i in range(self.n):
            if not used[i]:
                continue
            iv = 1.0 / (self._var_l[i] * s[i] * s[i])
            z = y[i] - self._mu_l[i] * s[i]
            num += iv * (sgn * z if self._mag_l[i] else z)
            den += iv
        w = num / den
        sd = 1.0 / math.sqrt(den)
        return w, w - _Z95 * sd, w + _Z95 * sd, math.nan
