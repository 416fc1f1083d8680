"""Maximum-likelihood fusion: the global maximiser of the summed log-likelihood.

    w_ML = argmax_w  l(w),   l(w) = sum_i log p_i(y_i - h_i(w))

The likelihood of these laws can be flat-topped (uniform-normal biases) or
multimodal (mixtures, the centripetal sensor's ``|w|``), so a local search
from one start is not enough.  Per sample, all in array operations:

1. **Bracket.** The gate (:mod:`ratetable.fusion.gating`) gives ``[L, R]``,
   the region where every kept law is inside its plausible interval; the
   global maximum lies there.
2. **Screen.** ``l`` on ``G`` equally spaced points of ``[L, R]`` (spacing at
   most ``grid_spacing`` feature scales of the sharpest law, from nearest
   table nodes; a law whose table is coarser than two screening steps,
   at the C spacing a law more than 32x wider than the sharpest, by its
   Taylor value instead:
   its nearest values are a staircase whose steps, several cells wide,
   would move the best point beyond the refinement's two cells).  The best point, and the best other local maximum when it
   is within ``tie_margin`` nats, are the candidates.
   With ``screen="bounds"`` (the C kernel's default) the grid is skipped
   where it is not needed: per-table bounds on the curvature certify that
   ``l`` is concave on a few pieces of the bracket (each side of 0 with a
   magnitude sensor); each piece's maximum is then found by safeguarded
   Newton and the level crossings below are followed piece by piece.
   Samples without such a certificate take the grid (docs/fusion.md §2).
3. **Refine.** Safeguarded Newton on ``l'`` within two grid cells of
   each candidate (bisection when a step leaves the cell or the curvature
   is not negative); the better refined candidate wins.  With a magnitude
   sensor, ``w = 0`` (where ``|w|`` has a kink and a maximum is a cusp) is
   one more candidate.
4. **Flat tops.** The estimate is the *midpoint of the connected region
   where l is within* ``flat_tol`` *of its maximum*.  For a peak this is the
   peak (the region is ``+-sqrt(2 tol/|l''|)`` wide); for a numerically flat
   top (the sum of uniform-normal laws) it is the centre of the top, where
   a plain argmax would return an arbitrary point, often an edge.  The two
   edges are found by safeguarded Newton on ``l - (l* - tol)`` whenever the
   quadratic model says the region is wider than 1/8 of a grid cell.
5. **Interval.** The likelihood interval ``{w : l(w) >= l* - chi2_1(0.95)/2}``
   around the maximum (its connected part), found the same way.

Per-sensor diagnostics are the residuals ``y_i - h_i(w_ML)`` and the status
codes of :class:`~ratetable.fusion.model.BatchEstimate`.
"""

from __future__ import annotations

import math

import numpy as np

from ratetable.defaults import FUSION_ML as D
from ratetable.errors import FusionError
from ratetable.fusion._likelihood import COARSE_NODE, Likelihood, scalar_tables, scalar_value, scalar_value3
from ratetable.fusion.base import FusionBlock

__all__ = ["MaximumLikelihoodFusion", "HALF_CHI2_95"]

#: chi2_1(0.95)/2: the log-likelihood drop of a 95 % likelihood interval.
HALF_CHI2_95 = 0.5 * 3.841458820694124
#: Slack of the coarse (nearest-node) screening values [nats] when bracketing a level crossing.
_SCREEN_SLACK = 0.5
#: Iterations locating the edges of a near-flat top (bisection halves a bracket of a few cells).
_FLAT_STEPS = 30
#: A level crossing (streaming path and C kernel) is converged when ``l - level`` is within this fraction
#: of the drop ``l(x) - level``: 1e-12 nats for the flat-top edges, ~2e-6 nats (~1e-6 sigma) for the interval.
_CROSS_REL = 1e-6
#: Default screening spacing of the C kernel and of the numpy backend [feature scales] (see ``grid_spacing``).
_C_SPACING = 0.25
_NUMPY_SPACING = 0.5
#: Screens of the C kernel (index = the kernel's ``rt_opts.screen``): the grid, or certified-concave pieces.
SCREENS = ("exhaustive", "bounds")
#: Streaming path: screens of at most this many (point, sensor) evaluations run in plain Python.
_PY_SCREEN = 512


class MaximumLikelihoodFusion(FusionBlock):
    """Global maximum of the summed log-likelihood of the used readings.

    Parameters
    ----------
    sensors : sequence of SensorModel
    gate : float
        Tail probability defining each law's plausible interval.
    flat_tol : float
        Near-flat tops: the estimate is the midpoint of the region within
        ``flat_tol`` nats of the maximum.
    grid_spacing : float, optional
        Screening grid spacing in units of the sharpest law's feature scale.
        Default 0.25 with ``backend="c"``, 0.5 with ``"numpy"``.  The
        per-sample screen (C kernel, streaming) at spacing 1 picked the
        lower of two near-tied modes 0.003-0.01 nats below the global
        maximum in 3 of 1e4 random multimodal cases; at 0.25, none (the
        numpy batch screens each chunk at its finest sample's need, in
        practice finer than 1).  Beside a law 100x-1e4x wider, the numpy
        batch at spacing 1 left 1e-5-nat flat maxima (a uniform-normal's
        soft edge against the wide law's faint slope) up to 0.25 sigma
        off: the refinement's four-cell bracket is too wide for its
        Newton steps there; at 0.5, within the brute-force tolerance.
    max_grid : int
        Upper limit of screening points per sample.
    tie_margin : float
        A second local maximum of the screening grid within this many nats of
        the best is refined too.
    newton_steps, crossing_steps : int
        Iterations of the maximum's and of a level crossing's refinement.
    interval : bool
        Compute the likelihood interval; otherwise ``lo``/``hi`` are NaN
        (two level crossings less per sample: ~40 % of the batch time).
    backend : {"c", "numpy"}
        ``"c"`` (default): the compiled kernel (data/fusion_kernel.c, the
        streaming algorithm below in C) for batch and streaming; ``"numpy"``:
        the vectorised batch and plain-Python streaming code of this module
        (the reference; no compiler needed).
    screen : {"bounds", "exhaustive"}, optional
        How the C kernel finds the global maximum (batch, streaming and the
        loop's one-call path alike).  ``"bounds"`` (default with ``"c"``):
        certified-concave pieces from per-table curvature bounds, the grid
        screen only for samples it cannot certify; 4-5x faster on the bench
        workload, within the tolerances of tests/fusion/test_ml_screen.py
        of the grid (never a maximum lower by more than 1e-6 nats; the same
        maximum within 1e-3 sharpest features).  ``"exhaustive"``: the grid
        screen for every sample (the reference; the numpy backend's only
        screen).
    """

    method = "ml"

    def __init__(self, sensors, *, gate: float = D["gate"], flat_tol: float = D["flat_tol"],
                 grid_spacing: float | None = None, max_grid: int = D["max_grid"], tie_margin: float = D["tie_margin"],
                 newton_steps: int = D["newton_steps"], crossing_steps: int = D["crossing_steps"],
                 interval: bool = D["interval"], backend: str = D["backend"], screen: str | None = None):
        super().__init__(sensors, gate=gate)
        if not flat_tol > 0:
            raise FusionError(f"flat_tol must be > 0, got {flat_tol!r}")
        if grid_spacing is None:
            grid_spacing = _C_SPACING if backend == "c" else _NUMPY_SPACING
        if not grid_spacing > 0:
            raise FusionError(f"grid_spacing must be > 0, got {grid_spacing!r}")
        self.flat_tol = float(flat_tol)
        self.grid_spacing = float(grid_spacing)
        self.max_grid = int(max_grid)
        self.tie_margin = float(tie_margin)
        self.newton_steps = int(newton_steps)
        self.crossing_steps = int(crossing_steps)
        self.interval = bool(interval)
        self._width = self._b - self._a
        if backend not in ("c", "numpy"):
            raise FusionError(f"backend must be 'c' or 'numpy', got {backend!r}")
        self.backend = backend
        if screen is None:
            screen = "bounds" if backend == "c" else "exhaustive"
        if screen not in SCREENS:
            raise FusionError(f"screen must be one of {SCREENS}, got {screen!r}")
        if screen == "bounds" and backend != "c":
            raise FusionError("screen='bounds' needs backend='c' (the numpy backend screens exhaustively)")
        self.screen = screen
        if backend == "c":
            self._init_kernel()
        else:
            # plain-Python copies of the tables for the numpy backend's streaming path (~1 ms per table:
            # not built for the C backend, whose blocks the per-sample estimator builds by the dozen)
            self._stab = scalar_tables(self.tables)

    # ------------------------------------------------------------------ C kernel
    def _init_kernel(self) -> None:
        from ratetable.fusion._native import MAX_GRID, Kernel, RtOpts

        if self.max_grid > MAX_GRID:
            raise FusionError(f"backend 'c' handles max_grid <= {MAX_GRID}, got {self.max_grid}; "
                              f"use backend='numpy'")
        opts = RtOpts(self.flat_tol, self.grid_spacing, self.tie_margin, HALF_CHI2_95, _SCREEN_SLACK,
                      self.max_grid, self.newton_steps, self.crossing_steps, _FLAT_STEPS, int(self.interval),
                      SCREENS.index(self.screen))
        self._kernel = Kernel(self, "rt_ml_solve", opts, 4, bounds=self.screen == "bounds")
        self._one_gated = self._kernel.one_gated
        self._fuse_valid = self._kernel.fuse_valid

    def certified(self, readings, scales=None) -> np.ndarray:
        """Which samples ``screen="bounds"`` solves without the grid screen (bool, shape (N,)).

        A sample is certified when its bracket splits into at most 16 pieces (each side of 0 with a
        magnitude sensor) on each of which the curvature bound is not positive; the others take the grid
        screen.  Rows the gate rejects or leaves without data are False.
        """
        from ratetable.fusion.gating import gate_batch

        if self.screen != "bounds":
            raise FusionError(f"certified() needs screen='bounds', this block has screen={self.screen!r}")
        y = np.asarray(readings, dtype=float)
        if y.ndim != 2 or y.shape[1] != self.n:
            raise FusionError(f"readings must have shape (N, {self.n}) for sensors {self.names}, got {y.shape}")
        s = self._scales(scales, y.shape)
        valid = np.isfinite(y)
        valid[:, self._degraded] = False
        used, amb, lo, hi = gate_batch(np.where(valid, y, 0.0), s, valid, self._a, self._b, self._mag, native=True)
        ok = used.any(axis=1) & ~amb
        res = np.zeros(y.shape[0], bool)
        if ok.any():
            c = self._kernel.certified(np.where(used, y, 0.0)[ok], s[ok], used[ok], lo[ok], hi[ok])
            res[ok] = c == 1.0
        return res

    # ------------------------------------------------------------------ grid size
    def _grid_size(self, s, used, lo, hi) -> int:
        # spacing <= grid_spacing * min_i(feature_i * s_i) over the used sensors
        feat = np.where(used, self.features[None, :] * s, np.inf).min(axis=1)
        need = np.max((hi - lo) / (self.grid_spacing * feat)) if lo.size else 0.0
        return int(min(self.max_grid, max(9, math.ceil(need) + 1)))

    # ------------------------------------------------------------------ batch
    def _solve_batch(self, y, s, used, lo, hi):
        if self.backend == "c":
            return tuple(self._kernel.batch(y, s, used, lo, hi))
        lik = Likelihood(self.tables, self._mag, y, s, used)
        m = y.shape[0]
        ng = self._grid_size(s, used, lo, hi)
        h = (hi - lo) / (ng - 1)
        grid = lo[:, None] + h[:, None] * np.arange(ng)
        lg = lik.nearest(grid, h)
        rows = np.arange(m)
        g1 = lg.argmax(axis=1)
        x, lx, cx = self._refine(lik, grid, lg, g1, lo, hi, h)
        # second candidate: best other local maximum of the screen within tie_margin
        left = np.empty_like(lg, dtype=bool)
        left[:, 0] = True
        left[:, 1:] = lg[:, 1:] > lg[:, :-1]
        right = np.empty_like(left)
        right[:, -1] = True
        right[:, :-1] = lg[:, :-1] >= lg[:, 1:]
        peaks = left & right
        peaks[rows, g1] = False
        l2 = np.where(peaks, lg, -np.inf)
        g2 = l2.argmax(axis=1)
        two = np.flatnonzero(l2[rows, g2] >= lg[rows, g1] - self.tie_margin)
        if two.size:
            x2, lx2, cx2 = self._refine(_Sub(lik, two), grid[two], lg[two], g2[two], lo[two], hi[two], h[two])
            better = lx2 > lx[two]
            sel = two[better]
            x[sel], lx[sel], cx[sel] = x2[better], lx2[better], cx2[better]
        if self._mag.any():
            # |w| has a kink at 0: a maximum there is a cusp Newton cannot reach, so w = 0 is a candidate
            zc = np.flatnonzero((lo <= 0.0) & (hi >= 0.0) & np.any(used & self._mag[None, :], axis=1))
            if zc.size:
                sub = _Sub(lik, zc)
                v0, _, c0 = sub.value3(np.zeros(zc.size))
                better = v0 > lx[zc]
                sel = zc[better]
                x[sel], lx[sel], cx[sel] = 0.0, v0[better], c0[better]
        # flat tops: midpoint of {l >= l* - tol}
        tol = self.flat_tol
        half = np.sqrt(2.0 * tol / np.maximum(-cx, 1e-300))
        flat = np.flatnonzero(half > 0.125 * h)
        w = x.copy()
        if flat.size:
            sub = _Sub(lik, flat)
            lev = lx[flat] - tol
            args = (sub, grid[flat], lg[flat], x[flat], lev, lo[flat], hi[flat])
            # the edges of a near-flat top sit where l' is tiny: bisection must do most of the work
            e_lo = self._crossing(*args, -1, cx[flat], steps=_FLAT_STEPS)
            e_hi = self._crossing(*args, +1, cx[flat], steps=_FLAT_STEPS)
            w[flat] = 0.5 * (e_lo + e_hi)
        if self.interval:
            lev = lx - HALF_CHI2_95
            i_lo = self._crossing(lik, grid, lg, w, lev, lo, hi, -1, cx)
            i_hi = self._crossing(lik, grid, lg, w, lev, lo, hi, +1, cx)
        else:
            i_lo = i_hi = np.full(m, np.nan)
        ll = lik.value(w) + lik.const
        return w, i_lo, i_hi, ll

    def _refine(self, lik, grid, lg, g, lo, hi, h):
        """Safeguarded Newton for a maximum within two grid cells of grid index ``g``.

        Two cells each side, because the coarse screening values may rank the
        neighbour of the best point first.
        """
        m, ng = grid.shape
        rows = np.arange(m)
        gm = np.clip(g - 1, 0, ng - 1)
        gp = np.clip(g + 1, 0, ng - 1)
        a = grid[rows, np.clip(g - 2, 0, ng - 1)]
        b = grid[rows, np.clip(g + 2, 0, ng - 1)]
        # start at the vertex of the parabola through the three screening values
        l0, lm, lp = lg[rows, g], lg[rows, gm], lg[rows, gp]
        den = lm - 2.0 * l0 + lp
        interior = (g > 0) & (g < ng - 1) & (den < 0)
        off = np.where(interior, 0.5 * (lm - lp) / np.where(interior, den, -1.0), 0.0)
        x = grid[rows, g] + np.clip(off, -1.0, 1.0) * h
        for _ in range(self.newton_steps):
            v, d1, d2 = lik.value3(x)
            a = np.where(d1 > 0, x, a)
            b = np.where(d1 < 0, x, b)
            # Newton on l': x <- x - l'/l''
            with np.errstate(divide="ignore", invalid="ignore"):
                xn = x - d1 / d2
            bad = ~((xn >= a) & (xn <= b) & (d2 < 0))
            x = np.where(bad, 0.5 * (a + b), xn)
        v, d1, d2 = lik.value3(x)
        # never return a point worse than the screening grid's best
        xg = grid[rows, g]
        vg = lik.value(xg)
        worse = vg > v
        x = np.where(worse, xg, x)
        if worse.any():
            v2, _, c2 = lik.value3(x)
            v, d2 = np.where(worse, v2, v), np.where(worse, c2, d2)
        return x, v, d2

    def _crossing(self, lik, grid, lg, x, level, lo, hi, side, curv, steps=None):
        """Where ``l`` falls to ``level`` going from ``x`` towards ``side`` (-1 left, +1 right).

        Safeguarded Newton on ``l - level`` between ``x`` and the first screening
        point beyond it that is clearly below the level, started where the
        quadratic model ``l(x) + curv (z - x)^2 / 2`` reaches the level.
        """
        m, ng = grid.shape
        rows = np.arange(m)
        # outer bracket end: nearest screening point beyond x clearly below the level
        below = lg < (level[:, None] - _SCREEN_SLACK)
        if side < 0:
            cand = below & (grid < x[:, None])
            k = np.where(cand, np.arange(ng), -1).max(axis=1)
            p = np.where(k >= 0, grid[rows, np.maximum(k, 0)], lo)
        else:
            cand = below & (grid > x[:, None])
            k = np.where(cand, np.arange(ng), ng).min(axis=1)
            p = np.where(k < ng, grid[rows, np.minimum(k, ng - 1)], hi)
        q = x.copy()  # l(q) >= level, l(p) < level (unless p is a bracket end)
        vp = lik.value(p)
        stuck = vp >= level  # the level is not reached inside the bracket: report the bracket end
        # z0 = x + side sqrt(2 (l(x) - level) / -l'')
        drop = np.maximum(lik.value(x) - level, 0.0)
        z = x + side * np.sqrt(2.0 * drop / np.maximum(-curv, 1e-300))
        z = np.where((z - p) * (z - q) < 0, z, 0.5 * (p + q))
        for _ in range(self.crossing_steps if steps is None else steps):
            v, d1, _ = lik.value3(z)
            f = v - level
            inside = f >= 0
            q = np.where(inside, z, q)
            p = np.where(inside, p, z)
            with np.errstate(divide="ignore", invalid="ignore"):
                zn = z - f / d1
            lo_, hi_ = np.minimum(p, q), np.maximum(p, q)
            bad = ~((zn > lo_) & (zn < hi_))
            z = np.where(bad, 0.5 * (p + q), zn)
        return np.where(stuck, p, z)

    # ------------------------------------------------------------------ stream
    def _solve_one(self, y, s, used, lo, hi):
        if self.backend == "c":
            return self._kernel.one(y, s, used, lo, hi)
        items = []
        tabs = []
        feat = math.inf
        for i in range(self.n):
            if not used[i]:
                continue
            tabs.append(self.tables[i])
            x0, inv_d, delta, kmax, l, d1, d2 = tab = self._stab[i]
            inv_s = 1.0 / s[i]
            items.append(((y[i] * inv_s - x0) * inv_d + 0.5, inv_s * inv_d, inv_s, self._mag_l[i], tab))
            feat = min(feat, self.features[i] * s[i])
        const = -sum(math.log(s[i]) for i in range(self.n) if used[i])
        ng = int(min(self.max_grid, max(9, math.ceil((hi - lo) / (self.grid_spacing * feat)) + 1)))
        h = (hi - lo) / (ng - 1)
        if ng * len(items) <= _PY_SCREEN:
            # small screens: plain Python beats numpy's per-call overhead on 1-sample arrays
            lgl = [0.0] * ng
            for a, b, _, mag, tab in items:
                delta, kmax, lt, d1, d2 = tab[2:]
                if 1.0 / b > COARSE_NODE * h:
                    # a coarse table: its Taylor value (see _likelihood.COARSE_NODE)
                    for j in range(ng):
                        x = lo + h * j
                        u = a - (abs(x) if mag else x) * b
                        k = int(u)
                        k = 0 if k < 0 else (kmax if k > kmax else k)
                        t = (u - 0.5 - k) * delta
                        lgl[j] += lt[k] + t * (d1[k] + 0.5 * t * d2[k])
                    continue
                for j in range(ng):
                    x = lo + h * j
                    k = int(a - (abs(x) if mag else x) * b)
                    lgl[j] += lt[0 if k < 0 else (kmax if k > kmax else k)]
            g1 = max(range(ng), key=lgl.__getitem__)
        else:
            grid = lo + h * np.arange(ng)
            lg = np.zeros(ng)
            for (a, b, _, mag, tab), tb in zip(items, tabs):
                u = a - (np.abs(grid) if mag else grid) * b
                k = np.clip(u.astype(np.intp), 0, tab[3])
                if 1.0 / b > COARSE_NODE * h:
                    t = (u - 0.5 - k) * tab[2]
                    lg += tb.l[k] + t * (tb.d1[k] + 0.5 * t * tb.d2[k])
                else:
                    lg += tb.l[k]
            lgl = lg.tolist()
            g1 = int(lg.argmax())
        best = self._refine_one(items, lgl, g1, lo, h, ng)
        l1 = lgl[g1]
        g2, l2 = -1, -math.inf
        for k in range(ng):
            if k == g1:
                continue
            v = lgl[k]
            if v > l2 and (k == 0 or v > lgl[k - 1]) and (k == ng - 1 or v >= lgl[k + 1]):
                g2, l2 = k, v
        if g2 >= 0 and l2 >= l1 - self.tie_margin:
            other = self._refine_one(items, lgl, g2, lo, h, ng)
            if other[1] > best[1]:
                best = other
        x, lx, cx = best
        if lo <= 0.0 <= hi and any(it[3] for it in items):
            v0, _, c0 = scalar_value3(items, 0.0)
            if v0 > lx:
                x, lx, cx = 0.0, v0, c0
        tol = self.flat_tol
        w = x
        if math.sqrt(2.0 * tol / max(-cx, 1e-300)) > 0.125 * h:
            lev = lx - tol
            w = 0.5 * (self._crossing_one(items, lgl, lo, h, ng, x, lev, lo, hi, -1, cx, _FLAT_STEPS)
                       + self._crossing_one(items, lgl, lo, h, ng, x, lev, lo, hi, +1, cx, _FLAT_STEPS))
        if not self.interval:
            return w, math.nan, math.nan, scalar_value(items, w) + const
        lev = lx - HALF_CHI2_95
        i_lo = self._crossing_one(items, lgl, lo, h, ng, w, lev, lo, hi, -1, cx)
        i_hi = self._crossing_one(items, lgl, lo, h, ng, w, lev, lo, hi, +1, cx)
        return w, i_lo, i_hi, scalar_value(items, w) + const

    def _refine_one(self, items, lg, g, lo, h, ng):
        gm, gp = max(g - 1, 0), min(g + 1, ng - 1)
        a, b = lo + max(g - 2, 0) * h, lo + min(g + 2, ng - 1) * h
        l0, lm, lp = lg[g], lg[gm], lg[gp]
        den = lm - 2.0 * l0 + lp
        off = 0.5 * (lm - lp) / den if (0 < g < ng - 1 and den < 0) else 0.0
        x = lo + g * h + max(-1.0, min(1.0, off)) * h
        for _ in range(self.newton_steps):
            v, d1, d2 = scalar_value3(items, x)
            if d1 > 0:
                a = x
            elif d1 < 0:
                b = x
            xn = x - d1 / d2 if d2 < 0 else math.nan
            x = xn if a <= xn <= b else 0.5 * (a + b)
        v, d1, d2 = scalar_value3(items, x)
        xg = lo + g * h
        vg = scalar_value(items, xg)
        if vg > v:
            x = xg
            v, _, d2 = scalar_value3(items, x)
        return x, v, d2

    def _crossing_one(self, items, lg, g0, h, ng, x, level, lo, hi, side, curv, steps=None):
        thr = level - _SCREEN_SLACK
        p = lo if side < 0 else hi
        if side < 0:
            for k in range(ng - 1, -1, -1):
                gk = g0 + k * h
                if gk < x and lg[k] < thr:
                    p = gk
                    break
        else:
            for k in range(ng):
                gk = g0 + k * h
                if gk > x and lg[k] < thr:
                    p = gk
                    break
        if scalar_value(items, p) >= level:
            return p
        q = x
        drop = max(scalar_value(items, x) - level, 0.0)
        tol = _CROSS_REL * drop
        z = x + side * math.sqrt(2.0 * drop / max(-curv, 1e-300))
        if not (z - p) * (z - q) < 0:
            z = 0.5 * (p + q)
        for _ in range(self.crossing_steps if steps is None else steps):
            v, d1, _ = scalar_value3(items, z)
            f = v - level
            if abs(f) <= tol:
                break
            if f >= 0:
                q = z
            else:
                p = z
            zn = z - f / d1 if d1 != 0 else math.nan
            lo_, hi_ = (p, q) if p < q else (q, p)
            z = zn if lo_ < zn < hi_ else 0.5 * (p + q)
        return z


class _Sub:
    """A row subset of a :class:`Likelihood` (same interface)."""

    def __init__(self, lik, idx):
        self.items = [(t, mg, a[idx], b[idx], inv[idx], None if mk is None else mk[idx], km)
                      for t, mg, a, b, inv, mk, km in lik.items]
        self.const = lik.const[idx]

    nearest = Likelihood.nearest
    value = Likelihood.value
    value3 = Likelihood.value3
    _col = staticmethod(Likelihood._col)
