"""Benchmark (issue 20, item 5): the OCPs' IPOPT options, old against new, on the same requests, one process.

Each request of :mod:`bench.profiles`'s range (min-time 0 -> 60..300 deg/s, min-jerk 0 -> 60..300 deg/s in
0.4..0.6 s, both signs) goes once through the public API (:func:`ratetable.profiles.min_time` /
:func:`min_jerk`), which builds its problem; the inputs its first IPOPT call gets are kept and that call is
repeated under each option set, alternating the sets request by request:

* ``old``: the options before issue 20 item 5 (the automatic MUMPS ordering, AMF here; the
  quality-function barrier oracle; one iterative-refinement step at least);
* ``new``: :data:`ratetable.profiles.ocp.IPOPT_OPTIONS` and ``WARM_OPTIONS`` as they are (the LOQO
  barrier oracle), and for warm starts ``FROM_SOLUTION_OPTIONS`` on top (the quality-function oracle),
  as :meth:`ShootingProblem.solve` does.

Both load the same compiled solver library (:mod:`ratetable.profiles.ocp_cache`; options do not change
it).  Each request is solved *cold* (from the hand guess, as the product does when no stored solution is
near) and *warm* (from the stored solution of a neighbour request ``w1 (1 + 5e-4)``, solved first under
the same options: inside ``generate.MIN_TIME_WARM_RADIUS`` and ``ocp.WARM_RADIUS``, a repeat).  Printed per
request and set: IPOPT iterations, wall time of the IPOPT call, its share in the NLP's function evaluations, and the solution against the old options' cold one: ``T`` (relative),
``w_ref`` (relative to ``|w1|``) and ``v_ff`` (relative to ``v_max``) at the nodes.  Then per kind, mode
and set: means, maxima, and the new / old ratios of the wall time and of IPOPT's own time (wall minus
evaluations).

Usage: ``python bench/profiles_ipopt.py [--mt 8] [--mj 6] [--rounds 1] [--set NAME JSON ...]``
(``--set`` adds an option set: overrides of today's options as JSON, e.g. ``--set amf
'{"ipopt.mumps_pivot_order": 2}'``; warm starts add ``ocp.FROM_SOLUTION_OPTIONS`` as the product does).  Machine load matters: compare the
ratios, which come from the same process and alternate.
"""

from __future__ import annotations

import argparse
import json
import os

import casadi as ca
import numpy as np

from ratetable.profiles import Limits, SymbolicPlant, min_jerk, min_time
from ratetable.profiles import ocp as ocp_mod
from ratetable.profiles.ocp_cache import ENV_MODE
from ratetable.units import DEG
from _figures import figure  # noqa: E402  (bench/ is sys.path[0])

A_MAX, J_MAX = 1200 * DEG, 20000 * DEG  # the limits of bench/profiles.py
#: The options before issue 20 item 5, as overrides of today's (IPOPT's defaults for the keys changed since).
OLD = {"ipopt.mu_oracle": "quality-function", "ipopt.min_refinement_steps": 1, "ipopt.mumps_pivot_order": 7}
#: name -> (overrides of today's options, overrides for warm starts instead of ocp.FROM_SOLUTION_OPTIONS)
SETS = {"old": (OLD, {}), "new": ({}, ocp_mod.FROM_SOLUTION_OPTIONS)}
NEIGHBOUR = {"min_time": 1 + 5e-4, "min_jerk": 1 + 5e-4}


def requests(n_mt: int, n_mj: int):
    """Deterministic spread over the bench's range, alternating signs."""
    w = lambda n: np.linspace(60, 300, n) * DEG * np.where(np.arange(n) % 2, -1.0, 1.0)  # noqa: E731
    T = np.linspace(0.4, 0.6, n_mj)[np.argsort(np.arange(n_mj) * 7 % max(n_mj, 1))] if n_mj else []
    return [("min_time", (0.0, float(x))) for x in w(n_mt)] + \
        [("min_jerk", (0.0, float(x), float(t))) for x, t in zip(w(n_mj), T)]


def capture(plant, limits, kind, req):
    """``(problem, args, kwargs)`` of the first ``ShootingProblem.solve`` call of a request."""
    calls = []
    orig = ocp_mod.ShootingProblem.solve

    def spy(self, *a, **k):
        calls.append((self, a, k))
        return orig(self, *a, **k)

    ocp_mod.ShootingProblem.solve = spy
    try:
        if kind == "min_time":
            min_time(plant, *req, limits, warm=False)
        else:
            min_jerk(plant, *req, limits, warm=False)
    finally:
        ocp_mod.ShootingProblem.solve = orig
    return calls[0]


class _Fixed:
    """Stands in for a problem's CachedSolver: the compiled library under one option set (and its warm variant)."""

    source = "bench"

    def __init__(self, path, opts, over, warm):
        self.base = ca.nlpsol("bench", "ipopt", path, {**opts, **over})
        self.warm = ca.nlpsol("bench", "ipopt", path, {**opts, **over, **warm}) if warm else self.base
        self.last = None

    def current(self, options=None):
        self.last = self.warm if options else self.base
        return self.last


def solve_with(prob, fixed, a, k, **over):
    bak = prob.solver
    prob.solver = fixed
    try:
        res = ocp_mod.ShootingProblem.solve(prob, *a, **{**k, **over})
    finally:
        prob.solver = bak
    st = fixed.last.stats()
    return res, sum(v for q, v in st.items() if q.startswith("t_wall_nlp"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mt", type=int, default=8, help="min-time requests (default 8)")
    ap.add_argument("--mj", type=int, default=6, help="min-jerk requests (default 6)")
    ap.add_argument("--rounds", type=int, default=1, help="passes over the requests (default 1)")
    ap.add_argument("--set", nargs=2, action="append", default=[], metavar=("NAME", "JSON"),
                    help="another option set: overrides of today's options (JSON object)")
    ap.add_argument("--kinds", default="min_time,min_jerk", help="which kinds (default both)")
    args = ap.parse_args(argv)
    for name, text in args.set:
        SETS[name] = (json.loads(text), ocp_mod.FROM_SOLUTION_OPTIONS)
    os.environ.setdefault(ENV_MODE, "wait")
    plant = SymbolicPlant.from_model()
    limits = Limits.from_plant(plant, a_max=A_MAX, j_max=J_MAX)
    print(f"load average {os.getloadavg()}; sets: old = today's with {OLD}; new = today's")
    kinds = args.kinds.split(",")
    reqs = [r for r in requests(args.mt, args.mj) if r[0] in kinds]
    caps = []
    for kind, req in reqs:
        near = (req[0], req[1] * NEIGHBOUR[kind]) + tuple(req[2:])
        caps.append((kind, req, capture(plant, limits, kind, req), capture(plant, limits, kind, near)))
    solvers, ref, rows = {}, {}, []
    for rnd in range(args.rounds):
        for i, (kind, req, (prob, a, k), (_p2, a_n, k_n)) in enumerate(caps):
            for name, over in SETS.items():
                key = (id(prob), name)
                if key not in solvers:
                    solvers[key] = _Fixed(prob.solver.path.as_posix(), prob.solver.opts, *over)
                S = solvers[key]
                for mode in ("cold", "warm"):
                    stash, prob.solutions = prob.solutions, {}
                    try:
                        if mode == "warm":
                            solve_with(prob, S, a_n, k_n, warm=False)  # the neighbour, stored under its key
                            res, ev = solve_with(prob, S, a, k, warm=True)
                        else:
                            res, ev = solve_with(prob, S, a, k, warm=False, key=None)
                    finally:
                        prob.solutions = stash
                    r0 = ref.setdefault(i, res)  # the old options' cold solution (the first solved)
                    dT = abs(res.T - r0.T) / r0.T
                    dw = float(np.max(np.abs(res.x[1] - r0.x[1]))) / abs(req[1])
                    dv = float(np.max(np.abs(res.v - r0.v))) / limits.v_max
                    rows.append((kind, mode, name, rnd, res.iterations, res.solve_time, ev, dT, dw, dv,
                                 res.success, res.warm))
                    print(f"{kind:8s} w1 {req[1] / DEG:7.1f} deg/s{'' if kind == 'min_time' else f' T {req[2]:.3f} s'}"
                          f" N {prob.N} x {prob.n_sub} {mode} {name:>8}: {res.iterations:3d} it, {res.solve_time:.3f} s"
                          f" (evaluations {ev:.3f} s), T {res.T:.12g} s; against old/cold: T {dT:.1e}, w_ref {dw:.1e},"
                          f" v_ff {dv:.1e}; {res.status}{'' if res.warm or mode == 'cold' else ' (not warm)'}",
                          flush=True)
    print(f"\nload average {os.getloadavg()}")
    for kind in ("min_time", "min_jerk"):
        for mode in ("cold", "warm"):
            stats = {}
            for name in SETS:
                r = [x for x in rows if x[0] == kind and x[1] == mode and x[2] == name]
                if not r:
                    continue
                it, t, ev, dT, dw, dv = (np.array([x[j] for x in r], float) for j in range(4, 10))
                fails = sum(not x[10] for x in r)
                stats[name] = (t.mean(), (t - ev).mean())
                print(f"{kind} {mode} {name:>8} ({len(r)} solves): iterations mean {it.mean():.1f} max {it.max():.0f};"
                      f" IPOPT call mean {t.mean():.3f} s max {t.max():.3f} s; evaluations {ev.mean():.3f} s; own "
                      f"{(t - ev).mean():.3f} s ({1e3 * (t - ev).sum() / it.sum():.1f} ms/iteration); against old/cold:"
                      f" T {dT.max():.1e}, w_ref {dw.max():.1e}, v_ff {dv.max():.1e}; failed {fails}")
            if "old" in stats and "new" in stats:
                rt, ro = stats["new"][0] / stats["old"][0], stats["new"][1] / stats["old"][1]
                print(f"{kind} {mode}: new / old IPOPT call {rt:.2f}, IPOPT's own time {ro:.2f}")
                figure(f"profiles_ipopt {kind} {mode}: new / old IPOPT call", round(rt, 3), "",
                       note=f"own time {ro:.2f}; {args.rounds} round(s)")
    r = [x for x in rows if x[2] == "new"]
    worst = max(x[7] for x in r)
    figure("profiles_ipopt: new options, T against the old options' cold solution", f"{worst:.1e}", "relative",
           target="<= 1e-8", met=bool(worst <= 1e-8 and all(x[10] for x in r)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
