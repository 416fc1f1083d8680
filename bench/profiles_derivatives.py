"""Benchmark: the profile OCP's derivative evaluations, assembled blocks against nlpsol's own (issue 20 item 5).

The same NLP built three times in one process (:class:`ratetable.profiles.ocp.ShootingProblem` with
``derivatives='casadi'``, nlpsol's automatic derivatives over the MX graph, the code before; with
``'assembled'``, the per-element blocks of :mod:`ratetable.profiles.ocp_derivatives`, the default; and
that with ``linear_bounds=True``, the node voltage/current/rate limits as variable bounds), all compiled
(:mod:`ratetable.profiles.ocp_cache`, ``wait``: the first run compiles, for minutes), then the same
solves alternated between them.  The solves' data are recorded from a public request
(:func:`ratetable.profiles.min_time` / :func:`min_jerk` with ``N`` given: its problem data, limits, scales
and hand guess); each replay is a cold solve from that guess.  Printed per problem and variant, from
``solver.stats()``: milliseconds per call of each evaluation (objective, constraints, gradient, Jacobian,
Hessian), evaluation milliseconds per IPOPT iteration, the whole IPOPT call, iterations; and the largest
differences between the two solutions.

Usage: ``python bench/profiles_derivatives.py [--reps 3]``.  Use a private cache directory
(``RATETABLE_CACHE_DIR``) for a first measurement; the load is printed beside the figures.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ratetable.profiles import Limits, SymbolicPlant, min_jerk, min_time
from ratetable.profiles import ocp as ocp_mod
from ratetable.profiles.ocp_cache import ENV_MODE, cache_dir
from ratetable.units import DEG
from _figures import figure  # noqa: E402  (bench/ is sys.path[0])

#: Limits of bench/profiles.py (SI).
A_MAX, J_MAX = 1200 * DEG, 20000 * DEG
#: Evaluations: nlpsol's function names -> short labels.
EVALS = {"nlp_f": "f", "nlp_g": "g", "nlp_grad_f": "grad_f", "nlp_jac_g": "jac_g", "nlp_hess_l": "hess"}
#: name -> (derivatives, node limits as variable bounds); "before" is the formulation before issue 20 item 5.
VARIANTS = {"before": ("casadi", False), "assembled": ("assembled", False), "assembled+bounds": ("assembled", True)}
CASES = (("min-time", 300, (0.0, 200 * DEG)), ("min-jerk", 600, (0.0, 200 * DEG, 0.5)))


def load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def record(plant, limits, kind, N, req):
    """(problem, solve args, solve kwargs) of the last OCP solve a public request makes."""
    calls = []
    orig = ocp_mod.ShootingProblem.solve

    def spy(self, *args, **kw):
        calls.append((self, args, kw))
        return orig(self, *args, **kw)

    ocp_mod.ShootingProblem.solve = spy
    try:
        if kind == "min-time":
            min_time(plant, *req, limits, N=N)
        else:
            min_jerk(plant, req[0], req[1], req[2], limits, N=N)
    finally:
        ocp_mod.ShootingProblem.solve = orig
    return calls[-1]


def timed(prob, args, kw):
    res = prob.solve(*args, **{**kw, "warm": False, "key": None})
    st = prob.solver.current().stats()
    ev = {lab: (st.get(f"t_wall_{name}", 0.0), st.get(f"n_call_{name}", 0)) for name, lab in EVALS.items()}
    return res, ev, st


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="solves per variant and problem (default 3)")
    args = ap.parse_args(argv)
    os.environ[ENV_MODE] = "wait"
    plant = SymbolicPlant.from_model()
    limits = Limits.from_plant(plant, a_max=A_MAX, j_max=J_MAX)
    print(f"compiled solvers: {cache_dir()}; {os.cpu_count()} CPUs visible, load average {load()}")
    for kind, N, req in CASES:
        prob0, sargs, skw = record(plant, limits, kind, N, req)
        op = sargs[0]
        probs = {}
        for mode, (deriv, bounds) in VARIANTS.items():
            t0 = time.perf_counter()
            probs[mode] = ocp_mod.ShootingProblem(op, prob0.kind, prob0.N, prob0.n_sub, prob0.families,
                                                  derivatives=deriv, linear_bounds=bounds)
            probs[mode].solve(*sargs, **{**skw, "warm": False, "key": None})  # compiles (or loads) its solver
            print(f"{kind} N = {prob0.N}, {prob0.n_sub} substeps, {mode}: build + first solve "
                  f"{time.perf_counter() - t0:.1f} s (solver {probs[mode].solver.source}), load {load()}")
        rows = {m: [] for m in probs}
        sols = {}
        for r in range(args.reps):
            for mode in (list(VARIANTS) if r % 2 == 0 else list(VARIANTS)[::-1]):
                res, ev, st = timed(probs[mode], sargs, skw)
                rows[mode].append((res.solve_time, res.iterations, ev))
                sols[mode] = res
        print(f"\n{kind} N = {prob0.N}, {prob0.n_sub} substeps ({args.reps} cold solves each, alternated; "
              f"load {load()}):")
        per_it = {}
        for mode, rr in rows.items():
            tot = np.array([x[0] for x in rr])
            its = np.array([x[1] for x in rr])
            per_call = {lab: np.mean([x[2][lab][0] / max(x[2][lab][1], 1) for x in rr]) * 1e3 for lab in EVALS.values()}
            ev_it = np.mean([sum(x[2][lab][0] for lab in EVALS.values()) / max(x[1], 1) for x in rr]) * 1e3
            per_it[mode] = (ev_it, float(np.median(tot)), per_call)
            calls = " ".join(f"{lab} {per_call[lab]:.2f}" for lab in EVALS.values())
            own = np.median([(x[0] - sum(x[2][lab][0] for lab in EVALS.values())) / max(x[1], 1) for x in rr]) * 1e3
            print(f"  {mode:16s}: IPOPT call median {np.median(tot):.3f} s (min {tot.min():.3f}), iterations "
                  f"{its.min()}-{its.max()}; evaluations {ev_it:.1f} ms per iteration, IPOPT's own {own:.1f} ms; "
                  f"ms per call: {calls}")
        a = sols["before"]
        for mode in list(VARIANTS)[1:]:
            b = sols[mode]
            dT = abs(a.T - b.T) / abs(a.T)
            dx = float(np.max(np.abs(a.x - b.x) / np.maximum(np.max(np.abs(a.x), axis=1, keepdims=True), 1e-300)))
            dv = float(np.max(np.abs(a.v - b.v)) / np.max(np.abs(a.v)))
            print(f"  solution {mode} against before: T {b.T:.12g} s (rel. diff {dT:.1e}); states {dx:.1e}, "
                  f"voltages {dv:.1e} (relative to each one's peak)")
        (ec, tc, pc), (ea, ta, pa) = per_it["before"], per_it["assembled"]
        tb = per_it["assembled+bounds"][1]
        name = f"profile OCP {kind} N={prob0.N} x{prob0.n_sub}"
        figure(f"{name}: evaluations per IPOPT iteration, nlpsol's / assembled", f"{ec:.1f} / {ea:.1f}", "ms",
               note=f"{ec / ea:.1f}x; hess {pc['hess']:.2f} / {pa['hess']:.2f} ms, jac_g {pc['jac_g']:.2f} / "
                    f"{pa['jac_g']:.2f} ms, grad_f {pc['grad_f']:.2f} / {pa['grad_f']:.2f} ms per call")
        figure(f"{name}: IPOPT call (median), nlpsol's / assembled / assembled+bounds",
               f"{tc:.3f} / {ta:.3f} / {tb:.3f}", "s", note=f"{tc / ta:.2f}x, {tc / tb:.2f}x")
    print(f"\nload average now {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
