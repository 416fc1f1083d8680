"""Summed log-likelihood of a batch of samples, evaluated from the tables.

    l(w) = sum_i used_i * [ log p_i((y_i - h_i(w)) / s_i) - log s_i ]

with ``h_i(w) = w`` (rate) or ``|w|`` (magnitude).  The table index of the
argument ``x = (y - h(w))/s`` is folded into one affine map per sensor and
sample, ``u = A - h(w) B`` (``A = ((y/s) - x0)/delta + 1/2``,
``B = 1/(s delta)``), so one evaluation costs two multiply-adds, an
integer conversion and one (``nearest``) or three (``value3``) gathers.

Arguments inside the search bracket lie inside every used table (its
plausible interval plus a margin).  Outside, the gathers clip to the end node
and the Taylor step stays within half a node of it, so the value is that of
the far tail's end node: an over-estimate of an already implausible point,
never a spurious maximum.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Likelihood", "COARSE_NODE"]

#: The ML screen takes a sensor's Taylor value instead of its nearest node when the table's node
#: spacing in w, ``s delta``, exceeds this many screening steps (as the C kernel's ``COARSE_NODE``).
#: A table much wider than the sharpest law's (widths 100x apart: a node per ~6 screening cells)
#: is a staircase on the screen; its steps moved the best screening point beyond the refinement's
#: reach of two cells.  Up to two steps per node (widths up to 32x apart at the C spacing) the
#: nearest values keep the global maximum (tests/fusion/test_ml_global.py, ratios from 30x up);
#: the threshold is not lower because a Taylor screen costs ~3x a nearest one per point.
COARSE_NODE = 2.0


class Likelihood:
    """Log-likelihood of ``M`` samples as a function of the rate.

    Parameters
    ----------
    tables : list of LogDensityTable, length n
    mag : numpy.ndarray of bool, shape (n,)
    y, s : numpy.ndarray, shape (M, n)
        Readings [rad/s] and scale factors.
    used : numpy.ndarray of bool, shape (M, n)
    """

    def __init__(self, tables, mag, y, s, used) -> None:
        self.items = []
        self.const = np.zeros(y.shape[0])
        for i, tab in enumerate(tables):
            m = used[:, i]
            if not m.any():
                continue
            inv_s = 1.0 / s[:, i]
            a = (y[:, i] * inv_s - tab.x0) * tab.inv_delta + 0.5
            b = inv_s * tab.inv_delta
            mask = None if m.all() else m.astype(float)
            self.items.append((tab, bool(mag[i]), a, b, inv_s, mask, tab.l.size - 1))
            # the -log s terms do not depend on w
            self.const -= np.where(m, np.log(s[:, i]), 0.0)

    @staticmethod
    def _col(v, w):
        return v if w.ndim == 1 else v[:, None]

    def nearest(self, w: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """Coarse ``l(w) - const`` from nearest nodes, ``w`` of shape (M,) or (M, k).

        With the screening steps ``h`` (shape (M,)), a sensor whose node spacing
        exceeds ``COARSE_NODE * h`` in a row gets its Taylor value there (the ML screen).
        """
        tot = None
        for tab, mag, a, b, _, mask, kmax in self.items:
            hw = np.abs(w) if mag else w
            u = self._col(a, w) - hw * self._col(b, w)
            k = u.astype(np.intp)
            v = tab.l.take(k, mode="clip")
            if h is not None:
                coarse = 1.0 / b > COARSE_NODE * h
                if coarse.any():
                    t = (u - 0.5 - k) * tab.delta
                    vt = v + t * (tab.d1.take(k, mode="clip") + 0.5 * t * tab.d2.take(k, mode="clip"))
                    v = np.where(self._col(coarse, w), vt, v)
            if mask is not None:
                v *= self._col(mask, w)
            tot = v if tot is None else tot + v
        return tot

    def value(self, w: np.ndarray) -> np.ndarray:
        """``l(w) - const`` by Taylor steps, ``w`` of shape (M,) or (M, k)."""
        tot = None
        for tab, mag, a, b, _, mask, kmax in self.items:
            hw = np.abs(w) if mag else w
            u = self._col(a, w) - hw * self._col(b, w)
            k = u.astype(np.intp)
            t = (u - 0.5 - k) * tab.delta
            # l = l_k + t (l'_k + t/2 l''_k)
            v = tab.l.take(k, mode="clip") + t * (tab.d1.take(k, mode="clip") + 0.5 * t * tab.d2.take(k, mode="clip"))
            if mask is not None:
                v *= self._col(mask, w)
            tot = v if tot is None else tot + v
        return tot

    def value3(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(l - const, dl/dw, d2l/dw2)`` at ``w`` of shape (M,)."""
        tv = tg = tc = 0.0
        for tab, mag, a, b, inv_s, mask, kmax in self.items:
            hw = np.abs(w) if mag else w
            u = a - hw * b
            k = u.astype(np.intp)
            t = (u - 0.5 - k) * tab.delta
            c = tab.d2.take(k, mode="clip")
            g = tab.d1.take(k, mode="clip") + t * c
            v = tab.l.take(k, mode="clip") + t * (g - 0.5 * t * c)
            # x = (y - h(w))/s:  dl/dw = -h'(w) l'(x)/s,  d2l/dw2 = l''(x)/s^2
            g = g * inv_s
            if mag:
                g = g * np.sign(w)
            c = c * (inv_s * inv_s)
            if mask is not None:
                v, g, c = v * mask, g * mask, c * mask
            tv, tg, tc = tv + v, tg - g, tc + c
        return tv, tg, tc


def scalar_tables(tables):
    """Per-table plain-Python data for the streaming path: (x0, inv_delta, delta, kmax, l, d1, d2)."""
    return [(t.x0, t.inv_delta, t.delta, t.l.size - 1, t.l.tolist(), t.d1.tolist(), t.d2.tolist())
            for t in tables]


def scalar_value3(items, w):
    """One sample: ``(l - const, dl/dw, d2l/dw2)``; items are (a, b, inv_s, mag, table tuple)."""
    tv = tg = tc = 0.0
    for a, b, inv_s, mag, (x0, inv_d, delta, kmax, l, d1, d2) in items:
        hw = abs(w) if mag else w
        u = a - hw * b
        k = int(u)
        if k < 0:
            k = 0
        elif k > kmax:
            k = kmax
        t = (u - 0.5 - k) * delta
        c = d2[k]
        g = d1[k] + t * c
        tv += l[k] + t * (g - 0.5 * t * c)
        g *= inv_s
        if mag:
            g = g if w > 0 else (-g if w < 0 else 0.0)
        tg -= g
        tc += c * inv_s * inv_s
    return tv, tg, tc


def scalar_value(items, w):
    """One sample: ``l(w) - const``."""
    tv = 0.0
    for a, b, inv_s, mag, (x0, inv_d, delta, kmax, l, d1, d2) in items:
        hw = abs(w) if mag else w
        u = a - hw * b
        k = int(u)
        if k < 0:
            k = 0
        elif k > kmax:
            k = kmax
        t = (u - 0.5 - k) * delta
        tv += l[k] + t * (d1[k] + 0.5 * t * d2[k])
    return tv


__all__ += ["scalar_tables", "scalar_value3", "scalar_value"]
