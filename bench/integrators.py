"""Issue 20 item 3: would an L-stable one-step integrator take the 1 ms period faster than RK4, and keep
the accuracy?  A study, not a product path: nothing here is used by the loop.

Accuracy.  The closed PI rate loop of ``bench/closed_loop.py`` (default gains, 1 kHz) on the hand-written
table ODE of ``tests/_support/physics.py`` (FMU parameters), each candidate one-step method taking every
period with the command held, against ``reference_closed_loop`` (DOP853, rtol 1e-10 between samples).
Two scenarios:

* ``ramp``  — the closed-loop benchmark's reference (0 -> 1 deg/s in 1 s, hold), 3 s: the linear regime;
* ``harsh`` — steps of +0.5 rad/s, -0.3 rad/s, then 1e-4 rad/s, 1.5 s: through the amplifier's smooth
  current limit (R_lim fold-back, p = 8) and twice through zero rate (Coulomb friction smoothed over
  w_eps = 1e-3 rad/s).

Candidates: classical RK4 with 1, 2, 4 (the product's default), 8, 16 substeps; the exponential Rosenbrock-Euler
method (``exprb2``, order 2, exact for a linear system under a held input) and ``exprb32`` (order 3, its
correction 2 h phi_3(hJ) D is the embedded error estimate), with 1 and 2 steps per period and the Jacobian
by central differences.  Figure: max over the run of |x - x_ref| / max|x_ref|, per state (phi, w, i).

Cost.  In this process: one derivative evaluation of the real FMU through the C helper (RK4 substeps 16
minus 1, per substep / 4), and one exp of the 4x4 and 6x6 augmented matrices the exponential methods need
(Pade 7, scaling and squaring, ``bench/_expm.c``, gcc -O2).  exprb2 needs f, a Jacobian (3 more f with
forward differences, 6 central) and one 4x4 exp per step; exprb32 adds one f and a 6x6 exp.

Run: ``python bench/integrators.py``.  Prints BENCH-FIGURE lines.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from _figures import figure  # noqa: E402  (bench/ is on sys.path)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _support import physics  # noqa: E402
from _support.reference_loop import reference_closed_loop  # noqa: E402

from ratetable._native import build_shared_library  # noqa: E402
from ratetable.compiler.build import ensure_fmu  # noqa: E402
from ratetable.defaults import CONTROLLER  # noqa: E402
from ratetable.plant import Plant  # noqa: E402
from ratetable.source.fmu_table import FmuTable  # noqa: E402
from ratetable.units import DEG  # noqa: E402

DT = 1e-3
KP, KI, VLIM, TTRACK = CONTROLLER["kp"], CONTROLLER["ki"], CONTROLLER["v_limit"], CONTROLLER["t_track"]


def scenarios():
    def ramp(t):
        return min(t, 1.0) * DEG

    def harsh(t):
        return 0.5 if t < 0.5 else (-0.3 if t < 1.0 else 1e-4)

    return {"ramp": (ramp, 3.0), "harsh": (harsh, 1.5)}


class Ode:
    """f(x) of the hand-written table ODE with the inputs held; central-difference Jacobian."""

    def __init__(self, p):
        self.p = p
        self.u = {"v_cmd": 0.0, "tau_dist": 0.0}

    def f(self, x):
        return np.array(physics.rhs(x, self.u, self.p))

    def jac(self, x):
        n = len(x)
        J = np.empty((n, n))
        for k in range(n):
            h = 1e-6 * max(1.0, abs(x[k]))
            e = np.zeros(n)
            e[k] = h
            J[:, k] = (self.f(x + e) - self.f(x - e)) / (2 * h)
        return J


def rk4(ode, x, h, n):
    hs = h / n
    for _ in range(n):
        k1 = ode.f(x)
        k2 = ode.f(x + 0.5 * hs * k1)
        k3 = ode.f(x + 0.5 * hs * k2)
        k4 = ode.f(x + hs * k3)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _phi_times(J, v, h, k):
    """h phi_k(h J) v: the last column of exp([[hJ, h v e_1^T], [0, S]]), S the (k x k) shift matrix
    (ones above the diagonal), holds phi_k(hJ) (h v) in its first n rows."""
    n = len(v)
    A = np.zeros((n + k, n + k))
    A[:n, :n] = h * J
    A[:n, n] = h * v
    for j in range(k - 1):
        A[n + j, n + j + 1] = 1.0
    return expm(A)[:n, n + k - 1]


def exprb(ode, x, h, n, order):
    hs = h / n
    for _ in range(n):
        f0 = ode.f(x)
        J = ode.jac(x)
        u2 = x + _phi_times(J, f0, hs, 1)
        if order == 2:
            x = u2
            continue
        d = ode.f(u2) - f0 - J @ (u2 - x)
        x = u2 + 2 * _phi_times(J, d, hs, 3)
    return x


def closed_loop(ode, step, w_ref, n):
    """The discrete PI of reference_closed_loop (same order of operations), plant advanced by ``step``."""
    x = np.zeros(3)
    xs = np.empty((n + 1, 3))
    xs[0] = x
    integ = 0.0
    for k in range(n):
        e = w_ref(k * DT) - x[1]
        v_star = KP * e + integ
        v = min(max(v_star, -VLIM), VLIM)
        integ = integ + DT * (KI * e + (v - v_star) / TTRACK)
        ode.u["v_cmd"] = v
        x = step(ode, x, DT)
        xs[k + 1] = x
    return xs


METHODS = {
    "rk4/1": lambda o, x, h: rk4(o, x, h, 1),
    "rk4/2": lambda o, x, h: rk4(o, x, h, 2),
    "rk4/4": lambda o, x, h: rk4(o, x, h, 4),
    "rk4/8": lambda o, x, h: rk4(o, x, h, 8),
    "rk4/16": lambda o, x, h: rk4(o, x, h, 16),
    "exprb2/1": lambda o, x, h: exprb(o, x, h, 1, 2),
    "exprb2/2": lambda o, x, h: exprb(o, x, h, 2, 2),
    "exprb32/1": lambda o, x, h: exprb(o, x, h, 1, 3),
    "exprb32/2": lambda o, x, h: exprb(o, x, h, 2, 3),
}


def accuracy(params):
    out = {}
    for name, (w_ref, seconds) in scenarios().items():
        n = int(round(seconds / DT))
        ref = reference_closed_loop(params, w_ref, dt=DT, n=n, kp=KP, ki=KI, v_limit=VLIM, t_track=TTRACK)
        scale = np.abs(ref.x).max(axis=0)
        print(f"\n{name}: {seconds:g} s, max |x_ref| = phi {scale[0]:.3g} rad, w {scale[1]:.3g} rad/s, "
              f"i {scale[2]:.3g} A")
        print(f"  {'method':10s} {'phi':>9s} {'w':>9s} {'i':>9s}   (max |x - x_ref| / max |x_ref|)")
        for m, step in METHODS.items():
            try:
                with np.errstate(over="raise", invalid="raise"):
                    xs = closed_loop(Ode(params), step, w_ref, n)
                err = np.abs(xs - ref.x).max(axis=0) / scale
            except (OverflowError, FloatingPointError):  # the method is unstable at this step
                err = np.full(3, np.inf)
            out[(name, m)] = err
            print(f"  {m:10s} " + " ".join(f"{e:9.2e}" for e in err))
    return out


def rhs_cost(fmu, periods=3000, rounds=3):
    """Seconds per derivative evaluation of the real FMU via the C helper: (16 - 1 substeps) / 15 / 4."""
    best = {1: math.inf, 16: math.inf}
    with FmuTable(Plant(fmu, solver="rk4", backend="c")) as table:
        table.open(DT, periods * 2 * rounds)
        table.activate()
        table._hold[0] = 1.0
        adv, cref, ptr = table._rt_advance, table._cref, table._hold_ptr
        k = 0
        for _ in range(rounds):
            for nsub in (1, 16):
                t0 = time.perf_counter()
                for _ in range(periods):
                    k += 1
                    if adv(cref, ptr, k * DT, nsub):
                        raise RuntimeError(f"rt_advance failed at period {k}")
                best[nsub] = min(best[nsub], (time.perf_counter() - t0) / periods)
        table.stop()
    per_substep = (best[16] - best[1]) / 15
    return per_substep / 4, best[1] - per_substep


def expm_cost(reps=100_000):
    src = (Path(__file__).resolve().parent / "_expm.c").read_bytes()
    so = build_shared_library(src, "_expm.c", "librt_expm_bench.so", ("-O2", "-shared", "-fPIC", "-std=gnu99"),
                              ("-lm",), what="the expm cost study")
    lib = ctypes.CDLL(str(so))
    lib.rt_expm_time.restype = ctypes.c_double
    lib.rt_expm_time.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p]
    lib.rt_expm.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
    out = {}
    for m in (4, 6):
        # a table Jacobian times h = 1 ms inside the current limit (the stiff case), augmented
        A = np.zeros((m, m))
        A[0, 1] = 1e-3
        A[1, 1], A[1, 2] = -0.02, 1.5e-3
        A[2, 1], A[2, 2] = -0.75, -26.0
        A[:3, 3] = 1e-3
        for j in range(3, m - 1):
            A[j, j + 1] = 1.0
        E = np.empty((m, m))
        lib.rt_expm(m, A.ctypes.data, E.ctypes.data)
        err = np.abs(E - expm(A)).max() / np.abs(expm(A)).max()
        if not err < 1e-12:
            raise RuntimeError(f"rt_expm({m}) differs from scipy's expm by {err:.1e} (relative)")
        sink = ctypes.c_double(0.0)
        t = min(lib.rt_expm_time(m, A.ctypes.data, reps, ctypes.byref(sink)) for _ in range(3)) / reps
        out[m] = t
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-accuracy", action="store_true", help="only the cost figures")
    args = ap.parse_args(argv)
    fmu = ensure_fmu()
    params = Plant(fmu).parameters
    if not args.skip_accuracy:
        acc = accuracy(params)
        for (scen, m), err in acc.items():
            if m in ("rk4/4", "rk4/16", "exprb2/1", "exprb32/1"):
                figure(f"integrators {scen} {m} max rel error", float(err.max()), "",
                       target="<= 1e-6", met=bool(err.max() <= 1e-6), note="max over phi, w, i")
    t_rhs, t_fixed = rhs_cost(fmu)
    t_exp = expm_cost()
    rk4_4 = 16 * t_rhs
    exprb2 = 4 * t_rhs + t_exp[4]        # f + forward-difference Jacobian + one 4x4 exp
    exprb32 = 5 * t_rhs + t_exp[4] + t_exp[6]
    print(f"\ncost in this process (load {__import__('os').getloadavg()[0]:.2f}):")
    print(f"  one FMU derivative evaluation via the C helper   {t_rhs * 1e6:7.3f} us")
    print(f"  fixed cost of one rt_advance call (Python + FMI)  {t_fixed * 1e6:7.3f} us")
    print(f"  4x4 exp {t_exp[4] * 1e6:.3f} us = {t_exp[4] / t_rhs:.1f} evaluations; "
          f"6x6 exp {t_exp[6] * 1e6:.3f} us = {t_exp[6] / t_rhs:.1f}")
    print(f"  integrator work per 1 ms period: rk4/4 {rk4_4 * 1e6:.2f} us, exprb2/1 {exprb2 * 1e6:.2f} us, "
          f"exprb32/1 {exprb32 * 1e6:.2f} us")
    figure("integrators expm 4x4 / FMU derivative evaluation", round(t_exp[4] / t_rhs, 2), "x")
    figure("integrators exprb2/1 work / rk4/4 work per period", round(exprb2 / rk4_4, 3), "x",
           note="integrator work only; the fixed call cost is the same for both")
    figure("integrators exprb32/1 work / rk4/4 work per period", round(exprb32 / rk4_4, 3), "x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
