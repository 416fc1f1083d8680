/* Matrix exponential by scaling and squaring with the (7,7) Pade approximant (Higham 2005,
 * "The scaling and squaring method for the matrix exponential revisited", theta_7 = 0.9504),
 * for the cost study of bench/integrators.py only: an exponential one-step integrator needs one
 * exp of an (n+1)x(n+1) or (n+3)x(n+3) augmented matrix per step.  n <= 8. */
#include <math.h>
#include <string.h>
#include <stdint.h>
#include <time.h>

static void mm(int n, const double *A, const double *B, double *C) {
  for (int i = 0; i < n; i++)
    for (int j = 0; j < n; j++) {
      double s = 0.0;
      for (int k = 0; k < n; k++) s += A[i * n + k] * B[k * n + j];
      C[i * n + j] = s;
    }
}

/* Q <- P^{-1} Q (n right-hand sides), Gaussian elimination with partial pivoting; P is overwritten. */
static void solve(int n, double *P, double *Q) {
  for (int k = 0; k < n; k++) {
    int p = k;
    for (int i = k + 1; i < n; i++)
      if (fabs(P[i * n + k]) > fabs(P[p * n + k])) p = i;
    if (p != k)
      for (int j = 0; j < n; j++) {
        double t = P[k * n + j]; P[k * n + j] = P[p * n + j]; P[p * n + j] = t;
        t = Q[k * n + j]; Q[k * n + j] = Q[p * n + j]; Q[p * n + j] = t;
      }
    for (int i = k + 1; i < n; i++) {
      double f = P[i * n + k] / P[k * n + k];
      for (int j = k; j < n; j++) P[i * n + j] -= f * P[k * n + j];
      for (int j = 0; j < n; j++) Q[i * n + j] -= f * Q[k * n + j];
    }
  }
  for (int k = n - 1; k >= 0; k--)
    for (int j = 0; j < n; j++) {
      double s = Q[k * n + j];
      for (int i = k + 1; i < n; i++) s -= P[k * n + i] * Q[i * n + j];
      Q[k * n + j] = s / P[k * n + k];
    }
}

void rt_expm(int n, const double *A0, double *E) {
  static const double b[8] = {17297280., 8648640., 1995840., 277200., 25200., 1512., 56., 1.};
  double A[64], A2[64], A4[64], A6[64], U[64], V[64], T[64], P[64];
  double nrm = 0.0;
  int s = 0;
  for (int j = 0; j < n; j++) {
    double c = 0.0;
    for (int i = 0; i < n; i++) c += fabs(A0[i * n + j]);
    if (c > nrm) nrm = c;
  }
  if (nrm > 0.9504) s = (int)ceil(log2(nrm / 0.9504));
  const double sc = ldexp(1.0, -s);
  for (int i = 0; i < n * n; i++) A[i] = A0[i] * sc;
  mm(n, A, A, A2); mm(n, A2, A2, A4); mm(n, A4, A2, A6);
  for (int i = 0; i < n * n; i++) {
    const double I = (i % (n + 1) == 0) ? 1.0 : 0.0;
    T[i] = b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i] + b[1] * I;
    V[i] = b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i] + b[0] * I;
  }
  mm(n, A, T, U);
  for (int i = 0; i < n * n; i++) { P[i] = V[i] - U[i]; E[i] = V[i] + U[i]; }
  solve(n, P, E);
  for (int k = 0; k < s; k++) { mm(n, E, E, T); memcpy(E, T, sizeof(double) * (size_t)(n * n)); }
}

/* Seconds for `reps` exps of A (its (0,0) entry perturbed each time so nothing is hoisted). */
double rt_expm_time(int n, const double *A0, int64_t reps, double *sink) {
  double A[64], E[64];
  struct timespec t0, t1;
  memcpy(A, A0, sizeof(double) * (size_t)(n * n));
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (int64_t r = 0; r < reps; r++) {
    A[0] = A0[0] - 1e-12 * (double)r;
    rt_expm(n, A, E);
    *sink += E[n - 1];
  }
  clock_gettime(CLOCK_MONOTONIC, &t1);
  return (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
}
