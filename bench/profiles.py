"""Benchmark: N minimum-time and N minimum-jerk profile solves with varied targets, warm-started.

Target (issue 6, issue 20): under 0.5 s for 99 % of the solves after the first
of each size, none above 1 s.  Each request goes through the public API (:func:`ratetable.profiles.
min_time` / :func:`min_jerk`): limit checks, bounds, IPOPT, the limit check
of the solution.  Each kind is run twice on the same requests: ``method="auto"``, what a caller gets
(the closed-form optimum where it meets every limit, :mod:`ratetable.profiles.closed_form`, else the
OCP; how many took which path is printed), and ``method="ocp"``, every request through the OCP.
Printed per kind and method:

* the first solve of each problem size ``(N, substeps)``: it builds the NLP
  (about a second) and either loads its compiled solver from the cache
  directory (:mod:`ratetable.profiles.ocp_cache`) or compiles it (``--compile
  wait``, the default here, waits for the compiler; run the benchmark twice
  to see both);
* mean / median / p95 / p99 / max wall time per later solve, its IPOPT share
  and iterations, and the time outside the IPOPT call (mean / p99: the
  checks, bounds, guess and the friction flip's compensation around it);
* the baseline in the same process: the same requests solved cold (no warm
  start, problem already built), and the ratio warm / cold.

Usage: ``python bench/profiles.py [--n 200] [--seed 0] [--method auto|ocp|both] [--limits bench|default|jerk] [--start rest|random]``
(``--limits default``: the CLI's limits, no acceleration or jerk limit, so every minimum-time request is
current-limited: the bang-bang closed form, or with ``--method ocp`` the OCP).  Machine load
matters: on a shared machine the figures are pessimistic.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ratetable.profiles import InfeasibleProfileError, Limits, SymbolicPlant, min_jerk, min_time
from ratetable.profiles.generate import METHODS
from ratetable.profiles.ocp_cache import ENV_MODE, MODES, cache_dir
from ratetable.units import DEG
from _figures import figure  # noqa: E402  (bench/ is sys.path[0])

#: Limits of the benchmark (SI): the model's 0.9 V_max / 0.9 I_max, 1200 deg/s^2, 20000 deg/s^3.
A_MAX, J_MAX = 1200 * DEG, 20000 * DEG
#: ``--limits``: the acceleration and jerk limits beside the model's 0.9 V_max / 0.9 I_max.
LIMIT_SETS = {"bench": {"a_max": A_MAX, "j_max": J_MAX}, "default": {}, "jerk": {"j_max": J_MAX}}


def requests(kind: str, n: int, rng, start: str = "rest") -> list[tuple]:
    """``n`` varied requests: target 60..300 deg/s either way (min-jerk: in 0.4..0.6 s), from rest or (``start
    = 'random'``) from a rate drawn uniformly in +-300 deg/s (many through zero rate)."""
    w1 = rng.uniform(60, 300, n) * DEG * rng.choice([-1.0, 1.0], n)
    w0 = np.zeros(n) if start == "rest" else rng.uniform(-300, 300, n) * DEG
    if kind == "min-time":
        return [(float(a), float(w)) for a, w in zip(w0, w1)]
    return [(float(a), float(w), float(T)) for a, w, T in zip(w0, w1, rng.uniform(0.4, 0.6, n))]


def solve(plant, limits, kind, req, warm=True, method="auto"):
    if kind == "min-time":
        return min_time(plant, *req, limits, warm=warm, method=method)
    return min_jerk(plant, req[0], req[1], req[2], limits, warm=warm, method=method)


def run_kind(plant, limits, kind, reqs, n_cold, method):
    first, later = [], []
    sizes = set()
    closed = 0
    feasible = []
    for req in reqs:
        t0 = time.perf_counter()
        try:
            res = solve(plant, limits, kind, req, method=method)
        except InfeasibleProfileError:
            # refused by the lower bound before any solve (from random starts under the bench's acceleration
            # limit, a change of up to 600 deg/s in 0.4-0.6 s may be faster than any motion can be)
            continue
        feasible.append(req)
        wall = time.perf_counter() - t0
        if res.ocp:
            size = (int(res.profile.meta["N"]), int(res.profile.meta["n_sub"]))
        else:  # closed form: no problem; its first call builds the helper maps
            size, closed = ("closed form", 0), closed + 1
        row = (wall, res.solve_time, res.iterations, len(res.ocp))
        src = "/".join(sorted({o.solver for o in res.ocp})) or "none"
        if size in sizes:
            later.append(row)
        else:
            sizes.add(size)
            first.append((size, *row, src))
    if len(feasible) < len(reqs):
        print(f"\n{kind}: {len(reqs) - len(feasible)} of {len(reqs)} requests refused as infeasible (the lower bound)")
    # baseline: the last requests again, cold (problem built, no warm start), against their warm times
    cold = []
    for req in feasible[-n_cold:]:
        t0 = time.perf_counter()
        res = solve(plant, limits, kind, req, warm=False, method=method)
        cold.append((time.perf_counter() - t0, res.solve_time, res.iterations))
    return first, np.array(later), np.array(cold), closed


def report(kind, first, later, cold, closed, method) -> None:
    name = f"{kind} ({method})"
    print(f"\n{name}: {len(first) + len(later)} solves, {len(first)} problem sizes; {closed} in closed form, "
          f"{len(first) + len(later) - closed} by the OCP")
    kind = name
    for (size, n_sub), wall, ip, it, ns, src in first:
        where = "closed form" if size == "closed form" else f"N = {size:>5}, {n_sub} substeps"
        print(f"  first solve, {where}: {wall:6.2f} s (IPOPT {ip:.2f} s, {it} iterations; solver: {src})")
    if not len(later):
        print("  no later solves (every request was the first of its size)")
        return
    w, ip, it, ns = later.T
    print(f"  later solves ({len(later)}): wall mean {w.mean():.3f} s, median {np.median(w):.3f} s, "
          f"p95 {np.percentile(w, 95):.3f} s, p99 {np.percentile(w, 99):.3f} s, max {w.max():.3f} s")
    print(f"    IPOPT mean {ip.mean():.3f} s, median {np.median(ip):.3f} s; iterations mean {it.mean():.1f}, "
          f"p95 {np.percentile(it, 95):.0f}; cold re-solves after a bad warm start: {int((ns > 1).sum())}")
    out = w - ip
    print(f"    outside IPOPT: mean {out.mean():.3f} s, p99 {np.percentile(out, 99):.3f} s, max {out.max():.3f} s "
          "(checks, bounds, guess, the friction flip's compensation; target ~0.1 s)")
    print(f"    under 0.5 s: {100 * np.mean(w < 0.5):.1f} % of later solves")
    figure(f"profiles {kind}: later solves under 0.5 s", round(100 * float(np.mean(w < 0.5)), 1), "%",
           target=">= 99", met=bool(np.mean(w < 0.5) >= 0.99))
    figure(f"profiles {kind}: later solves p95 / max", f"{np.percentile(w, 95):.3f} / {w.max():.3f}", "s",
           target="max < 1", met=bool(w.max() < 1.0))
    figure(f"profiles {kind}: later solves p50 / p99 / max",
           f"{np.median(w):.3f} / {np.percentile(w, 99):.3f} / {w.max():.3f}", "s", target="p99 < 0.5, max < 1",
           met=bool(np.percentile(w, 99) < 0.5 and w.max() < 1.0))
    figure(f"profiles {kind}: later solves outside IPOPT mean / p99",
           f"{out.mean():.3f} / {np.percentile(out, 99):.3f}", "s", target="mean <= 0.1", met=bool(out.mean() <= 0.1))
    figure(f"profiles {kind}: first solve (largest size)", round(max(r[1] for r in first), 2), "s",
           note="solver " + "/".join(sorted({r[-1] for r in first})))
    cw, cip, cit = cold.T
    ww, _wip, wit, _ = later[-len(cold):].T
    print(f"  baseline, the last {len(cold)} requests again cold: wall mean {cw.mean():.3f} s (warm "
          f"{ww.mean():.3f} s), IPOPT {cip.mean():.3f} s, iterations {cit.mean():.1f} (warm {wit.mean():.1f}); "
          f"warm / cold wall = {ww.mean() / cw.mean():.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="solves per kind (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cold", type=int, default=10, help="requests re-solved cold as the baseline")
    ap.add_argument("--method", choices=("both",) + METHODS, default="both",
                    help="auto (closed form where it is the optimum), ocp (always the OCP) or both (default)")
    ap.add_argument("--limits", choices=tuple(LIMIT_SETS), default="bench",
                    help="bench: 0.9 V_max, 0.9 I_max, 1200 deg/s^2, 20000 deg/s^3 (default); default: the CLI's "
                         "(0.9 V_max, 0.9 I_max only: every min-time request current-limited); jerk: the CLI's and "
                         "20000 deg/s^3 (current-limited above ~120 deg/s)")
    ap.add_argument("--start", choices=("rest", "random"), default="rest",
                    help="rest (default): every request from rest; random: from a rate uniform in +-300 deg/s")
    ap.add_argument("--compile", choices=MODES, default="wait",
                    help="RATETABLE_OCP_COMPILE for this run (default wait: the first solve of a size compiles)")
    args = ap.parse_args(argv)
    os.environ[ENV_MODE] = args.compile
    rng = np.random.default_rng(args.seed)
    plant = SymbolicPlant.from_model()
    limits = Limits.from_plant(plant, **LIMIT_SETS[args.limits])
    print(f"limits: {limits.as_meta()}; {os.cpu_count()} CPUs visible, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}; compiled solvers: {cache_dir()} "
          f"({args.compile})")
    t_all = time.perf_counter()
    methods = METHODS if args.method == "both" else (args.method,)
    for kind in ("min-time", "min-jerk"):
        reqs = requests(kind, args.n, rng, args.start)
        for method in methods:
            first, later, cold, closed = run_kind(plant, limits, kind, reqs, min(args.cold, args.n), method)
            report(f"{kind}, {args.limits} limits, from {args.start}", first, later, cold, closed, method)
    print(f"\ntotal {time.perf_counter() - t_all:.1f} s; load average now "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
