/* The built-in control laws inside the period loop, in C (compiled after rk4.c, in the same library).
 *
 * Part of ratetable (ratetable.plant.native, ratetable.loop.compiled).  rt_loop runs a whole chunk of
 * control periods in one call: per period it samples the outputs (rt_sample, the noise inputs read from
 * the frame row), computes the law on the row's measurements, holds the command and integrates to the
 * next period (rt_advance), and writes the command and the reference into the chunk's arrays.  The
 * references (w_ref, the profile's phi_ref, the feed-forward v_ff) are sampled per chunk in Python.
 *
 * Each law is the Python controller's update, operation for operation and in the same order (IEEE
 * double, no contraction: compiled with -ffp-contract=off), so both give the same trajectory:
 *   RT_LAW_PI          ratetable.loop.PIRateController (and control.ModelPIController without model ff)
 *   RT_LAW_PI_POS      ratetable.control.PositionPIController
 *   RT_LAW_PID(_POS)   ratetable.control.PIDController, rate (position) mode
 *   RT_LAW_LQR(_POS)   ratetable.control.LQRController, rate (position) mode
 * with the feed-forward of the Python controller: none, a profile's v_ff (sampled per chunk) or the model's
 * (ratetable.control.feedforward.ModelFeedForward at the measured angle, its CasADi function generated as C
 * and called through ff_fn, with the same convergence check).
 * A change to one of those update()s must be made here too (tests/loop/test_compiled.py compares them).
 */

#include <math.h>

/* the CasADi-generated feed-forward: (phi, w, a) -> (i_ff, v_ff, Newton residual) */
typedef int (*rt_ff_t)(const double **arg, double **res, long long *iw, double *w, int mem);
#define RT_MAXFFW 256
enum { RT_FF_NONE = 0, RT_FF_PROFILE = 1, RT_FF_MODEL = 2 };
/* rt_loop's return code when the model feed-forward did not converge (ConfigError in Python) */
enum { RT_FF_FAILED = 200 };

enum { RT_LAW_PI = 1, RT_LAW_PI_POS = 2, RT_LAW_PID = 3, RT_LAW_PID_POS = 4, RT_LAW_LQR = 5, RT_LAW_LQR_POS = 6 };

/* Mirrored field by field by ratetable.plant.native.RtLaw. */
typedef struct {
  int64_t kind;
  int64_t col_y;       /* frame column of the rate feedback */
  int64_t col_phi;     /* of the angle feedback (synchronised laws) */
  int64_t col_i;       /* of the motor current (LQR) */
  int64_t has_ff;      /* PI: add v_ff (the Python controller has a feed-forward) */
  int64_t has_phi_ref; /* the reference gives phi_ref (else the running sum of dt w_ref) */
  double dt, kp, ki, kd, t_filter, d_weight, v_limit, t_track, k_w, k_i, k_z, k_phi;
  /* state, as the Python controller's attributes */
  double integral, z, d, u_prev, phi_off, phi_sum, w_ref, phi_ref;
  int64_t has_u_prev, has_phi_off, saturated;
  /* feed-forward */
  int64_t ff_mode;        /* RT_FF_*; PI rate: has_ff says whether v_ff is added */
  int64_t needs_current;  /* LQR: i_ff from the model */
  double ff_lead;
  void *ff_fn;            /* rt_ff_t of the model feed-forward */
  double ff_work[RT_MAXFFW];
  double ff_fail[4];      /* phi, w, a, residual of a failed feed-forward */
} rt_law;

/* (i_ff, v_ff) = ff(phi, w, a); nonzero when the voltage Newton did not converge (as ModelFeedForward.__call__) */
static int rt_ff(rt_law *L, double phi, double w, double a, double *i_ff, double *v_ff) {
  const double *arg[3] = {&phi, &w, &a};
  double out[3];
  double *res[3] = {&out[0], &out[1], &out[2]};
  ((rt_ff_t)L->ff_fn)(arg, res, NULL, L->ff_work, 0);
  if (!(isfinite(out[1]) && fabs(out[2]) < 1e-9 * (1.0 + fabs(out[1])))) {
    L->ff_fail[0] = phi, L->ff_fail[1] = w, L->ff_fail[2] = a, L->ff_fail[3] = out[2];
    return 1;
  }
  *i_ff = out[0];
  *v_ff = out[1];
  return 0;
}

#define RT_MAXSEC 16
#define RT_MAXHARM 8

/* The encoder noise input of a sample from the true angle (ratetable.source.noise.SensorNoise.sample:
 * its law index, then n_enc = Q(phi + dA0(phi) + e_i[k]) - (phi + dA0(phi)), Python's float operations).
 * Mirrored by ratetable.plant.native.RtEncoder. */
typedef struct {
  int64_t n_sec;
  double lo[RT_MAXSEC], hi[RT_MAXSEC];  /* sectors of the angular law, in order (law index 1..n_sec) */
  int64_t n_harm;
  double A[RT_MAXHARM], B[RT_MAXHARM];  /* dA0 = sum A_k cos(k phi) + B_k sin(k phi) */
  double q;                             /* quantum [rad]; <= 0: not quantised */
  int64_t ix;                           /* state index of the true angle */
  int64_t col;                          /* frame column of n_enc */
  const double *e;                      /* unquantised errors e_i of the chunk's rows: e[i * e_stride + row] */
  int64_t e_stride;
} rt_enc;

static double rt_pymod(double x, double m) { /* Python's float x % m */
  double r = fmod(x, m);
  if (r != 0.0) {
    if ((m < 0) != (r < 0)) r += m;
  } else {
    r = copysign(0.0, m);
  }
  return r;
}

static double rt_n_enc(const rt_enc *E, double phi, int64_t row) {
  const double p = rt_pymod(phi, 2.0 * 3.141592653589793);
  int64_t i, law = 0;
  for (i = 0; i < E->n_sec; ++i) {
    const double lo = E->lo[i], hi = E->hi[i];
    if ((lo <= hi) ? (lo <= p && p < hi) : (p >= lo || p < hi)) {
      law = i + 1;
      break;
    }
  }
  const double e = E->e[law * E->e_stride + row];
  if (!(E->q > 0.0)) return e;
  double c = E->A[0] * cos(phi), s = E->B[0] * sin(phi);
  for (i = 1; i < E->n_harm; ++i) {
    c += E->A[i] * cos((double)(i + 1) * phi);
    s += E->B[i] * sin((double)(i + 1) * phi);
  }
  const double tr = phi + (c + s);
  /* Q(x) = q round(x / q), half to even (rint in the default rounding mode) */
  return E->q * rint((tr + e) / E->q) - tr;
}

/* The per-period path's noise inputs of one sample (FmuTable._read_native with SensorNoise): n_enc from the
 * true angle c->x[E->ix] as rt_loop (E->e: the chunk's unquantised errors, row `row`), the other three from
 * the chunk's rows (SensorNoise.rows: (m, 4) row-major, column 0 unused), written to out[0..3]. */
void rt_noise_row(const rt_ctx *c, const rt_enc *E, const double *rows, int64_t row, double *out) {
  out[0] = rt_n_enc(E, c->x[E->ix], row);
  out[1] = rows[4 * row + 1];
  out[2] = rows[4 * row + 2];
  out[3] = rows[4 * row + 3];
}

static double rt_clip(rt_law *L, double v_star) {
  /* v = min(max(v*, -v_limit), v_limit), Python's min/max (a NaN passes through) */
  double v = v_star;
  if (-L->v_limit > v) v = -L->v_limit;
  if (L->v_limit < v) v = L->v_limit;
  L->saturated = v != v_star;
  return v;
}

/* The synchronised laws' reference angle (control.controllers._Synchronised._reference). */
static double rt_phi_ref(rt_law *L, double w_r, double phi_r, double phi_m) {
  const double base = L->has_phi_ref ? phi_r : L->phi_sum;
  if (!L->has_phi_off) {
    L->phi_off = phi_m - base;
    L->has_phi_off = 1;
  }
  L->phi_ref = base + L->phi_off;
  if (!L->has_phi_ref) L->phi_sum += L->dt * w_r;  /* phi_ref+ = phi_ref + dt w_ref */
  return L->phi_ref;
}

/* The command of one period from the row's measurements into *v; nonzero: the feed-forward failed.
 * r: the period's references w_r, phi_r, v_ff (a profile's, at its lead), a_r, and w_l, a_l at t + ff_lead. */
static int rt_law_update(rt_law *L, const double *row, const double *r, int64_t rs, double *v_out) {
  const double y = row[L->col_y];
  const double w_r = r[0], phi_r = r[rs], a_r = r[3 * rs], w_l = r[4 * rs], a_l = r[5 * rs];
  double v_star, v, e, i_ff = 0.0, v_ff = 0.0, i_dummy;
  L->w_ref = w_r;
  if (L->kind == RT_LAW_PI) {
    e = w_r - y;
    v_star = L->kp * e + L->integral;
    if (L->has_ff) {
      if (L->ff_mode == RT_FF_MODEL) { /* ModelPIController._v_ff: the model ahead by ff_lead */
        if (rt_ff(L, row[L->col_phi] + L->ff_lead * w_l, w_l, a_l, &i_dummy, &v_ff)) return 1;
      } else {
        v_ff = r[2 * rs];
      }
      v_star += v_ff;
    }
    v = rt_clip(L, v_star);
    /* I += dt (ki e + (v - v*) / t_track) */
    L->integral += L->dt * (L->ki * e + (v - v_star) / L->t_track);
    *v_out = v;
    return 0;
  }
  const double phi_m = row[L->col_phi];
  const double phi_ref = rt_phi_ref(L, w_r, phi_r, phi_m);
  /* _Synchronised._reference: the current reference now (LQR), the command ahead */
  if (L->ff_mode != RT_FF_NONE) {
    if (L->needs_current || (L->ff_mode == RT_FF_MODEL && L->ff_lead == 0.0))
      if (rt_ff(L, phi_m, w_r, a_r, &i_ff, &v_ff)) return 1;
    if (L->ff_mode == RT_FF_MODEL && L->ff_lead > 0.0) {
      if (rt_ff(L, phi_m + L->ff_lead * w_l, w_l, a_l, &i_dummy, &v_ff)) return 1;
    } else if (L->ff_mode == RT_FF_PROFILE) {
      v_ff = r[2 * rs];
    }
  }
  if (L->kind == RT_LAW_PI_POS) {
    v_star = v_ff + L->kp * (w_r - y) + L->ki * (phi_ref - phi_m);
    v = rt_clip(L, v_star);
    L->phi_off += L->dt * (v - v_star) / (L->ki * L->t_track);
    *v_out = v;
    return 0;
  }
  if (L->kind == RT_LAW_PID || L->kind == RT_LAW_PID_POS) {
    const double u = y - L->d_weight * w_r;
    if (!L->has_u_prev) {
      L->u_prev = u;
      L->has_u_prev = 1;
    }
    /* d = (tf d + u - u_prev) / (tf + dt) */
    L->d = (L->t_filter * L->d + u - L->u_prev) / (L->t_filter + L->dt);
    L->u_prev = u;
    e = w_r - y;
    v_star = v_ff + L->kp * e - L->kd * L->d;
    if (L->kind == RT_LAW_PID)
      v_star += L->integral;
    else
      v_star += L->ki * (phi_ref - phi_m);
    v = rt_clip(L, v_star);
    if (L->kind == RT_LAW_PID)
      L->integral += L->dt * (L->ki * e + (v - v_star) / L->t_track);
    else
      L->phi_off += L->dt * (v - v_star) / (L->ki * L->t_track);
    *v_out = v;
    return 0;
  }
  /* LQR: v* = v_ff - k_w e_w - k_i e_i - k_z z [- k_phi e_phi] */
  const double e_w = y - w_r;
  const double e_i = row[L->col_i] - i_ff;
  v_star = v_ff - L->k_w * e_w - L->k_i * e_i - L->k_z * L->z;
  if (L->kind == RT_LAW_LQR_POS) {
    e = phi_m - phi_ref;
    v_star -= L->k_phi * e;
  } else {
    e = e_w;
  }
  v = rt_clip(L, v_star);
  if (L->kind == RT_LAW_LQR_POS && L->k_phi != 0.0) {
    L->phi_off += L->dt * (v - v_star) / (L->k_phi * L->t_track);
    L->z += L->dt * e;
  } else {
    /* z+ = z + dt e - dt (v - v*) / (k_z t_track) */
    L->z += L->dt * e - L->dt * (v - v_star) / (L->k_z * L->t_track);
  }
  *v_out = v;
  return 0;
}

/* Periods k0 .. k0 + m - 1 of a chunk: row i of the frame block (stride doubles apart) gets the
 * outputs of sample k0 + i (noise read from its columns col_noise..), the command is held with the
 * disturbance of column col_tau (< 0: none) in hold[0], hold[1]; w_ref_out, v_out get the period's
 * reference and command; refs holds the references of the rows (6 rows of ref_stride values, see
 * rt_law_update); enc (NULL: none) writes each row's encoder noise from the true angle first.  Returns
 * 0, or the code that ended the chunk (rt_sample's, rt_advance's, RT_FF_FAILED), with *done the rows
 * complete: on RT_STEP_EVENT the period that raised it is complete (the rest of its step is Python's),
 * otherwise the failing period is not. */
int rt_loop(rt_ctx *c, rt_law *L, const rt_enc *enc, double *hold, double *base, int64_t stride, int64_t col_noise,
            int64_t col_tau, int64_t k0, int64_t m, double dt, int64_t nsub, const double *refs, int64_t ref_stride,
            double *w_ref_out, double *v_out, int64_t *done) {
  int64_t i;
  int rc;
  double v;
  for (i = 0; i < m; ++i) {
    double *row = base + i * stride;
    if (enc) row[enc->col] = rt_n_enc(enc, c->x[enc->ix], i);
    if ((rc = rt_sample(c, row + col_noise, row + 1))) {
      *done = i;
      return rc;
    }
    if (rt_law_update(L, row, refs + i, ref_stride, &v)) {
      *done = i;
      return RT_FF_FAILED;
    }
    hold[0] = v;
    if (col_tau >= 0) hold[1] = row[col_tau];
    rc = rt_advance(c, hold, (double)(k0 + i + 1) * dt, nsub);
    if (rc && rc != RT_STEP_EVENT) {
      *done = i;
      return rc;
    }
    v_out[i] = v;
    w_ref_out[i] = L->w_ref;
    if (rc) {
      *done = i + 1;
      return rc;
    }
  }
  *done = m;
  return 0;
}
