/* The per-sample fused estimate in one call (ratetable.fusion.online_native).
 *
 * Compiled after fusion_kernel.c in one translation unit (the native build concatenates the two), so it
 * calls that file's rt_gate_fast, solve_one and pm_one directly.  One rt_fz context holds a run of
 * FusedRateEstimator with built-in sensor estimators only:
 *
 *   - each sensor's per-run memory (the encoder's previous angle and sector, the tangential integral and
 *     previous reading), the previous fused rate, the sample count and time;
 *   - the laws' standard deviations by (sensor, width, key) and the fusion blocks by their key, in open-
 *     addressing hash tables that Python fills (rt_fz_put_laws, rt_fz_put_block) when a step reports a miss;
 *   - the counts of stats() and the per-sample history.
 *
 * rt_fz_step computes every sensor's estimate and bin keys with the arithmetic of the Python steppers
 * (estimators/{gyro,encoder,accelerometer}.py: the same IEEE operations in the same order), the drop
 * rule, the block key, the fast gate and the solve of rt_one_gated (ML, PM) or LSQ's weighted mean
 * (fz_lsq).  It changes nothing until the sample is done: a miss, a non-finite reading, a block without a
 * compiled solve, or readings the fast gate cannot take return to Python with the sample pending
 * (rt_fz_commit then ends it with Python's result).
 */

#include <stdlib.h>
#include <string.h>

#define FZ_MAXS 8          /* sensors of one estimator */
#define FZ_MAXH 16         /* encoder harmonics */
#define FZ_MAXSEC 32       /* encoder angular-law sectors */
#define FZ_NONE INT64_MIN  /* a key part that is Python's None */
#define FZ_LKW 5           /* law key: sensor, width, k0, k1, k2 */
#define FZ_BKW (1 + 4 * FZ_MAXS)

enum { FZ_GYRO = 0, FZ_ENCODER = 1, FZ_TANGENTIAL = 2, FZ_CENTRIPETAL = 3 };
/* rt_fz_step's returns */
enum { FZ_DONE = 0, FZ_MISS_LAW = 1, FZ_MISS_BLOCK = 2, FZ_SLOW = 3, FZ_BAD_TIME = 4, FZ_FULL = 5 };

typedef struct {
    int kind, ch;          /* ch: index of the reading in the values (0 is t) */
    double p[8];           /* gyro: b, M, floor; encoder: period, floor, corr, nh, nsec; tang: ct, floor;
                              centr: wmin, cc */
    double A[FZ_MAXH], B[FZ_MAXH];
    double lo[FZ_MAXSEC], hi[FZ_MAXSEC];
    double s[4], ns[4];    /* state, pending state: encoder prev, sec_prev, memo a, memo a_c; tang w_t, acc_prev */
} fz_sensor;

typedef struct {
    int64_t *keys;         /* cap * kw */
    int64_t *vals;         /* law: index into dv; block: slot (-1: evicted) */
    double *dv;
    int64_t cap, used, kw;
} fz_table;

typedef struct {
    int which, degraded, n, live;  /* which: 0 ML, 1 PM, 2 LSQ, -1 no compiled solve (Python) */
    const void *tabs, *mag, *feat, *opts, *a, *b;
    const double *mu, *var;        /* LSQ: the laws' means and variances */
    int64_t stamp, key[FZ_BKW];  /* (the key, not its entry: entries move when the table grows) */
} fz_block;

typedef struct {
    int n;
    fz_sensor se[FZ_MAXS];
    double T0, w0, drop_ratio;
    int coarse, record;
    /* run state */
    double w, t;
    int64_t k, held, skipped, flag_counts[4], used_counts[FZ_MAXS];
    /* tables */
    fz_table laws, bkeys;
    fz_block *blocks;
    int64_t nblocks, clock;
    /* history (Python owns the buffers) */
    double *h_w, *h_sd;
    int8_t *h_fl;
    int64_t h_len, h_cap;
    /* the pending sample */
    int nobs, obs[FZ_MAXS], nkept, kept[FZ_MAXS], bslot, finite;
    double y[FZ_MAXS], sd[FZ_MAXS], csd[FZ_MAXS], t_new, lim;
    int64_t key[FZ_MAXS][3];
} rt_fz;

/* ------------------------------------------------------------------ hash tables */
static uint64_t fz_hash(const int64_t *k, int64_t kw) {
    uint64_t h = 1469598103934665603ULL;
    for (int64_t i = 0; i < kw; i++) {
        h ^= (uint64_t)k[i];
        h *= 1099511628211ULL;
        h ^= h >> 29;
    }
    return h;
}

static int fz_table_init(fz_table *t, int64_t kw, int64_t cap) {
    t->kw = kw; t->cap = cap; t->used = 0;
    t->keys = (int64_t *)malloc(sizeof(int64_t) * cap * kw);
    t->vals = (int64_t *)malloc(sizeof(int64_t) * cap);
    t->dv = (double *)malloc(sizeof(double) * cap);
    if (!t->keys || !t->vals || !t->dv) return -1;
    for (int64_t i = 0; i < cap; i++) t->vals[i] = INT64_MIN;  /* empty */
    return 0;
}

static void fz_table_free(fz_table *t) { free(t->keys); free(t->vals); free(t->dv); }

/* index of the entry of key k, or of the empty entry where it goes */
static int64_t fz_find(const fz_table *t, const int64_t *k) {
    int64_t m = t->cap - 1, i = (int64_t)(fz_hash(k, t->kw) & (uint64_t)m);
    for (;;) {
        if (t->vals[i] == INT64_MIN) return i;
        if (!memcmp(t->keys + i * t->kw, k, sizeof(int64_t) * t->kw)) return i;
        i = (i + 1) & m;
    }
}

static int fz_grow(fz_table *t);

/* entry index of key k (inserted if new: its value INT64_MIN + 1, i.e. "present, unset"); -1 on no memory */
static int64_t fz_insert(fz_table *t, const int64_t *k) {
    if (2 * (t->used + 1) > t->cap && fz_grow(t)) return -1;
    int64_t i = fz_find(t, k);
    if (t->vals[i] == INT64_MIN) {
        memcpy(t->keys + i * t->kw, k, sizeof(int64_t) * t->kw);
        t->vals[i] = INT64_MIN + 1;
        t->used++;
    }
    return i;
}

static int fz_grow(fz_table *t) {
    fz_table n;
    if (fz_table_init(&n, t->kw, 2 * t->cap)) return -1;
    for (int64_t i = 0; i < t->cap; i++) {
        if (t->vals[i] == INT64_MIN) continue;
        int64_t j = fz_find(&n, t->keys + i * t->kw);
        memcpy(n.keys + j * n.kw, t->keys + i * t->kw, sizeof(int64_t) * n.kw);
        n.vals[j] = t->vals[i];
        n.dv[j] = t->dv[i];
        n.used++;
    }
    fz_table_free(t);
    *t = n;
    return 0;
}

/* ------------------------------------------------------------------ Python's arithmetic */
/* float % 2 pi as CPython's float_rem (the result has the divisor's sign) */
static double py_mod(double x, double y) {
    double m = fmod(x, y);
    if (m) {
        if ((y < 0) != (m < 0)) m += y;
    } else {
        m = copysign(0.0, y);
    }
    return m;
}

/* Python's // on ints */
static int64_t py_floordiv(int64_t a, int64_t b) {
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) q--;
    return q;
}

/* floor(16 log2 |x|) when |x| >= floor, else None (log_bin, inline as the steppers) */
static int64_t fz_bin(double ax, double floor_) {
    return ax >= floor_ ? (int64_t)floor(16.0 * log2(ax)) : FZ_NONE;
}

/* sensors/model.py dA0, float form: left to right, cosines first */
static double fz_dA0(const fz_sensor *e, double phi) {
    int nh = (int)e->p[3];
    double c = e->A[0] * cos(phi), s = e->B[0] * sin(phi);
    for (int k = 1; k < nh; k++) {
        c += e->A[k] * cos((double)(k + 1) * phi);
        s += e->B[k] * sin((double)(k + 1) * phi);
    }
    return c + s;
}

static int fz_sector(const fz_sensor *e, double phi) {
    double p = py_mod(phi, 6.283185307179586);
    int nsec = (int)e->p[4];
    for (int i = 0; i < nsec; i++) {
        double lo = e->lo[i], hi = e->hi[i];
        if ((lo <= hi) ? (lo <= p && p < hi) : (p >= lo || p < hi)) return i + 1;
    }
    return 0;
}

/* one sensor's estimate at sample k (conditions w, w0, T0), its fine key and pending state; 1: an estimate */
static int fz_observe(fz_sensor *e, const double *v, int64_t k, double w, double w0, double T0, double *y,
                      int64_t *key) {
    double a = v[e->ch];
    memcpy(e->ns, e->s, sizeof e->s);
    key[1] = key[2] = 0;
    switch (e->kind) {
    case FZ_GYRO:
        /* w_g = (gyro_w - b_hat) / M_hat */
        *y = (a - e->p[0]) / e->p[1];
        key[0] = fz_bin(fabs(w), e->p[2]);
        return 1;
    case FZ_ENCODER: {
        int sec = fz_sector(e, a);
        double prev = e->s[0];
        int sec_prev = (int)e->s[1];
        int corr = e->p[2] != 0.0;
        /* phi_c = phi_hat - dA0(phi_hat) */
        double a_c = corr ? a - fz_dA0(e, a) : a;
        int has = 0;
        if (k && sec_prev >= 0) {
            double p_c = e->s[2] == prev ? e->s[3] : (corr ? prev - fz_dA0(e, prev) : prev);
            /* w_enc = (phi_c[k] - phi_c[k-1]) / (T0 (1 + d_clk)) */
            *y = (a_c - p_c) / e->p[0];
            key[0] = sec_prev; key[1] = sec; key[2] = fz_bin(fabs(w), e->p[1]);
            has = 1;
        }
        e->ns[2] = a; e->ns[3] = a_c;
        e->ns[0] = a; e->ns[1] = sec;
        return has;
    }
    case FZ_TANGENTIAL:
        if (k) {
            /* trapezoid: w_t[k] = w_t[k-1] + c T0 (acc_t[k-1] + acc_t[k]) / 2 */
            e->ns[0] = e->s[0] + e->p[0] * 0.5 * (e->s[1] + a);
            e->ns[1] = a;
            *y = e->ns[0];
            double tau = fabs((double)k * T0), adw = fabs(w - w0);
            key[0] = tau >= 0.0 ? (int64_t)floor(16.0 * log2(tau)) : FZ_NONE;
            key[1] = fz_bin(adw, e->p[1]);
            return 1;
        }
        e->ns[1] = a;
        return 0;
    case FZ_CENTRIPETAL:
        if (fabs(w) >= e->p[0]) {
            double u = e->p[1] * a;
            /* w_c = sqrt(g acc_c / (M_hat K_hat r)); none where c acc_c < 0 or NaN */
            if (0.0 <= u && u < INFINITY) {
                *y = sqrt(u);
                key[0] = fz_bin(fabs(w), 1e-9);  /* W_FLOOR */
                return 1;
            }
        }
        return 0;
    }
    return 0;
}

static void fz_coarse_key(const fz_sensor *e, const int64_t *key, int64_t cw, int64_t *ck) {
    ck[0] = key[0]; ck[1] = key[1]; ck[2] = key[2];
#define CB(x) ((x) == FZ_NONE ? FZ_NONE : py_floordiv((x), cw))
    switch (e->kind) {
    case FZ_ENCODER: ck[2] = CB(key[2]); break;        /* sectors kept, rate bin coarse */
    case FZ_TANGENTIAL: ck[0] = CB(key[0]); ck[1] = CB(key[1]); break;
    default: ck[0] = CB(key[0]); break;
    }
#undef CB
}

static int fz_law(rt_fz *c, int i, int64_t width, const int64_t *key, double *sd) {
    int64_t lk[FZ_LKW] = {i, width, key[0], key[1], key[2]};
    int64_t j = fz_find(&c->laws, lk);
    if (c->laws.vals[j] == INT64_MIN) return 0;
    *sd = c->laws.dv[j];
    return 1;
}

/* ------------------------------------------------------------------ the API */
rt_fz *rt_fz_new(int n, const int *kinds, const int *chans, const double *params, const double *A,
                 const double *B, const double *lo, const double *hi, double T0, double drop_ratio, int coarse,
                 int record) {
    if (n < 1 || n > FZ_MAXS) return NULL;
    rt_fz *c = (rt_fz *)calloc(1, sizeof(rt_fz));
    if (!c) return NULL;
    c->n = n; c->T0 = T0; c->drop_ratio = drop_ratio; c->coarse = coarse; c->record = record;
    for (int i = 0; i < n; i++) {
        fz_sensor *e = &c->se[i];
        e->kind = kinds[i]; e->ch = chans[i];
        memcpy(e->p, params + 8 * i, sizeof e->p);
        memcpy(e->A, A + FZ_MAXH * i, sizeof e->A);
        memcpy(e->B, B + FZ_MAXH * i, sizeof e->B);
        memcpy(e->lo, lo + FZ_MAXSEC * i, sizeof e->lo);
        memcpy(e->hi, hi + FZ_MAXSEC * i, sizeof e->hi);
    }
    if (fz_table_init(&c->laws, FZ_LKW, 256) || fz_table_init(&c->bkeys, FZ_BKW, 64)) return NULL;
    return c;
}

void rt_fz_free(rt_fz *c) {
    if (!c) return;
    fz_table_free(&c->laws);
    fz_table_free(&c->bkeys);
    free(c->blocks);
    free(c);
}

void rt_fz_reset(rt_fz *c, double w0) {
    c->w0 = c->w = w0;
    c->t = NAN;
    c->k = c->held = c->skipped = 0;
    memset(c->flag_counts, 0, sizeof c->flag_counts);
    memset(c->used_counts, 0, sizeof c->used_counts);
    c->h_len = 0;
    for (int i = 0; i < c->n; i++) {
        fz_sensor *e = &c->se[i];
        memset(e->s, 0, sizeof e->s);
        if (e->kind == FZ_ENCODER) { e->s[0] = NAN; e->s[1] = -1; e->s[2] = e->s[3] = NAN; }
        if (e->kind == FZ_TANGENTIAL) { e->s[0] = w0; e->s[1] = NAN; }
    }
}

void rt_fz_history(rt_fz *c, double *w, double *sd, int8_t *fl, int64_t cap) {
    c->h_w = w; c->h_sd = sd; c->h_fl = fl; c->h_cap = cap;
}

void rt_fz_record(rt_fz *c, int record) { c->record = record; }

/* n laws' stds: lk[5 j ..] = (sensor i, width, key[3]) of law j, sd[j] its std (one call for a sample's
 * missing laws); -1 on no memory */
int rt_fz_put_laws(rt_fz *c, int n, const int64_t *lk, const double *sd) {
    for (int q = 0; q < n; q++) {
        int64_t j = fz_insert(&c->laws, lk + FZ_LKW * q);
        if (j < 0) return -1;
        c->laws.vals[j] = 0;
        c->laws.dv[j] = sd[q];
    }
    return 0;
}

/* the pending sample's block key (kept sensors and their coarse keys) */
static void fz_block_key(const rt_fz *c, int64_t *bk) {
    memset(bk, 0, sizeof(int64_t) * FZ_BKW);
    bk[0] = c->nkept;
    for (int j = 0; j < c->nkept; j++) {
        int o = c->kept[j], i = c->obs[o];
        int64_t ck[3];
        fz_coarse_key(&c->se[i], c->key[o], c->coarse, ck);
        bk[1 + 4 * j] = i;
        bk[2 + 4 * j] = ck[0]; bk[3 + 4 * j] = ck[1]; bk[4 + 4 * j] = ck[2];
    }
}

/* register the pending sample's block; returns its slot, and in *evicted the slot dropped to keep at most
 * max_blocks (the least recently used, as the Python path's OrderedDict), or -1; -2 on no memory */
int64_t rt_fz_put_block(rt_fz *c, int which, int degraded, int n, const void *tabs, const void *mag,
                        const void *feat, const void *opts, const void *a, const void *b, const double *mu,
                        const double *var, int64_t max_blocks, int64_t *evicted) {
    int64_t bk[FZ_BKW];
    fz_block_key(c, bk);
    int64_t j = fz_insert(&c->bkeys, bk);
    if (j < 0) return -2;
    int64_t s = -1, live = 0;
    for (int64_t q = 0; q < c->nblocks; q++) {
        if (c->blocks[q].live) live++;
        else if (s < 0) s = q;
    }
    if (s < 0) {
        fz_block *nb = (fz_block *)realloc(c->blocks, sizeof(fz_block) * (c->nblocks + 1));
        if (!nb) return -2;
        c->blocks = nb;
        s = c->nblocks++;
    }
    fz_block *b_ = &c->blocks[s];
    b_->which = which; b_->degraded = degraded; b_->n = n; b_->live = 1;
    b_->tabs = tabs; b_->mag = mag; b_->feat = feat; b_->opts = opts; b_->a = a; b_->b = b;
    b_->mu = mu; b_->var = var;
    b_->stamp = ++c->clock;
    memcpy(b_->key, bk, sizeof bk);
    c->bkeys.vals[j] = s;
    *evicted = -1;
    if (live + 1 > max_blocks) {
        int64_t v = -1;
        for (int64_t q = 0; q < c->nblocks; q++)
            if (c->blocks[q].live && (v < 0 || c->blocks[q].stamp < c->blocks[v].stamp)) v = q;
        c->blocks[v].live = 0;
        c->bkeys.vals[fz_find(&c->bkeys, c->blocks[v].key)] = -1;
        *evicted = v;
    }
    return s;
}

/* lsq.LeastSquaresFusion._solve_one, every reading used (the same operations in the same order):
 * z_i = sgn_i (y_i - mu_i s_i), iv_i = 1 / (v_i s_i s_i), w = sum iv z / sum iv, sd = (sum iv)^(-1/2) */
static void fz_lsq(int n, const int8_t *mag, const double *mu, const double *var, const double *y,
                   const double *s, double *r) {
    double num_r = 0.0, num = 0.0, den = 0.0;
    for (int i = 0; i < n; i++)
        if (!mag[i]) num_r += (y[i] - mu[i] * s[i]) / (var[i] * s[i] * s[i]);
    double sgn = num_r < 0 ? -1.0 : 1.0;
    for (int i = 0; i < n; i++) {
        double iv = 1.0 / (var[i] * s[i] * s[i]);
        double z = y[i] - mu[i] * s[i];
        num += iv * (mag[i] ? sgn * z : z);
        den += iv;
    }
    double w = num / den, sd = 1.0 / sqrt(den);
    r[0] = w; r[1] = w - 1.959963984540054 * sd; r[2] = w + 1.959963984540054 * sd; r[3] = NAN;
}

/* end the pending sample with the block's result: w (NaN: hold), its flag bits, used[j] of kept sensor j */
double rt_fz_commit(rt_fz *c, double w, int bflags, const int8_t *used) {
    for (int i = 0; i < c->n; i++) memcpy(c->se[i].s, c->se[i].ns, sizeof c->se[i].s);
    if (!isfinite(w)) {
        w = c->w;
        c->held++;
    }
    for (int f = 0; f < 4; f++)
        if (bflags & (1 << f)) c->flag_counts[f]++;
    double inv = 0.0;
    for (int j = 0; j < c->nkept; j++) {
        if (!used[j]) continue;
        int o = c->kept[j];
        c->used_counts[c->obs[o]]++;
        inv += 1.0 / (c->sd[o] * c->sd[o]);
    }
    if (c->record) {
        c->h_w[c->h_len] = w;
        c->h_sd[c->h_len] = inv > 0 ? 1.0 / sqrt(inv) : NAN;
        c->h_fl[c->h_len] = (int8_t)bflags;
        c->h_len++;
    }
    c->w = w;
    c->t = c->t_new;
    c->k++;
    return w;
}

/* One sample.  v: t and the readings (v[0] = t).  out: w; for update()'s Estimate the block's raw w, lo,
 * hi, loglik, flags, whether all readings are finite, the drop limit; from out[8] the kept readings and
 * scales (FZ_MAXS each), then every observed sensor's fine std.  info (int64): nobs, nkept, block slot,
 * the observed sensors' indices, the kept ones' observation indices, the fine keys (3 per observation).
 * Returns FZ_DONE or why Python must act (the sample stays pending, nothing changed). */
int rt_fz_step(rt_fz *c, const double *v, double *out, int64_t *info) {
    if (c->record && c->h_len >= c->h_cap) return FZ_FULL;
    double t = v[0];
    if (c->k && !(fabs((t - c->t) - c->T0) <= 1e-6 * c->T0)) return FZ_BAD_TIME;
    c->t_new = t;
    double w = c->w;
    int nobs = 0, finite = 1, miss = 0;
    double sd_min = INFINITY, sd_max = 0.0;
    for (int i = 0; i < c->n; i++) {
        double y;
        if (!fz_observe(&c->se[i], v, c->k, w, c->w0, c->T0, &y, c->key[nobs])) continue;
        double sd, csd;
        int64_t ck[3];
        fz_coarse_key(&c->se[i], c->key[nobs], c->coarse, ck);
        if (!fz_law(c, i, 1, c->key[nobs], &sd) || !fz_law(c, i, c->coarse, ck, &csd)) {
            miss = 1;
            sd = csd = NAN;
        }
        c->obs[nobs] = i; c->y[nobs] = y; c->sd[nobs] = sd; c->csd[nobs] = csd;
        if (sd < sd_min) sd_min = sd;
        if (sd > sd_max) sd_max = sd;
        if (!(-INFINITY < y && y < INFINITY)) finite = 0;
        nobs++;
    }
    c->nobs = nobs;
    c->finite = finite;
    info[0] = nobs;
    for (int o = 0; o < nobs; o++) {
        info[3 + o] = c->obs[o];
        info[3 + 2 * FZ_MAXS + 3 * o] = c->key[o][0];
        info[4 + 2 * FZ_MAXS + 3 * o] = c->key[o][1];
        info[5 + 2 * FZ_MAXS + 3 * o] = c->key[o][2];
    }
    if (miss) return FZ_MISS_LAW;
    /* leave out sensors with negligible information */
    int nk = 0;
    double lim = c->drop_ratio * sd_min;
    c->lim = lim;
    for (int o = 0; o < nobs; o++)
        if (!(nobs > 1 && sd_max > lim && c->sd[o] > lim)) c->kept[nk++] = o;
    c->nkept = nk;
    info[1] = nk;
    double ys[FZ_MAXS], sc[FZ_MAXS];
    for (int j = 0; j < nk; j++) {
        int o = c->kept[j];
        info[3 + FZ_MAXS + j] = o;
        ys[j] = c->y[o];
        /* the block's (coarse) law stretched to the fine bin's spread */
        sc[j] = c->sd[o] / c->csd[o];
        out[8 + j] = ys[j];
        out[8 + FZ_MAXS + j] = sc[j];
    }
    for (int o = 0; o < nobs; o++) out[8 + 2 * FZ_MAXS + o] = c->sd[o];
    out[6] = finite;
    out[7] = lim;
    int64_t bk[FZ_BKW];
    fz_block_key(c, bk);
    int64_t e = fz_find(&c->bkeys, bk);
    int64_t slot = c->bkeys.vals[e];
    if (slot == INT64_MIN || slot < 0) return FZ_MISS_BLOCK;
    fz_block *b = &c->blocks[slot];
    b->stamp = ++c->clock;
    c->bslot = (int)slot;
    info[2] = slot;
    if (!finite || b->degraded || b->which < 0 || nk == 0) return FZ_SLOW;
    int8_t valid[FZ_MAXS], ok;
    double lo, hi, r[5];
    for (int j = 0; j < nk; j++) valid[j] = 1;
    rt_gate_fast(1, nk, ys, sc, valid, (const double *)b->a, (const double *)b->b, (const int8_t *)b->mag, &ok,
                 &lo, &hi);
    if (!ok) return FZ_SLOW;
    int bad = 0;
    if (b->which == 2)
        fz_lsq(nk, (const int8_t *)b->mag, b->mu, b->var, ys, sc, r);
    else
        bad = b->which ? pm_one(nk, (const rt_tab *)b->tabs, (const int8_t *)b->mag, (const double *)b->feat,
                                (const rt_pm_opts *)b->opts, ys, sc, valid, lo, hi, r)
                           : solve_one(nk, (const rt_tab *)b->tabs, (const int8_t *)b->mag, (const double *)b->feat,
                                   (const rt_opts *)b->opts, ys, sc, valid, lo, hi, r);
    if (bad) r[0] = r[1] = r[2] = r[3] = NAN;
    /* gate_solve_valid's flags when every reading is used: ambiguous when all sensors see only |w| */
    int all_mag = 1;
    for (int j = 0; j < nk; j++) all_mag &= ((const int8_t *)b->mag)[j] != 0;
    int bflags = all_mag ? 2 : 0;
    out[1] = r[0]; out[2] = r[1]; out[3] = r[2]; out[4] = r[3]; out[5] = bflags;
    out[0] = rt_fz_commit(c, r[0], bflags, valid);
    return FZ_DONE;
}

/* N samples in one call, rows (N, nv) row-major as rt_fz_step's v: the step without any Python around it (the
 * benchmark of the C step alone, bench/estimator_stage.py --isolated).  w[r]: sample r's rate.  Returns the
 * number of samples done; it stops at the first one that is not (a miss, a slow sample: still pending). */
int64_t rt_fz_run(rt_fz *c, int64_t N, int nv, const double *rows, double *out, int64_t *info, double *w) {
    for (int64_t r = 0; r < N; r++) {
        if (rt_fz_step(c, rows + r * nv, out, info)) return r;
        w[r] = out[0];
    }
    return N;
}

/* a lost frame at time t: each sensor advances past it (encoder: no difference next; tangential: the
 * previous acceleration held), the fused estimate is held.  Returns FZ_BAD_TIME when t is not one period on. */
int rt_fz_skip(rt_fz *c, double t) {
    if (c->k && !(fabs((t - c->t) - c->T0) <= 1e-6 * c->T0)) return FZ_BAD_TIME;
    for (int i = 0; i < c->n; i++) {
        fz_sensor *e = &c->se[i];
        if (e->kind == FZ_ENCODER) { e->s[0] = NAN; e->s[1] = -1; }
        if (e->kind == FZ_TANGENTIAL && c->k && isfinite(e->s[1])) e->s[0] += e->p[0] * e->s[1];
    }
    c->skipped++;
    c->t = t;
    c->k++;
    return 0;
}

/* counts: k, held, skipped, flag_counts[4], h_len, used_counts[n]; doubles: w, t */
void rt_fz_counts(const rt_fz *c, int64_t *ic, double *dc) {
    ic[0] = c->k; ic[1] = c->held; ic[2] = c->skipped;
    for (int f = 0; f < 4; f++) ic[3 + f] = c->flag_counts[f];
    ic[7] = c->h_len;
    for (int i = 0; i < c->n; i++) ic[8 + i] = c->used_counts[i];
    dc[0] = c->w; dc[1] = c->t;
}
