"""Prototype (issue 20, item 5): one minimum-time problem of the bench's size, stage ordered, IPOPT against fatrop.

The current problem (:class:`ratetable.profiles.ocp.ShootingProblem`) orders its variables by kind (all
states, then all voltages, then the horizon ``T``), so ``T`` couples every stage.  fatrop (CasADi's
``nlpsol(..., "fatrop")``) factorises the KKT system by a Riccati recursion over the stages and needs the
problem stage by stage: here stage ``k`` has the state ``s_k = [phi, w, i, v, T, w_{k-1}, w_{k-2}, a_{k-1}]``
(scaled as in ``ocp.py``; ``v_k`` is a state because the first-order hold couples ``v_k`` and ``v_{k+1}``;
``T`` is a state with ``T_{k+1} = T_k``; the three lags carry what the CSV's finite-difference jerks need
from earlier nodes) and the control ``u_k = v_{k+1}``.  Its constraints are ordered per stage: the gap
``s_{k+1} - F(s_k, u_k)``, then the stage's path constraints (the same families, bounds and scaling as
``ocp.py``; the lags are pinned at stage 0).  The interval and node functions are ``ocp.py``'s.

The same request (the bench's limits, a warm-free cold start from the same guess) is solved three ways in
one process: the current code (``ShootingProblem.solve``, its compiled solver when cached), the stage-ordered
problem with IPOPT and with fatrop (both in CasADi's virtual machine, or with ``--jit`` both compiled by
CasADi's jit, gcc -O1, 30-40 s each).  Printed: iterations, time per iteration, total, the solvers'
own time (total minus the NLP function evaluations), objective, and the largest differences of ``T``
(relative), ``w_ref`` and ``v_ff`` (relative to their maxima) against the current code.

Usage: ``python bench/profiles_fatrop.py [--w1 210] [--repeat 2]``.
"""

from __future__ import annotations

import argparse
import os
import time

import casadi as ca
import numpy as np

from ratetable.profiles import Limits, SymbolicPlant
from ratetable.profiles import generate as gen
from ratetable.profiles.limits import LIMIT_NAMES
from ratetable.profiles.ocp import IPOPT_OPTIONS, _interval_function, _node_function, get_problem
from ratetable.units import DEG
from _figures import figure  # noqa: E402  (bench/ is sys.path[0])

A_MAX, J_MAX = 1200 * DEG, 20000 * DEG  # the limits of bench/profiles.py
NS = 8  # stage state: phi, w, i, v, T, w_{k-1}, w_{k-2}, a_{k-1} (scaled)


def request(plant, limits, w0, w1):
    """The inputs ``generate.min_time`` hands to ``ShootingProblem.solve`` for ``w0 -> w1`` (cold start)."""
    bb, _ = gen.feasible_scurve(plant, limits, w0, w1, 0.0)
    T_lb, binding = gen.time_lower_bound(plant, limits, w0, w1)
    op, _sm = gen._ocp_model(plant, limits, bb.w)
    N, n_sub = gen._grid(op, bb.duration, None, gen._stiffness(op, gen._guess(op, bb, limits), limits,
                                                                "current" in binding))
    x0, _ = gen._start_state(op, 0.0, w0)
    A_g = gen.GUESS_INSIDE * float(np.max(np.abs(bb.a)))
    J_g = gen.GUESS_INSIDE * limits.j_max
    T_g = gen.scurve_time(w1 - w0, A_g, J_g)
    guess = {**gen._guess(op, gen.scurve(w0, w1, A_g, J_g, t=np.linspace(0, T_g, N + 1)), limits), "T": T_g}
    sc = gen._scales(bb, limits, bb.duration, w0, w1)
    return op, limits, N, n_sub, x0, guess, sc


class StageProblem:
    """The min-time NLP of ``ocp.py``, stage ordered (see the module docstring)."""

    def __init__(self, plant, N, n_sub, families):
        self.N, self.families = N, families
        F = _interval_function(plant, n_sub)
        node = _node_function(plant)
        x0 = ca.MX.sym("x0", 3)
        term = ca.MX.sym("term", 3)
        lim = ca.MX.sym("lim", len(LIMIT_NAMES))
        sc = ca.MX.sym("sc", 6)
        p = ca.vertcat(x0, ca.MX.sym("j0"), term, lim, sc)  # the layout of ocp.py's parameters (min_time)
        a_sc = sc[1] / sc[4]
        # one symbol, stage by stage [s_0, u_0, s_1, u_1, ..., s_N]; the states and controls are two index
        # selections of it, so the graph (and its C code) stays as small as ocp.py's
        nw = (N + 1) * NS + N
        w = ca.MX.sym("w", nw)
        base = np.arange(N + 1) * (NS + 1)
        Sm = ca.reshape(w[(base[None, :] + np.arange(NS)[:, None]).ravel(order="F").tolist()], NS, N + 1)
        Um = ca.reshape(w[(base[:-1] + NS).tolist()], 1, N)
        Xm = ca.diag(sc[:3]) @ Sm[:3, :]
        Vm = sc[3] * Sm[3, :]
        Tm = Sm[4, :] * sc[4]
        h = Tm / N
        Xn, J2, sub = F.map(N, "serial")(Xm[:, :-1], Vm[:, :-1], sc[3] * Um, h[:, :-1])
        A, Jk = node.map(N + 1, "serial")(Xm, Vm)
        ns = n_sub - 1
        k_sub = np.repeat(np.arange(N), ns)
        nodes = np.arange(N + 1)
        pieces = []  # (expression (n, 1), stage per entry, block per entry, lo, hi)

        def add(e, stage, block, lo, hi):
            e = ca.vec(e)
            stage = np.broadcast_to(np.asarray(stage), (e.shape[0],))
            pieces.append((e, stage, np.full(e.shape[0], block), lo, hi))

        nxt = ca.vertcat(ca.diag(1 / sc[:3]) @ Xn, Um, Sm[4, :-1], Sm[1, :-1], Sm[5, :-1], A[:, :-1] / a_sc)
        add(Sm[:, 1:] - nxt, np.repeat(np.arange(N), NS), 0, 0.0, 0.0)  # the gaps, first in their stage
        add(Sm[:3, 0] - x0 / sc[:3], 0, 1, 0.0, 0.0)
        add(Sm[5:8, 0] - ca.vertcat(Sm[1, 0], Sm[1, 0], A[0] / a_sc), 0, 1, 0.0, 0.0)  # the lags pinned
        add((Xm[1, N] - term[0]) / sc[1], N, 1, 0.0, 0.0)
        add((A[N] - term[1]) / a_sc, N, 1, 0.0, 0.0)
        # the CSV's finite-difference jerks ending at each node
        j_csv = ((A[1:] - Sm[7, 1:] * a_sc) / h[1:], nodes[1:])
        j_csv2 = (((Sm[1, 2:] - Sm[5, 2:]) - (Sm[5, 2:] - Sm[6, 2:])) * sc[1] / h[2:] ** 2, nodes[2:])
        fam = {"voltage": [(Vm, nodes)], "current": [(Xm[2, :], nodes), (sub[0, :], k_sub)],
               "acceleration": [(A, nodes), (sub[1, :], k_sub)],
               "jerk": [(Jk, nodes), (sub[2, :], k_sub), j_csv, j_csv2], "rate": [(Xm[1, :], nodes)]}
        for name in families:
            for e, st in fam[name]:
                if e.numel():
                    add(e / lim[LIMIT_NAMES.index(name)], st, 2, -1.0, 1.0)
        g = ca.vertcat(*(q[0] for q in pieces))
        stage = np.concatenate([q[1] for q in pieces])
        block = np.concatenate([q[2] for q in pieces])
        order = np.lexsort((np.arange(stage.size), block, stage))  # by stage, then gap / ends / path
        lo = np.concatenate([np.full(q[0].shape[0], q[3]) for q in pieces])[order]
        hi = np.concatenate([np.full(q[0].shape[0], q[4]) for q in pieces])[order]
        obj = ca.sum2(J2) * 1e-6 / (sc[5] ** 2 * sc[4]) + Sm[4, N]
        self.nlp = {"x": w, "p": p, "f": obj, "g": g[order.tolist()]}
        self.lbg, self.ubg, self.equality = lo, hi, [bool(x) for x in lo == hi]
        self.lbx, self.ubx = np.full(nw, -np.inf), np.full(nw, np.inf)
        self.lbx[base + 4] = 1e-3  # the horizon's lower bound of ocp.py

    def pack(self, Xs, Vs, Ts, a_s):
        """Decision vector from scaled states (3, N+1), voltages (N+1,), horizon and scaled accelerations."""
        parts = []
        for k in range(self.N + 1):
            wp1 = Xs[1, max(k - 1, 0)]
            wp2 = Xs[1, max(k - 2, 0)]
            ap = a_s[max(k - 1, 0)]
            parts.append([*Xs[:, k], Vs[k], Ts, wp1, wp2, ap])
            if k < self.N:
                parts.append([Vs[k + 1]])
        return np.concatenate(parts)

    def unpack(self, wv):
        wv = np.asarray(wv).ravel()
        idx = np.arange(self.N + 1) * (NS + 1)
        st = np.stack([wv[i:i + NS] for i in idx], axis=1)
        return st[:3], st[3], st[4, -1]

    def solver(self, name, opts):
        if name == "fatrop":
            opts = {"structure_detection": "auto", "equality": self.equality, **opts}
        return ca.nlpsol("stage_" + name, name, self.nlp, opts)


def eval_seconds(stats):
    return sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))


def run(w1_deg, repeat, jit=False, acceptable_iter=15, fatrop_tol=1e-8, solvers=("ipopt", "fatrop")):
    plant = SymbolicPlant.from_model()
    limits = Limits.from_plant(plant, a_max=A_MAX, j_max=J_MAX)
    op, lim, N, n_sub, x0, guess, sc = request(plant, limits, 0.0, w1_deg * DEG)
    print(f"0 -> {w1_deg} deg/s: N = {N}, {n_sub} substeps; load {os.getloadavg()}")
    prob = get_problem(op, "min_time", N, n_sub, lim)
    term = (w1_deg * DEG, 0.0, 0.0)
    ref = None
    for _ in range(repeat):
        ref = prob.solve(op, lim, x0, 0.0, term, sc, guess=guess, warm=False)
    ref_ev = eval_seconds(prob.solver.current().stats())
    print(f"current code ({ref.solver}): {ref.status}, {ref.iterations} iterations, {ref.solve_time:.3f} s "
          f"({1e3 * ref.solve_time / ref.iterations:.1f} ms/iteration; evaluations {ref_ev:.3f} s, IPOPT's own "
          f"{ref.solve_time - ref_ev:.3f} s), T = {ref.T!r}")
    t0 = time.perf_counter()
    sp = StageProblem(op, N, n_sub, prob.families)
    print(f"stage-ordered NLP: {sp.nlp['x'].shape[0]} variables, {sp.lbg.size} constraints, "
          f"built in {time.perf_counter() - t0:.2f} s")
    limv = np.where(np.isfinite(lim.values()), lim.values(), 1.0)
    pv = np.concatenate([x0, [0.0], term, limv, sc])
    a_guess = np.asarray(_node_function(op).map(N + 1)(guess["x"], guess["v"].reshape(1, -1))[0]).ravel()
    w0 = sp.pack(guess["x"] / sc[:3, None], guess["v"] / sc[3], guess["T"] / sc[4], a_guess / (sc[1] / sc[4]))
    out = {}
    common = {"print_time": False}
    if jit:
        common.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}})
    ipopt_opts = {**common, **{k: v for k, v in IPOPT_OPTIONS.items() if k.startswith("ipopt.")},
                  "ipopt.mu_init": 1e-4, "ipopt.warm_start_init_point": "yes",
                  "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6}
    fatrop_opts = {**common, "fatrop.print_level": 0, "fatrop.tol": fatrop_tol, "fatrop.max_iter": 500,
                   "fatrop.mu_init": 1e-4,
                   "fatrop.acceptable_iter": acceptable_iter}
    for name, opts in (("ipopt", ipopt_opts), ("fatrop", fatrop_opts)):
        if name not in solvers:
            continue
        t0 = time.perf_counter()
        try:
            S = sp.solver(name, opts)
        except RuntimeError as e:  # an option fatrop's build does not know: say which and go on without it
            print(f"{name}: solver not built: {e}")
            continue
        t_build = time.perf_counter() - t0
        for _ in range(repeat):
            t0 = time.perf_counter()
            sol = S(x0=w0, p=pv, lbx=sp.lbx, ubx=sp.ubx, lbg=sp.lbg, ubg=sp.ubg)
            dt = time.perf_counter() - t0
        st = S.stats()
        it = int(st.get("iter_count", -1))
        Xs, Vs, Ts = sp.unpack(sol["x"])
        T = Ts * sc[4]
        w_ref, v_ff = Xs[1] * sc[1], Vs * sc[3]
        dT = abs(T - ref.T) / ref.T
        dw = np.max(np.abs(w_ref - ref.x[1])) / np.max(np.abs(ref.x[1]))
        dv = np.max(np.abs(v_ff - ref.v)) / np.max(np.abs(ref.v))
        ev = eval_seconds(st)
        out[name] = dict(ok=bool(st.get("success")), it=it, t=dt, ev=ev, dT=dT, dw=dw, dv=dv)
        print(f"{name:6s}: {st.get('return_status')}, {it} iterations, {dt:.3f} s ({1e3 * dt / max(it, 1):.1f} ms/"
              f"iteration; evaluations {ev:.3f} s, the solver's own {dt - ev:.3f} s), objective "
              f"{float(sol['f']):.10g}, T = {T!r}; against the current code: T {dT:.2e} relative, w_ref "
              f"{dw:.2e}, v_ff {dv:.2e} of their maxima; solver built in {t_build:.1f} s; load {os.getloadavg()[0]:.2f}")
    return ref, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--w1", type=float, default=210.0, help="target rate [deg/s] (default 210)")
    ap.add_argument("--jit", action="store_true",
                    help="compile the stage-ordered NLP's functions (CasADi jit, gcc -O1; minutes) instead of the VM")
    ap.add_argument("--acceptable-iter", type=int, default=15,
                    help="fatrop's acceptable_iter (default 15, fatrop's own; large: only its tol stops it)")
    ap.add_argument("--fatrop-tol", type=float, default=1e-8, help="fatrop's tol (default 1e-8, IPOPT's here)")
    ap.add_argument("--solvers", default="ipopt,fatrop", help="which to run on the stage-ordered NLP (default both)")
    ap.add_argument("--repeat", type=int, default=2, help="solves per solver; the last is reported")
    args = ap.parse_args(argv)
    ref, out = run(args.w1, args.repeat, args.jit, args.acceptable_iter, args.fatrop_tol,
                   tuple(args.solvers.split(",")))
    if "ipopt" in out and "fatrop" in out:
        i, f = out["ipopt"], out["fatrop"]
        figure("profiles_fatrop min-time: fatrop / IPOPT wall, stage-ordered NLP", round(f["t"] / i["t"], 3), "",
               note=f"{f['it']} vs {i['it']} iterations; solver's own {f['t'] - f['ev']:.3f} vs "
                    f"{i['t'] - i['ev']:.3f} s; converged {f['ok']}/{i['ok']}")
        figure("profiles_fatrop min-time: fatrop T against the current code", f"{f['dT']:.2e}", "relative",
               target="<= 1e-6", met=bool(f["ok"] and f["dT"] <= 1e-6))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
