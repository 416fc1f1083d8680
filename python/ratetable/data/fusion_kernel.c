/* Fusion kernels: the per-sample solves of ratetable.fusion.ml and .posterior in C.
 *
 * rt_ml_solve:
 * A line-by-line translation of MaximumLikelihoodFusion._solve_one and its
 * helpers (_refine_one, _crossing_one) and of _likelihood.scalar_value3 /
 * scalar_value: screen on a grid of nearest table nodes (Taylor values for a
 * table coarser than two screening steps), safeguarded Newton
 * on the two best local maxima, the w = 0 cusp candidate of magnitude
 * sensors, the flat-top midpoint, the likelihood interval.  The Python
 * scalar path is the reference; tests/fusion/test_kernels.py checks that
 * both give the same numbers with rt_opts.screen = 0 ("exhaustive").  With
 * screen = 1 ("bounds", the default) a sample whose log-likelihood is
 * certified concave on a few pieces of its bracket skips the grid
 * (solve_bounds, below; tests/fusion/test_ml_screen.py states the tolerances).
 * rt_ml_fuse_valid: gate, solve and residuals of fuse()'s all-valid chunks.
 *
 * rt_pm_solve: PosteriorMeanFusion._solve_batch for one sample at a time
 * (screen, mass hull, trapezoid rule, central interval), with the grid sizes
 * of that sample (the numpy batch sizes a whole chunk by its finest sample).
 *
 * Lives in ratetable/data/ so that it ships in the wheel (package data);
 * built by ratetable.fusion._native.  rt_ml_solve, rt_pm_solve and rt_ml_certified share one
 * signature: out is (n_out, N) row-major.
 */
#include <math.h>
#include <stdint.h>

typedef struct {
    double x0, inv_d, delta;
    int64_t kmax;
    const double *l, *d1, *d2;
    /* screen="bounds": sparse table of the maxima of d2 over blocks of 2^BLK_SHIFT nodes,
     * st[lev * nb + j] = max of d2 over blocks j .. j + 2^lev - 1 (NULL: the block has no bound tables) */
    const double *st;
    int64_t nb;
    /* screen="bounds": l, d1, d2 interleaved, 4 doubles a node (l, d1, d2, 0): one cache line per lookup */
    const double *ldd;
    double gmax; /* max of d2 over the whole table */
} rt_tab;

typedef struct {
    double a, b, inv_s;
    int mag;
    const rt_tab *t;
} item;

typedef struct {
    double flat_tol, grid_spacing, tie_margin, half_chi2, screen_slack;
    int64_t max_grid, newton_steps, crossing_steps, flat_steps, interval;
    int64_t screen; /* 0: exhaustive (the grid screen), 1: bounds (certified-concave pieces, grid fallback) */
} rt_opts;

#define MAXN 32
/* a level crossing is converged when l(z) - level is within this fraction of the drop l(x) - level
 * (as ml._CROSS_REL): 1e-12 nats for the flat-top edges, ~2e-6 nats (~1e-6 sigma) for the interval */
#define CROSS_REL 1e-6
#define MAXG 4097
/* a table coarser than this many screening steps is screened by Taylor values (as _likelihood.COARSE_NODE) */
#define COARSE_NODE 2.0

static inline int64_t clampk(double u, int64_t kmax) {
    int64_t k = (int64_t)u; /* truncation, as Python int() and numpy astype */
    return k < 0 ? 0 : (k > kmax ? kmax : k);
}

static void v3(const item *it, int m, double w, double *pv, double *pg, double *pc) {
    double tv = 0, tg = 0, tc = 0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        double hw = it[i].mag ? fabs(w) : w;
        double u = it[i].a - hw * it[i].b;
        int64_t k = clampk(u, t->kmax);
        double tt = (u - 0.5 - (double)k) * t->delta;
        double c = t->d2[k];
        double g = t->d1[k] + tt * c;
        tv += t->l[k] + tt * (g - 0.5 * tt * c);
        g *= it[i].inv_s;
        if (it[i].mag) g = w > 0 ? g : (w < 0 ? -g : 0.0);
        tg -= g;
        tc += c * it[i].inv_s * it[i].inv_s;
    }
    *pv = tv; *pg = tg; *pc = tc;
}

static double v1(const item *it, int m, double w) {
    double tv = 0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        double hw = it[i].mag ? fabs(w) : w;
        double u = it[i].a - hw * it[i].b;
        int64_t k = clampk(u, t->kmax);
        double tt = (u - 0.5 - (double)k) * t->delta;
        tv += t->l[k] + tt * (t->d1[k] + 0.5 * tt * t->d2[k]);
    }
    return tv;
}

static void refine(const item *it, int m, const double *lg, int64_t g, double lo, double h, int64_t ng,
                   int64_t steps, double *px, double *pv, double *pc) {
    int64_t gm = g - 1 > 0 ? g - 1 : 0, gp = g + 1 < ng - 1 ? g + 1 : ng - 1;
    double a = lo + (double)(g - 2 > 0 ? g - 2 : 0) * h, b = lo + (double)(g + 2 < ng - 1 ? g + 2 : ng - 1) * h;
    double l0 = lg[g], lm = lg[gm], lp = lg[gp];
    double den = lm - 2.0 * l0 + lp;
    double off = (g > 0 && g < ng - 1 && den < 0) ? 0.5 * (lm - lp) / den : 0.0;
    off = off < -1.0 ? -1.0 : (off > 1.0 ? 1.0 : off);
    double x = lo + (double)g * h + off * h;
    double v, d1, d2;
    for (int64_t s = 0; s < steps; s++) {
        v3(it, m, x, &v, &d1, &d2);
        if (d1 > 0) a = x; else if (d1 < 0) b = x;
        double xn = d2 < 0 ? x - d1 / d2 : NAN;
        x = (a <= xn && xn <= b) ? xn : 0.5 * (a + b);
    }
    v3(it, m, x, &v, &d1, &d2);
    double xg = lo + (double)g * h;
    if (v1(it, m, xg) > v) {
        x = xg;
        v3(it, m, x, &v, &d1, &d2);
    }
    *px = x; *pv = v; *pc = d2;
}

static double cross_newton(const item *it, int m, double x, double level, double p, int side, double curv,
                           int64_t steps);

static double crossing(const item *it, int m, const double *lg, double g0, double h, int64_t ng, double x,
                       double level, double lo, double hi, int side, double curv, int64_t steps, double slack) {
    double thr = level - slack;
    double p = side < 0 ? lo : hi;
    /* the scan starts next to x: the nearest screening point beyond x that is clearly below the level */
    int64_t kx = (int64_t)((x - g0) / h);
    kx = kx < 0 ? 0 : (kx > ng - 1 ? ng - 1 : kx);
    if (side < 0) {
        for (int64_t k = (kx + 1 < ng - 1 ? kx + 1 : ng - 1); k >= 0; k--) {
            double gk = g0 + (double)k * h;
            if (gk < x && lg[k] < thr) { p = gk; break; }
        }
    } else {
        for (int64_t k = (kx - 1 > 0 ? kx - 1 : 0); k < ng; k++) {
            double gk = g0 + (double)k * h;
            if (gk > x && lg[k] < thr) { p = gk; break; }
        }
    }
    return cross_newton(it, m, x, level, p, side, curv, steps);
}

/* The level crossing between x (l(x) >= level) and p: p itself when l(p) >= level (the level is not
 * reached: p is a bracket end), else safeguarded Newton on l - level from the quadratic model's point. */
static double cross_newton(const item *it, int m, double x, double level, double p, int side, double curv,
                           int64_t steps) {
    if (v1(it, m, p) >= level) return p;
    double q = x;
    double drop = v1(it, m, x) - level;
    drop = drop > 0 ? drop : 0.0;
    double tol = CROSS_REL * drop;
    double z = x + side * sqrt(2.0 * drop / (-curv > 1e-300 ? -curv : 1e-300));
    if (!((z - p) * (z - q) < 0)) z = 0.5 * (p + q);
    for (int64_t s = 0; s < steps; s++) {
        double v, d1, d2;
        v3(it, m, z, &v, &d1, &d2);
        double f = v - level;
        if (fabs(f) <= tol) break; /* converged: z is the crossing */
        if (f >= 0) q = z; else p = z;
        double zn = d1 != 0 ? z - f / d1 : NAN;
        double lo_ = p < q ? p : q, hi_ = p < q ? q : p;
        z = (lo_ < zn && zn < hi_) ? zn : 0.5 * (p + q);
    }
    return z;
}

/* Items of the used sensors; returns their count, sets the sharpest feature, -sum log s, any magnitude. */
static int setup(int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const double *y,
                 const double *s, const int8_t *used, item *it, double *fmin, double *cst, int *any_mag) {
    int m = 0;
    *fmin = INFINITY; *cst = 0.0; *any_mag = 0;
    for (int i = 0; i < n; i++) {
        if (!used[i]) continue;
        const rt_tab *t = &tabs[i];
        double inv_s = s[i] == 1.0 ? 1.0 : 1.0 / s[i]; /* the same number; no division in the usual case */
        it[m].a = (y[i] * inv_s - t->x0) * t->inv_d + 0.5;
        it[m].b = inv_s * t->inv_d;
        it[m].inv_s = inv_s;
        it[m].mag = magv[i];
        it[m].t = t;
        *any_mag |= magv[i];
        double f = feat[i] * s[i];
        *fmin = f < *fmin ? f : *fmin;
        if (s[i] != 1.0) *cst -= log(s[i]);
        m++;
    }
    return m;
}

/* Screening grid size (as the Python code: ceil(width / (spacing feat)) + 1, at least 9, at most cap). */
static int64_t grid_size(double lo, double hi, double spacing, double fmin, int64_t lo_n, int64_t cap) {
    double need = ceil((hi - lo) / (spacing * fmin)) + 1.0;
    int64_t ng = need < (double)lo_n ? lo_n : (int64_t)need;
    return ng > cap ? cap : ng;
}

/* Screen of l on ng points from lo with step h: nearest table nodes, except for a sensor whose node
 * spacing (in w) exceeds coarse * h, which gets the Taylor value of v1 (as ml._solve_one): a coarse
 * table's nearest values are steps several screening cells wide, which would move the best screening
 * point further than the refinement's two cells.  coarse = INFINITY: nearest nodes only (PM). */
static void screen(const item *it, int m, double lo, double h, int64_t ng, double coarse, double *lg) {
    for (int64_t j = 0; j < ng; j++) lg[j] = 0.0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        if (1.0 / it[i].b > coarse * h) {
            const double a = it[i].a, b = it[i].b, delta = t->delta;
            const double *l = t->l, *d1 = t->d1, *d2 = t->d2;
            const int64_t kmax = t->kmax;
            const int mag = it[i].mag;
            for (int64_t j = 0; j < ng; j++) {
                double x = lo + h * (double)j;
                double u = a - (mag ? fabs(x) : x) * b;
                int64_t k = clampk(u, kmax);
                double tt = (u - 0.5 - (double)k) * delta;
                lg[j] += l[k] + tt * (d1[k] + 0.5 * tt * d2[k]);
            }
            continue;
        }
        for (int64_t j = 0; j < ng; j++) {
            double x = lo + h * (double)j;
            lg[j] += t->l[clampk(it[i].a - (it[i].mag ? fabs(x) : x) * it[i].b, t->kmax)];
        }
    }
}

/* One sample by the grid screen (screen="exhaustive", the reference).  y, s, used: n entries; tabs, mag,
 * feat: per sensor.  out: w, lo, hi, loglik. */
static int solve_grid(int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const rt_opts *o,
                     const double *y, const double *s, const int8_t *used, double lo, double hi, double *out) {
    item it[MAXN];
    double lg[MAXG];
    int any_mag;
    double fmin, cst;
    int m = setup(n, tabs, magv, feat, y, s, used, it, &fmin, &cst, &any_mag);
    if (m == 0) return 1;
    int64_t ng = grid_size(lo, hi, o->grid_spacing, fmin, 9, o->max_grid < MAXG ? o->max_grid : MAXG);
    double h = (hi - lo) / (double)(ng - 1);
    screen(it, m, lo, h, ng, COARSE_NODE, lg);
    int64_t g1 = 0;
    for (int64_t j = 1; j < ng; j++) if (lg[j] > lg[g1]) g1 = j;
    double x, lx, cx;
    refine(it, m, lg, g1, lo, h, ng, o->newton_steps, &x, &lx, &cx);
    double l1 = lg[g1];
    int64_t g2 = -1;
    double l2 = -INFINITY;
    for (int64_t k = 0; k < ng; k++) {
        if (k == g1) continue;
        double v = lg[k];
        if (v > l2 && (k == 0 || v > lg[k - 1]) && (k == ng - 1 || v >= lg[k + 1])) { g2 = k; l2 = v; }
    }
    if (g2 >= 0 && l2 >= l1 - o->tie_margin) {
        double x2, v2, c2;
        refine(it, m, lg, g2, lo, h, ng, o->newton_steps, &x2, &v2, &c2);
        if (v2 > lx) { x = x2; lx = v2; cx = c2; }
    }
    if (lo <= 0.0 && 0.0 <= hi && any_mag) {
        double v0, g0_, c0;
        v3(it, m, 0.0, &v0, &g0_, &c0);
        if (v0 > lx) { x = 0.0; lx = v0; cx = c0; }
    }
    double w = x;
    if (sqrt(2.0 * o->flat_tol / (-cx > 1e-300 ? -cx : 1e-300)) > 0.125 * h) {
        double lev = lx - o->flat_tol;
        w = 0.5 * (crossing(it, m, lg, lo, h, ng, x, lev, lo, hi, -1, cx, o->flat_steps, o->screen_slack)
                   + crossing(it, m, lg, lo, h, ng, x, lev, lo, hi, +1, cx, o->flat_steps, o->screen_slack));
    }
    out[0] = w;
    if (o->interval) {
        double lev = lx - o->half_chi2;
        out[1] = crossing(it, m, lg, lo, h, ng, w, lev, lo, hi, -1, cx, o->crossing_steps, o->screen_slack);
        out[2] = crossing(it, m, lg, lo, h, ng, w, lev, lo, hi, +1, cx, o->crossing_steps, o->screen_slack);
    } else {
        out[1] = out[2] = NAN;
    }
    out[3] = v1(it, m, w) + cst;
    return 0;
}


/* ------------------------------------------------------------------ ML, screen="bounds" */
/* The grid screen exists because l may be multimodal.  It need not be where l is concave: there the
 * maximum is unique and safeguarded Newton finds it, and a superlevel set {l >= c} is one interval, so a
 * level crossing is the one sign change of l - c.  The model's curvature in a cell of table i is
 * d2[k] / s_i^2 (h_i is linear in w on either side of 0), so on [a, b] (not straddling 0 when a magnitude
 * sensor is used)
 *     l'' <= sum_i max_{k in K_i(a, b)} d2_i[k] / s_i^2,
 * K_i the cells that u_i(w) crosses for w in [a, b]; the maxima come from each table's sparse table of
 * block maxima in O(1).  The bracket (split at 0 with a magnitude sensor) is bisected until every piece
 * has a non-positive bound, at most BND_DEPTH times; a sample with an uncertified piece takes the grid
 * screen (solve_grid).  The maximum is the best of the pieces' maxima; the flat-top edges and the
 * interval ends are level crossings followed from piece to piece. */
#define BLK_SHIFT 4
#define BND_DEPTH 4
#define MAXP 64
/* Newton on a piece stops when the step is below this fraction of the sharpest feature scale */
#define BND_XTOL 1e-9
#define BND_STEPS 60

static inline double d2max(const rt_tab *t, int64_t k0, int64_t k1) {
    int64_t j0 = k0 >> BLK_SHIFT, j1 = k1 >> BLK_SHIFT;
    uint64_t len = (uint64_t)(j1 - j0 + 1);
    int lev = 63 - __builtin_clzll(len);
    const double *r = t->st + (int64_t)lev * t->nb;
    double x = r[j0], y = r[j1 - ((int64_t)1 << lev) + 1];
    return x > y ? x : y;
}

/* upper bound of l'' on [a, b]; sg: the sign of w on the piece (magnitude sensors: |w| = sg w) */
static double curv_bound(const item *it, int m, double a, double b, double sg) {
    double c = 0.0;
    /* the tables' global maxima first: often enough (a sharp log-concave law beside the others) */
    for (int i = 0; i < m; i++) c += it[i].t->gmax * it[i].inv_s * it[i].inv_s;
    if (c <= 0.0) return c;
    c = 0.0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        double ha = it[i].mag ? sg * a : a, hb = it[i].mag ? sg * b : b;
        int64_t ka = clampk(it[i].a - ha * it[i].b, t->kmax), kb = clampk(it[i].a - hb * it[i].b, t->kmax);
        c += (ka < kb ? d2max(t, ka, kb) : d2max(t, kb, ka)) * it[i].inv_s * it[i].inv_s;
    }
    return c;
}

/* pieces of [a, b] with l'' <= 0, appended in order; returns the new count or -1 (not certified) */
static int certify(const item *it, int m, double a, double b, double sg, int depth, double *pa, double *pb,
                   double *ps, int np) {
    if (curv_bound(it, m, a, b, sg) <= 0.0) {
        if (np >= MAXP) return -1;
        pa[np] = a; pb[np] = b; ps[np] = sg;
        return np + 1;
    }
    if (depth == 0) return -1;
    double c = 0.5 * (a + b);
    np = certify(it, m, a, c, sg, depth - 1, pa, pb, ps, np);
    return np < 0 ? -1 : certify(it, m, c, b, sg, depth - 1, pa, pb, ps, np);
}

/* v3 on a piece of sign sg, from the interleaved nodes (the same arithmetic as v3, so the same values
 * for w != 0): at w = 0 the one-sided derivative (v3 gives a magnitude sensor none there).  sg = 0: v3. */
static inline void v3s(const item *it, int m, double w, double sg, double *pv, double *pg, double *pc) {
    double tv = 0, tg = 0, tc = 0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        double s_ = it[i].mag ? (sg != 0.0 ? sg : (w > 0 ? 1.0 : (w < 0 ? -1.0 : 0.0))) : 1.0;
        double hw = it[i].mag ? (sg != 0.0 ? sg * w : fabs(w)) : w;
        double u = it[i].a - hw * it[i].b;
        int64_t k = clampk(u, t->kmax);
        const double *nd = t->ldd + 4 * k;
        double tt = (u - 0.5 - (double)k) * t->delta;
        double c = nd[2];
        double g = nd[1] + tt * c;
        tv += nd[0] + tt * (g - 0.5 * tt * c);
        g *= it[i].inv_s;
        if (it[i].mag) g *= s_;
        tg -= g;
        tc += c * it[i].inv_s * it[i].inv_s;
    }
    *pv = tv; *pg = tg; *pc = tc;
}

/* v1 from the interleaved nodes */
static inline double v1b(const item *it, int m, double w) {
    double tv = 0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        double hw = it[i].mag ? fabs(w) : w;
        double u = it[i].a - hw * it[i].b;
        int64_t k = clampk(u, t->kmax);
        const double *nd = t->ldd + 4 * k;
        double tt = (u - 0.5 - (double)k) * t->delta;
        tv += nd[0] + tt * (nd[1] + 0.5 * tt * nd[2]);
    }
    return tv;
}

/* maximum of l on a piece where l is concave: safeguarded Newton on l' in [a, b], an end when l'
 * points out of the piece there.  A Newton step shorter than BND_PRED (fraction of the sharpest feature)
 * is taken without evaluating its end: Newton's error after it is ~ step^2 / feature (< 1e-8 features),
 * and the value there is the quadratic model's, v - d1^2 / (2 d2). */
#define BND_PRED 1e-4
static void piece_max(const item *it, int m, double a, double b, double sg, double feat, double *px,
                      double *pv, double *pc) {
    double x = 0.5 * (a + b), v, d1, d2;
    double xtol = BND_XTOL * feat, pred = BND_PRED * feat;
    int ea = 0, eb = 0; /* an end's derivative was checked (it points inwards) */
    v3s(it, m, x, sg, &v, &d1, &d2);
    for (int s = 0; s < BND_STEPS; s++) {
        if (d1 > 0) {
            if (x == b) break; /* the maximum is the piece's right end */
            a = x; ea = 1;
        } else if (d1 < 0) {
            if (x == a) break;
            b = x; eb = 1;
        } else {
            break;
        }
        double xn = d2 < 0 ? x - d1 / d2 : (d1 > 0 ? INFINITY : -INFINITY);
        if (a <= xn && xn <= b) {
            if (fabs(xn - x) <= pred) { v -= 0.5 * d1 * d1 / d2; x = xn; break; }
        } else {
            /* Newton leaves the piece: try the end it points to, once; then bisect */
            if (xn > b && !eb) xn = b;
            else if (xn < a && !ea) xn = a;
            else xn = 0.5 * (a + b);
        }
        int done = fabs(xn - x) <= xtol;
        x = xn;
        v3s(it, m, x, sg, &v, &d1, &d2);
        if (done) break;
    }
    *px = x; *pv = v; *pc = d2;
}

/* index of the piece holding w */
static int piece_of(const double *pb, int np, double w) {
    for (int j = 0; j < np; j++) if (w <= pb[j]) return j;
    return np - 1;
}

/* Where l falls to level from x (l(x) = vx >= level) towards the end e of a piece where l is concave:
 * safeguarded Newton on l - level from the quadratic model's point (curvature curv), l(e) evaluated only
 * when an iterate would pass e; *beyond = 1 (and e returned) when l(e) >= level.  A Newton step whose
 * predicted residual, |l''| step^2 / 2, is below a tenth of the tolerance is taken without evaluating
 * its end. */
static double cross_concave(const item *it, int m, double x, double vx, double level, double e, int side,
                            double curv, int64_t steps, int *beyond) {
    double drop = vx - level;
    drop = drop > 0 ? drop : 0.0;
    double tol = CROSS_REL * drop;
    double p = e, q = x; /* l(q) >= level; l(p) < level once pchk */
    int pchk = 0;
    *beyond = 0;
    double z = x + side * sqrt(2.0 * drop / (-curv > 1e-300 ? -curv : 1e-300));
    if (!((z - p) * (z - q) < 0)) {
        if (v1b(it, m, e) >= level) { *beyond = 1; return e; }
        pchk = 1;
        z = 0.5 * (p + q);
    }
    for (int64_t s = 0; s < steps; s++) {
        double v, d1, d2;
        v3s(it, m, z, 0.0, &v, &d1, &d2);
        double f = v - level;
        if (fabs(f) <= tol) break;
        if (f >= 0) q = z; else { p = z; pchk = 1; }
        double zn = d1 != 0 ? z - f / d1 : NAN;
        double lo_ = p < q ? p : q, hi_ = p < q ? q : p;
        if (lo_ < zn && zn < hi_) {
            if (0.5 * fabs(d2) * (zn - z) * (zn - z) <= 0.1 * tol) return zn;
        } else {
            if (!pchk) {
                if (v1b(it, m, e) >= level) { *beyond = 1; return e; }
                pchk = 1;
            }
            zn = 0.5 * (p + q);
        }
        z = zn;
    }
    return z;
}

/* where l falls to level going from x (in piece j, l(x) = vx) towards side: each piece's superlevel set
 * is an interval, so the crossing is in the first piece whose far end is below the level (the bracket
 * end when there is none, as the grid path) */
static double cross_pieces(const item *it, int m, const double *pa, const double *pb, int np, int j, double x,
                           double vx, double level, int side, double curv, int64_t steps) {
    for (;;) {
        double e = side < 0 ? pa[j] : pb[j];
        int beyond;
        double z = cross_concave(it, m, x, vx, level, e, side, curv, steps, &beyond);
        if (!beyond || j + side < 0 || j + side >= np) return z;
        /* l(e) >= level: continue in the next piece from its near end */
        double d1;
        j += side;
        x = e;
        v3s(it, m, x, 0.0, &vx, &d1, &curv);
    }
}

/* v3 at two points at once (two independent chains: the CPU overlaps their latencies); no w = 0 sides */
static inline void v3p(const item *it, int m, const double *w, double *pv, double *pg, double *pc) {
    double tv0 = 0, tg0 = 0, tv1 = 0, tg1 = 0, tc0 = 0, tc1 = 0;
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        const int mag = it[i].mag;
        double hw0 = mag ? fabs(w[0]) : w[0], hw1 = mag ? fabs(w[1]) : w[1];
        double u0 = it[i].a - hw0 * it[i].b, u1 = it[i].a - hw1 * it[i].b;
        int64_t k0 = clampk(u0, t->kmax), k1 = clampk(u1, t->kmax);
        const double *n0 = t->ldd + 4 * k0, *n1 = t->ldd + 4 * k1;
        double t0 = (u0 - 0.5 - (double)k0) * t->delta, t1 = (u1 - 0.5 - (double)k1) * t->delta;
        double c0 = n0[2], c1 = n1[2];
        double g0 = n0[1] + t0 * c0, g1 = n1[1] + t1 * c1;
        tv0 += n0[0] + t0 * (g0 - 0.5 * t0 * c0);
        tv1 += n1[0] + t1 * (g1 - 0.5 * t1 * c1);
        g0 *= it[i].inv_s;
        g1 *= it[i].inv_s;
        if (mag) {
            g0 = w[0] > 0 ? g0 : (w[0] < 0 ? -g0 : 0.0);
            g1 = w[1] > 0 ? g1 : (w[1] < 0 ? -g1 : 0.0);
        }
        tg0 -= g0;
        tg1 -= g1;
        double is2 = it[i].inv_s * it[i].inv_s;
        tc0 += c0 * is2;
        tc1 += c1 * is2;
    }
    pv[0] = tv0; pg[0] = tg0; pc[0] = tc0;
    pv[1] = tv1; pg[1] = tg1; pc[1] = tc1;
}

/* cross_concave towards both sides at once (the same iteration per side, evaluations paired), from x
 * (l(x) = vx) to the ends e[0] (left) and e[1] (right) of its piece; z[j], beyond[j] as cross_concave */
static void cross_concave2(const item *it, int m, double x, double vx, double level, const double *e,
                           double curv, int64_t steps, double *z, int *beyond) {
    double drop = vx - level;
    drop = drop > 0 ? drop : 0.0;
    double tol = CROSS_REL * drop;
    double r = sqrt(2.0 * drop / (-curv > 1e-300 ? -curv : 1e-300));
    double p[2] = {e[0], e[1]}, q[2] = {x, x};
    int pchk[2] = {0, 0}, done[2] = {0, 0};
    beyond[0] = beyond[1] = 0;
    for (int j = 0; j < 2; j++) {
        z[j] = x + (j ? r : -r);
        if (!((z[j] - p[j]) * (z[j] - q[j]) < 0)) {
            if (v1b(it, m, e[j]) >= level) { beyond[j] = 1; done[j] = 1; z[j] = e[j]; continue; }
            pchk[j] = 1;
            z[j] = 0.5 * (p[j] + q[j]);
        }
    }
    for (int64_t s = 0; s < steps && !(done[0] && done[1]); s++) {
        double v[2], d1[2], d2[2];
        v3p(it, m, z, v, d1, d2);
        for (int j = 0; j < 2; j++) {
            if (done[j]) continue;
            double f = v[j] - level;
            if (fabs(f) <= tol) { done[j] = 1; continue; }
            if (f >= 0) q[j] = z[j]; else { p[j] = z[j]; pchk[j] = 1; }
            double zn = d1[j] != 0 ? z[j] - f / d1[j] : NAN;
            double lo_ = p[j] < q[j] ? p[j] : q[j], hi_ = p[j] < q[j] ? q[j] : p[j];
            if (lo_ < zn && zn < hi_) {
                if (0.5 * fabs(d2[j]) * (zn - z[j]) * (zn - z[j]) <= 0.1 * tol) done[j] = 1;
            } else {
                if (!pchk[j]) {
                    if (v1b(it, m, e[j]) >= level) { beyond[j] = 1; done[j] = 1; z[j] = e[j]; continue; }
                    pchk[j] = 1;
                }
                zn = 0.5 * (p[j] + q[j]);
            }
            z[j] = zn;
        }
    }
}

/* both crossings of level around x in piece j (l(x) = vx): paired on x's piece, followed piece by piece
 * (cross_pieces) on a side that passes its end */
static void cross_both(const item *it, int m, const double *pa, const double *pb, int np, int j, double x,
                       double vx, double level, double curv, int64_t steps, double *zl, double *zr) {
    double e[2] = {pa[j], pb[j]}, z[2];
    int beyond[2];
    cross_concave2(it, m, x, vx, level, e, curv, steps, z, beyond);
    *zl = z[0];
    *zr = z[1];
    double v, d1, c;
    if (beyond[0] && j > 0) {
        v3s(it, m, e[0], 0.0, &v, &d1, &c);
        *zl = cross_pieces(it, m, pa, pb, np, j - 1, e[0], v, level, -1, c, steps);
    }
    if (beyond[1] && j < np - 1) {
        v3s(it, m, e[1], 0.0, &v, &d1, &c);
        *zr = cross_pieces(it, m, pa, pb, np, j + 1, e[1], v, level, +1, c, steps);
    }
}

/* One sample by screen="bounds"; returns 1 (out filled), 0 (not certified: use the grid), -1 (no data) */
static int solve_bounds(int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const rt_opts *o,
                        const double *y, const double *s, const int8_t *used, double lo, double hi, double *out) {
    item it[MAXN];
    double pa[MAXP], pb[MAXP], ps[MAXP];
    int any_mag;
    double fmin, cst;
    int m = setup(n, tabs, magv, feat, y, s, used, it, &fmin, &cst, &any_mag);
    if (m == 0) return -1;
    for (int i = 0; i < m; i++) if (!it[i].t->st || !it[i].t->ldd) return 0;
    int np = 0;
    if (any_mag && lo < 0.0 && 0.0 < hi) {
        np = certify(it, m, lo, 0.0, -1.0, BND_DEPTH, pa, pb, ps, 0);
        if (np > 0) np = certify(it, m, 0.0, hi, 1.0, BND_DEPTH, pa, pb, ps, np);
    } else {
        np = certify(it, m, lo, hi, (any_mag && hi <= 0.0) ? -1.0 : 1.0, BND_DEPTH, pa, pb, ps, 0);
    }
    if (np <= 0) return 0;
    double x = 0, lx = -INFINITY, cx = 0;
    int jx = 0;
    for (int j = 0; j < np; j++) {
        double xj, vj, cj;
        piece_max(it, m, pa[j], pb[j], ps[j], fmin, &xj, &vj, &cj);
        if (vj > lx) { x = xj; lx = vj; cx = cj; jx = j; }
    }
    /* the grid screen's step (the flat-top test is relative to it, as in solve_grid) */
    int64_t ng = grid_size(lo, hi, o->grid_spacing, fmin, 9, o->max_grid < MAXG ? o->max_grid : MAXG);
    double h = (hi - lo) / (double)(ng - 1);
    double w = x, lw = lx;
    int64_t csteps = o->crossing_steps + 15; /* a piece end is a looser outer bracket than a screen point */
    if (sqrt(2.0 * o->flat_tol / (-cx > 1e-300 ? -cx : 1e-300)) > 0.125 * h) {
        double zl, zr;
        cross_both(it, m, pa, pb, np, jx, x, lx, lx - o->flat_tol, cx, o->flat_steps + 15, &zl, &zr);
        w = 0.5 * (zl + zr);
        jx = piece_of(pb, np, w);
        lw = v1b(it, m, w);
    }
    out[0] = w;
    if (o->interval) {
        cross_both(it, m, pa, pb, np, jx, w, lw, lx - o->half_chi2, cx, csteps, &out[1], &out[2]);
    } else {
        out[1] = out[2] = NAN;
    }
    out[3] = lw + cst;
    return 1;
}

static int solve_one(int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const rt_opts *o,
                     const double *y, const double *s, const int8_t *used, double lo, double hi, double *out) {
    if (o->screen == 1) {
        int r = solve_bounds(n, tabs, magv, feat, o, y, s, used, lo, hi, out);
        if (r != 0) return r < 0;
    }
    return solve_grid(n, tabs, magv, feat, o, y, s, used, lo, hi, out);
}

int rt_ml_solve(int64_t N, int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const void *opts,
                const double *y, const double *s, const int8_t *used, const double *lo, const double *hi,
                double *res) {
    const rt_opts *o = (const rt_opts *)opts;
    if (n > MAXN) return -1;
    for (int64_t r = 0; r < N; r++) {
        double out[4];
        if (solve_one(n, tabs, magv, feat, o, y + r * n, s + r * n, used + r * n, lo[r], hi[r], out)) {
            out[0] = out[1] = out[2] = out[3] = NAN;
        }
        for (int j = 0; j < 4; j++) res[j * N + r] = out[j];
    }
    return 0;
}

/* Which samples screen="bounds" solves itself (res[r] = 1; 0: the grid screen's fallback; NaN: no data):
 * the rt_ml_solve signature, for tests and benchmarks. */
int rt_ml_certified(int64_t N, int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const void *opts,
                    const double *y, const double *s, const int8_t *used, const double *lo, const double *hi,
                    double *res) {
    const rt_opts *o = (const rt_opts *)opts;
    if (n > MAXN) return -1;
    for (int64_t r = 0; r < N; r++) {
        double out[4];
        int c = solve_bounds(n, tabs, magv, feat, o, y + r * n, s + r * n, used + r * n, lo[r], hi[r], out);
        res[r] = c < 0 ? NAN : (double)c;
    }
    return 0;
}

/* ------------------------------------------------------------------ posterior mean */
typedef struct {
    double grid_spacing, fine_spacing, mass_drop;
    int64_t max_grid, max_fine;
} rt_pm_opts;

#define MAXF 4097

/* Linear interpolation of x at cdf == q (cdf nondecreasing), as posterior._quantile. */
static double quantile(const double *x, const double *cdf, int64_t nf, double q) {
    int64_t j = 0;
    while (j < nf && cdf[j] < q) j++;
    if (j > nf - 1) j = nf - 1;
    int64_t jm = j - 1 > 0 ? j - 1 : 0;
    double c0 = cdf[jm], c1 = cdf[j];
    double f = c1 > c0 ? (q - c0) / (c1 - c0) : 0.0;
    f = f < 0 ? 0 : (f > 1 ? 1 : f);
    return x[jm] + f * (x[j] - x[jm]);
}

/* One sample.  out: w, lo, hi, loglik, posterior sd. */
static int pm_one(int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const rt_pm_opts *o,
                  const double *y, const double *s, const int8_t *used, double lo, double hi, double *out) {
    item it[MAXN];
    double lg[MAXG], wf[MAXF], p[MAXF];
    int any_mag;
    double fmin, cst;
    int m = setup(n, tabs, magv, feat, y, s, used, it, &fmin, &cst, &any_mag);
    if (m == 0) return 1;
    int64_t ng = grid_size(lo, hi, o->grid_spacing, fmin, 9, o->max_grid < MAXG ? o->max_grid : MAXG);
    double h = (hi - lo) / (double)(ng - 1);
    screen(it, m, lo, h, ng, INFINITY, lg);
    double top = -INFINITY;
    for (int64_t j = 0; j < ng; j++) top = lg[j] > top ? lg[j] : top;
    /* hull of the cells with mass (within mass_drop nats of the maximum), one cell of margin */
    int64_t k_lo = ng, k_hi = -1;
    for (int64_t j = 0; j < ng; j++) {
        if (lg[j] >= top - o->mass_drop) { if (j < k_lo) k_lo = j; k_hi = j; }
    }
    double a = lo + h * (double)(k_lo - 1 > 0 ? k_lo - 1 : 0);
    double b = lo + h * (double)(k_hi + 1 < ng - 1 ? k_hi + 1 : ng - 1);
    int64_t nf = grid_size(a, b, o->fine_spacing, fmin, 33, o->max_fine < MAXF ? o->max_fine : MAXF);
    double hf = (b - a) / (double)(nf - 1);
    /* p[j] = v1(wf[j]), sensor by sensor (the same sum in the same order at every point: bit for bit v1's),
     * one loop per table over the points without v1's call and item look-ups per point (GCC 12 does not
     * vectorise it either way: it would take gathers) */
    for (int64_t j = 0; j < nf; j++) {
        wf[j] = a + hf * (double)j;
        p[j] = 0.0;
    }
    for (int i = 0; i < m; i++) {
        const rt_tab *t = it[i].t;
        const double ai = it[i].a, bi = it[i].b, delta = t->delta;
        const double *l = t->l, *d1 = t->d1, *d2 = t->d2;
        const int64_t kmax = t->kmax;
        if (it[i].mag) {
            for (int64_t j = 0; j < nf; j++) {
                double u = ai - fabs(wf[j]) * bi;
                int64_t k = clampk(u, kmax);
                double tt = (u - 0.5 - (double)k) * delta;
                p[j] += l[k] + tt * (d1[k] + 0.5 * tt * d2[k]);
            }
        } else {
            for (int64_t j = 0; j < nf; j++) {
                double u = ai - wf[j] * bi;
                int64_t k = clampk(u, kmax);
                double tt = (u - 0.5 - (double)k) * delta;
                p[j] += l[k] + tt * (d1[k] + 0.5 * tt * d2[k]);
            }
        }
    }
    double vmax = -INFINITY;
    for (int64_t j = 0; j < nf; j++) vmax = p[j] > vmax ? p[j] : vmax;
    /* trapezoid rule on exp(l - max) */
    double z = 0.0, zw = 0.0;
    for (int64_t j = 0; j < nf; j++) {
        p[j] = exp(p[j] - vmax);
        if (j == 0 || j == nf - 1) p[j] *= 0.5;
        z += p[j];
        zw += p[j] * wf[j];
    }
    double w = zw / z;
    double var = 0.0, c = 0.0;
    for (int64_t j = 0; j < nf; j++) {
        double d = wf[j] - w;
        var += p[j] * d * d;
        c += p[j];
        p[j] = c / z; /* p becomes the cumulative distribution */
    }
    out[0] = w;
    out[1] = quantile(wf, p, nf, 0.025);
    out[2] = quantile(wf, p, nf, 0.975);
    out[3] = v1(it, m, w) + cst;
    out[4] = sqrt(var / z > 0 ? var / z : 0.0);
    return 0;
}

int rt_pm_solve(int64_t N, int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const void *opts,
                const double *y, const double *s, const int8_t *used, const double *lo, const double *hi,
                double *res) {
    const rt_pm_opts *o = (const rt_pm_opts *)opts;
    if (n > MAXN) return -1;
    for (int64_t r = 0; r < N; r++) {
        double out[5];
        if (pm_one(n, tabs, magv, feat, o, y + r * n, s + r * n, used + r * n, lo[r], hi[r], out)) {
            out[0] = out[1] = out[2] = out[3] = out[4] = NAN;
        }
        for (int j = 0; j < 5; j++) res[j * N + r] = out[j];
    }
    return 0;
}

/* ------------------------------------------------------------------ gate, fast path */
/* gating.gate_batch's fast path per row: all valid readings share a point.  For each row writes
 * ok (1: they do; then lo/hi is the search bracket and used = valid), else ok = 0 (the caller runs
 * the full Marzullo gate on that row). */
int rt_gate_fast(int64_t N, int n, const double *y, const double *s, const int8_t *valid, const double *a,
                 const double *b, const int8_t *mag, int8_t *ok, double *lo, double *hi) {
    int any_mag = 0;
    for (int i = 0; i < n; i++) any_mag |= mag[i];
    for (int64_t r = 0; r < N; r++) {
        const double *yr = y + r * n, *sr = s + r * n;
        const int8_t *vr = valid + r * n;
        double r_lo = -INFINITY, r_hi = INFINITY, m_lo = -INFINITY, m_hi = INFINITY;
        int nv = 0;
        for (int i = 0; i < n; i++) {
            if (!vr[i]) continue;
            nv++;
            /* h(w) in [y - s b, y - s a] */
            double l = yr[i] - sr[i] * b[i], h = yr[i] - sr[i] * a[i];
            if (mag[i]) { m_lo = l > m_lo ? l : m_lo; m_hi = h < m_hi ? h : m_hi; }
            else { r_lo = l > r_lo ? l : r_lo; r_hi = h < r_hi ? h : r_hi; }
        }
        double L, H;
        if (!any_mag) {
            L = r_lo; H = r_hi;
        } else {
            /* w >= 0 needs w in [m_lo, m_hi]; w <= 0 needs -w in it (as gate_batch) */
            double ml = m_lo > 0 ? m_lo : 0.0;
            double p_lo = r_lo > ml ? r_lo : ml;
            p_lo = p_lo > 0 ? p_lo : 0.0;
            double p_hi = r_hi < m_hi ? r_hi : m_hi;
            double n_lo = r_lo > -m_hi ? r_lo : -m_hi;
            double n_hi = r_hi < -ml ? r_hi : -ml;
            n_hi = n_hi < 0 ? n_hi : 0.0;
            int pos = p_lo <= p_hi, neg = n_lo <= n_hi;
            L = neg ? n_lo : p_lo;
            H = pos ? p_hi : n_hi;
            if (!(pos || neg)) L = INFINITY;
        }
        int good = nv > 0 && L <= H && isfinite(L) && isfinite(H);
        ok[r] = (int8_t)good;
        lo[r] = good ? L : NAN;
        hi[r] = good ? H : NAN;
    }
    return 0;
}

/* ------------------------------------------------------------------ one sample, gated */
/* The streaming hot path of one sample whose n readings are all valid: rt_gate_fast's test and, when
 * the readings share a point, the solve (which = 0: ML, 4 outputs; 1: PM, 5 outputs) on all of them, as
 * FusionBlock.gate_solve does after gate_one's fast path (same bracket, same solve).  Returns 1 with out
 * filled (NaN when the solve fails, as rt_*_solve), 0 when the fast gate does not hold (the caller then
 * gates in full), -1 for too many sensors. */
int rt_one_gated(int which, int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const void *opts,
                 const double *a, const double *b, const double *y, const double *s, double *out) {
    int8_t valid[MAXN], ok;
    double lo, hi;
    if (n > MAXN) return -1;
    for (int i = 0; i < n; i++) valid[i] = 1;
    rt_gate_fast(1, n, y, s, valid, a, b, magv, &ok, &lo, &hi);
    if (!ok) return 0;
    int nout = which ? 5 : 4;
    int bad = which ? pm_one(n, tabs, magv, feat, (const rt_pm_opts *)opts, y, s, valid, lo, hi, out)
                    : solve_one(n, tabs, magv, feat, (const rt_opts *)opts, y, s, valid, lo, hi, out);
    if (bad)
        for (int j = 0; j < nout; j++) out[j] = NAN;
    return 1;
}

/* ------------------------------------------------------------------ batch ML, all readings valid */
/* fuse()'s usual chunk in one call: for each row whose n readings are all valid, rt_gate_fast's test and,
 * when they share a point, the ML solve on all of them (as rt_one_gated) and the residuals y - h(w).
 * s = NULL: every scale 1 (fuse() without scales need not build an (N, n) array of ones).
 * ok[r] = 1: w, lo, hi, ll (N each: the outputs of rt_ml_solve, written straight into fuse()'s result) and
 * resid (N, n) rows filled; 0: the readings do not share a point (the caller gates that row in full).
 * Returns -1 for too many sensors. */
int rt_ml_fuse_valid(int64_t N, int n, const rt_tab *tabs, const int8_t *magv, const double *feat, const void *opts,
                     const double *a, const double *b, const double *y, const double *s, int8_t *ok, double *w,
                     double *lo_out, double *hi_out, double *ll, double *resid) {
    int8_t valid[MAXN];
    double ones[MAXN];
    if (n > MAXN) return -1;
    for (int i = 0; i < n; i++) { valid[i] = 1; ones[i] = 1.0; }
    for (int64_t r = 0; r < N; r++) {
        const double *yr = y + r * n, *sr = s ? s + r * n : ones;
        int8_t g;
        double lo, hi, out[4];
        rt_gate_fast(1, n, yr, sr, valid, a, b, magv, &g, &lo, &hi);
        ok[r] = g;
        if (!g) continue;
        if (solve_one(n, tabs, magv, feat, (const rt_opts *)opts, yr, sr, valid, lo, hi, out))
            out[0] = out[1] = out[2] = out[3] = NAN;
        w[r] = out[0]; lo_out[r] = out[1]; hi_out[r] = out[2]; ll[r] = out[3];
        double aw = fabs(out[0]);
        for (int i = 0; i < n; i++) resid[r * n + i] = yr[i] - (magv[i] ? aw : out[0]);
    }
    return 0;
}
