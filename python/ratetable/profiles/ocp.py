"""Multiple-shooting optimal-control problems on the symbolic table model.

Discretisation
--------------
``N`` shooting intervals of length ``h = T/N``.  The states
``x_k = [phi, w, i]`` at the ``N + 1`` nodes and the command voltages ``v_k``
are decision variables; ``v`` is piecewise linear between nodes (first-order
hold), so the current, the acceleration and the jerk are continuous and the
feed-forward a profile stores is exactly the one the problem integrated.

Each interval is integrated by ``n_sub`` substeps of ROS2, the two-stage
L-stable Rosenbrock method of order 2 (Verwer et al., SIAM J. Sci. Comput.
20, 1999) on the model's ``f_v(x, v, p)``.  Why not RK4: near the current
limit the amplifier's smooth fold-back makes the current equation about ten
times stiffer than the electrical pole ``R/L`` (``|df_i/di| ~ 9e3 1/s`` at
``0.9 I_max`` for the default table), and an explicit method must then take
steps of ~0.1 ms for *stability* alone.  ROS2 is stable for any step, so the
substep is chosen for *accuracy*: ``h_sub <= tau_e / SUBSTEPS_PER_TAU`` with
``tau_e = L/R`` the electrical time constant, which resolves the current's
response to the voltage.  The Jacobian inside ROS2 is differentiated from the
model, the 3x3 solve is done symbolically, so each interval is one SX function.

Constraints
-----------
``x_0`` given; terminal rate and acceleration given; for minimum jerk also
the initial and terminal jerk (smooth joins with what comes before and after;
the minimum-time profile may step its voltage at the ends, as a bang-bang
S-curve steps its jerk); voltage at the nodes (which bounds the linear hold); current,
acceleration and jerk at every node and at every interior substep point;
with a jerk limit, also the CSV's finite-difference jerks (the slope of the
linear ``a_ref`` and the second divided difference of ``w_ref``), which a
motion within the limit meets up to the discretisation.
Infinite limits are left out of the problem (it is built per set of finite
limit families).

Objectives: minimum time ``T`` (plus a 1e-6 jerk regulariser that picks a
smooth control on unsaturated arcs); for the "minimum-jerk" kind, for a given
``T``, ``int (dj/dt)^2 dt`` over the node jerks.  Why not ``int j^2 dt``:
with ``w`` and ``a`` given at both ends its optimum is the cubic rate ramp,
whose jerk is nonzero at the ends, so the end conditions ``j = 0`` were met
at the end nodes only, by a jump within the first and last interval; with
``w, a, j`` given at both ends ``int (dj/dt)^2 dt`` has the quintic
smoothstep as its (kinematic) optimum, whose jerk goes to zero smoothly.

IPOPT through ``nlpsol``, printing suppressed, on an MX graph of mapped SX
functions (one interval, one node: built in about a second for any ``N``; the
expanded ``Opti`` problem took 30-90 s per size), run in CasADi's virtual
machine until its C code is compiled, once per problem structure and cached
across processes (:mod:`ratetable.profiles.ocp_cache`).

Derivatives: IPOPT gets the objective gradient, the constraint Jacobian and
the Lagrangian Hessian from :mod:`ratetable.profiles.ocp_derivatives`
(``nlpsol`` options ``grad_f``, ``jac_g``, ``hess_lag``), not from ``nlpsol``'s
own sweeps over the MX graph.  :meth:`ShootingProblem._elements` states the
NLP again as *elements*, small SX functions of the scaled variables they
touch: an interval (``x_k, x_{k+1}, v_k, v_{k+1}`` and the scaled horizon:
continuity, the interior substep points' limits, the slope ``dA/h``, its share
of the objective), a node (its limits), a second divided difference of the
rate, and the boundary conditions.  Each element's dense Jacobian, gradient
and Hessian blocks are differentiated in SX, mapped over its instances and
scattered into the NLP's sparse matrices.  Same values to rounding (tested
against ``nlpsol``'s own at random points), 2-3x cheaper evaluations (the
Hessian of a ROS2 interval stays a ~16 000-operation SX function: the
third derivatives of the model).  ``derivatives='casadi'`` builds the problem
with ``nlpsol``'s own (the reference).  Optionally (``linear_bounds``, off by
default) the node voltage, current and rate limits are variable bounds
instead of rows of ``g``.  One problem is built
per ``(kind, N, n_sub, finite limits, plant parameters)`` and cached; limits,
boundary values, scales and ``T`` are NLP parameters, so later solves reuse
it.  Successful solutions are stored with a key (the
normalised boundary values); a warm start begins at the stored solution
nearest to the new request, primal and dual, in scaled variables (so the
neighbour's shape is stretched onto the new request's boundary values).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ratetable.profiles.limits import LIMIT_NAMES, Limits
from ratetable.profiles.ocp_cache import get_solver
from ratetable.profiles.ocp_derivatives import Element, derivative_functions
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["ShootingProblem", "OcpResult", "get_problem", "SUBSTEPS_PER_TAU", "substeps_for",
           "IPOPT_OPTIONS", "FROM_SOLUTION_OPTIONS", "ros2_step", "DERIVATIVES", "DEFAULT_DERIVATIVES",
           "DEFAULT_LINEAR_BOUNDS", "LINEAR_FAMILIES"]

#: ROS2 substeps per electrical time constant L/R.
SUBSTEPS_PER_TAU = 1.0
#: IPOPT options (quiet; tolerances of the scaled problem) and the linear algebra.  IPOPT's own time per
#: iteration is MUMPS's (one factorisation and about three solves per iteration, one analysis per call):
#: the KKT systems are small (~2.6e6 flops per factorisation, fronts of <= 32 rows) and MUMPS's overhead
#: per front dominates.  The AMD ordering (``mumps_pivot_order`` 0; the automatic choice was AMF) takes the
#: ~600 delayed pivots per factorisation down to ~5-60; no iterative-refinement step when the first solve
#: is accurate (``min_refinement_steps`` 0); the LOQO barrier oracle, which needs no separate solve for a
#: centring direction (IPOPT's default quality-function oracle does): the same iterations from the hand
#: guess, ~20 % less of IPOPT's own time.  Measured in bench/profiles_ipopt.py (issue 20 item 5).
IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-8,
                 "ipopt.acceptable_tol": 1e-6, "ipopt.acceptable_iter": 5, "ipopt.max_iter": 500,
                 "ipopt.mu_strategy": "adaptive", "ipopt.mu_oracle": "loqo", "ipopt.min_refinement_steps": 0,
                 "ipopt.mumps_pivot_order": 0}
#: Overrides for a start from a stored solution: the quality-function oracle.  With LOQO a min-time solve
#: from a stored neighbour took 19-20 iterations instead of 6-7 (LOQO re-centres the uneven
#: complementarity of a warm start).  A variant of the same solver (``CachedSolver.current(options)``).
FROM_SOLUTION_OPTIONS = {"ipopt.mu_oracle": "quality-function"}
#: IPOPT warm-start options, used for every solve: a cold start from the hand guess with zero multipliers
#: converges as well under them (IPOPT's cold defaults took more iterations, docs/profiles.md).
WARM_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.mu_init": 1e-4}

#: How the NLP's derivatives are made: ``'assembled'`` from per-element blocks
#: (:mod:`ratetable.profiles.ocp_derivatives`, the default) or ``'casadi'`` (nlpsol's own, over the MX
#: graph; the reference of the tests and the baseline of ``bench/profiles_derivatives.py``).
DERIVATIVES = ("assembled", "casadi")
#: The mode :func:`get_problem` builds with.
DEFAULT_DERIVATIVES = "assembled"
#: Whether :func:`get_problem`'s problems bound the node voltages, currents and rates as variable bounds
#: (``lbx``/``ubx`` from the limits and scales at each solve) instead of as rows of ``g``.  Measured: the
#: same iterations and 10-30 % less IPOPT work per iteration (a smaller KKT system), but where the current
#: limit binds IPOPT stops farther inside the bound (2e-7 of ``i_max`` against 1.4e-8), and ``T`` is
#: 5e-7 longer (0 -> 5 rad/s, N = 40; 3e-9 at 0 -> 20 rad/s, 7e-11 when a and j bind): not today's
#: solution to 1e-8, so off by default (``ShootingProblem(..., linear_bounds=True)`` has it).
DEFAULT_LINEAR_BOUNDS = False
#: The limit families whose node values are linear in the decision variables (scaled V, i, w).
LINEAR_FAMILIES = ("voltage", "current", "rate")
#: Solutions kept per problem for warm starts.
MAX_STORED = 64
#: A stored solution warm-starts a request only if every key component is within this fraction of its
#: scale: a repeat.  Farther neighbours were measured to be no better starts than the hand guess
#: (min-jerk, six requests of the bench's range: from a neighbour 5 % away 3-17 iterations, mean 8.2,
#: against 3-9, mean 6.2, from the quintic; 1 % and 2 % away the same as the quintic within one or two
#: iterations either way; up to 120 from 20 % away), and a cold start runs the cheaper LOQO oracle
#: (a warm one the quality-function oracle, :data:`FROM_SOLUTION_OPTIONS`).
WARM_RADIUS = 1e-3
#: ROS2 coefficient gamma = 1 + 1/sqrt(2) (L-stable).
_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def substeps_for(h: float, tau_e: float) -> int:
    """ROS2 substeps per interval of length ``h`` [s] for electrical time constant ``tau_e`` [s]."""
    return max(1, int(math.ceil(h * SUBSTEPS_PER_TAU / tau_e - 1e-9)))


def ros2_step(f, x, t, hs, v_of_t, dvdt, p, jac):
    """One ROS2 step of ``x' = f(x, v(t))`` from ``t`` with step ``hs`` (SX expressions).

    ``(I - g hs J) k1 = f(x, v(t)) + g hs f_v dv/dt``;
    ``(I - g hs J) k2 = f(x + hs k1, v(t + hs)) - 2 k1 - g hs f_v dv/dt``;
    ``x+ = x + hs (3/2 k1 + 1/2 k2)``.
    """
    A, B = jac(x, v_of_t(t), p)
    # W^-1 by minors, shared by both stages (A's structural zeros fold away)
    Wi = ca.inv_minor(ca.SX.eye(3) - _GAMMA * hs * A)
    ft = B * dvdt
    k1 = Wi @ (f(x, v_of_t(t), p) + _GAMMA * hs * ft)
    k2 = Wi @ (f(x + hs * k1, v_of_t(t + hs), p) - 2 * k1 - _GAMMA * hs * ft)
    return x + hs * (1.5 * k1 + 0.5 * k2)


def _interval_function(plant: SymbolicPlant, n_sub: int) -> ca.Function:
    """``F(x0, v0, v1, h) -> (x1, int j^2 dt, interior [i; a; j] (3, n_sub-1))`` at the plant's parameters."""
    x0 = ca.SX.sym("x0", 3)
    v0, v1, h = ca.SX.sym("v0"), ca.SX.sym("v1"), ca.SX.sym("h")
    P = ca.DM(plant.p)  # constants: CasADi folds 1/J, pow(., 1/8), ... which makes the NLP cheaper
    hs = h / n_sub
    dvdt = (v1 - v0) / h
    jac = plant.state_jacobian()

    def v_at(tau):
        return v0 + dvdt * tau

    x = x0
    jj = [plant.jerk(x0, v0, P)]
    inner = []
    for m in range(n_sub):
        x = ros2_step(plant.f_v, x, m * hs, hs, v_at, dvdt, P, jac)
        jm = plant.jerk(x, v_at((m + 1) * hs), P)
        jj.append(jm)
        if m < n_sub - 1:
            inner.append(ca.vertcat(x[2], plant.accel(x, P), jm))
    jv = ca.vertcat(*jj)
    # int j^2 dt, trapezoid over the substep points
    J2 = hs * (ca.sumsqr(jv) - 0.5 * jv[0] ** 2 - 0.5 * jv[-1] ** 2)
    sub = ca.horzcat(*inner) if inner else ca.SX(3, 0)
    # common subexpressions eliminated (the ROS2 stages share the Jacobian's terms): 30 % fewer operations
    return ca.Function("interval", [x0, v0, v1, h], [x, J2, sub], ["x0", "v0", "v1", "h"], ["x1", "J2", "sub"],
                       {"cse": True})


@dataclass
class OcpResult:
    """Solution of one OCP solve.

    Attributes
    ----------
    t : (N+1,) node times [s]; x : (3, N+1) states [rad, rad/s, A];
    v : (N+1,) node voltages [V]; a, j : (N+1,) acceleration [rad/s^2] and
    jerk [rad/s^3] at the nodes; sub : (3, N (n_sub-1)) current,
    acceleration and jerk at the interior substep points; T : horizon [s];
    status : IPOPT return status; success : bool; iterations : int;
    solve_time : wall time of the IPOPT call [s]; n_sub : substeps per
    interval; warm : whether a previous solution was the initial point;
    plant : the SymbolicPlant solved on (a smoothed copy near zero rate,
    :mod:`ratetable.profiles.flip`); solver : which IPOPT ran, ``'vm'``
    (CasADi's virtual machine), ``'compiled'`` (compiled by this process)
    or ``'cache'`` (loaded from :func:`ratetable.profiles.ocp_cache.cache_dir`).
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    T: float
    status: str
    success: bool
    iterations: int
    solve_time: float
    n_sub: int
    warm: bool = False
    sub: np.ndarray = field(default=None, repr=False)
    plant: SymbolicPlant = field(default=None, repr=False)
    solver: str = "vm"

    def peaks(self) -> dict[str, float]:
        """Largest ``|value|`` per limit family over nodes and substep points."""
        return {"voltage": float(np.max(np.abs(self.v))),
                "current": float(max(np.max(np.abs(self.x[2])), np.max(np.abs(self.sub[0]), initial=0.0))),
                "acceleration": float(max(np.max(np.abs(self.a)), np.max(np.abs(self.sub[1]), initial=0.0))),
                "jerk": float(max(np.max(np.abs(self.j)), np.max(np.abs(self.sub[2]), initial=0.0))),
                "rate": float(np.max(np.abs(self.x[1])))}


def _node_function(plant: SymbolicPlant) -> ca.Function:
    """``node(x, v) -> (a, j)`` at the plant's parameters, folded in as constants.

    Folding matters twice: CasADi simplifies ``1/J``, ``pow(., 1/8)`` and the like, and without it the
    derivatives of ``pow(x, p)`` with a symbolic exponent evaluate ``0 * log(0)`` = NaN at rest.
    """
    x = ca.SX.sym("x", 3)
    v = ca.SX.sym("v")
    P = ca.DM(plant.p)
    return ca.Function("node", [x, v], [plant.accel(x, P), plant.jerk(x, v, P)], ["x", "v"], ["a", "j"],
                       {"cse": True})


class ShootingProblem:
    """One NLP: ``kind`` 'min_time' or 'min_jerk', ``N`` intervals, ``n_sub`` substeps.

    ``families`` are the limit families with finite bounds (others are not
    constrained).  Scales ``(phi, w, i, v, T, j)`` are parameters; decision
    variables are the scaled states, voltages (and horizon).

    The NLP is an MX graph over *mapped* SX functions (one interval, one
    node), and its derivatives are mapped SX blocks (:meth:`_elements`,
    :mod:`ratetable.profiles.ocp_derivatives`), so their construction does not
    grow with ``N``: building it takes about a second instead of the minute the
    expanded (``expand=True``) problem took.  ``derivatives='casadi'`` uses
    ``nlpsol``'s own derivatives of the MX graph instead (the reference);
    ``linear_bounds=True`` makes the node voltage, current and rate limits
    variable bounds (:data:`DEFAULT_LINEAR_BOUNDS` says why not by default).
    IPOPT first runs it in CasADi's virtual machine; its C code is compiled once per problem structure
    (:mod:`ratetable.profiles.ocp_cache`) and later solves, in this process
    and in later ones, use the compiled solver (same arithmetic, about ten
    times faster function evaluations).
    """

    def __init__(self, plant: SymbolicPlant, kind: str, N: int, n_sub: int, families: tuple[str, ...],
                 derivatives: str = "assembled", linear_bounds: bool = False):
        if kind not in ("min_time", "min_jerk"):
            raise ValueError(f"unknown OCP kind {kind!r}")
        if derivatives not in DERIVATIVES:
            raise ValueError(f"derivatives={derivatives!r}: expected one of {DERIVATIVES}")
        self.derivative_mode = derivatives
        self.linear_bounds = bool(linear_bounds)
        unknown = set(families) - set(LIMIT_NAMES)
        if unknown:
            raise ValueError(f"unknown limit families {sorted(unknown)}")
        self.kind, self.N, self.n_sub, self.families = kind, int(N), int(n_sub), tuple(families)
        self.p_values = np.array(plant.p, float)
        self.solutions: dict[str, list[dict]] = {}
        t0 = time.perf_counter()
        self._build(plant)
        self.build_time = time.perf_counter() - t0

    def _build(self, plant: SymbolicPlant) -> None:
        N = self.N
        Xs = ca.MX.sym("Xs", 3, N + 1)
        Vs = ca.MX.sym("Vs", 1, N + 1)
        x0 = ca.MX.sym("x0", 3)
        j0 = ca.MX.sym("j0")
        term = ca.MX.sym("term", 3)  # w_N, a_N, j_N
        lim = ca.MX.sym("lim", len(LIMIT_NAMES))
        sc = ca.MX.sym("sc", 6)  # scales: phi, w, i, v, T, j
        if self.kind == "min_time":
            Ts = ca.MX.sym("Ts")
            T = Ts * sc[4]
            w = ca.vertcat(ca.vec(Xs), ca.vec(Vs), Ts)
            extra = []
        else:
            Ts = None
            T = ca.MX.sym("T")
            w = ca.vertcat(ca.vec(Xs), ca.vec(Vs))
            extra = [T]
        p = ca.vertcat(x0, j0, term, lim, sc, *extra)
        X = ca.diag(sc[:3]) @ Xs
        V = sc[3] * Vs
        h = T / N
        F = _interval_function(plant, self.n_sub).map(N, "serial")
        Xn, J2, sub = F(X[:, :-1], V[:, :-1], V[:, 1:], ca.repmat(h, 1, N))
        A, Jk = _node_function(plant).map(N + 1, "serial")(X, V)
        g, lbg, ubg = [], [], []

        def subject_to(e, lo, hi):
            e = ca.vec(e)
            g.append(e)
            lbg.append(np.full(e.shape[0], lo))
            ubg.append(np.full(e.shape[0], hi))

        # continuity, in scaled states
        subject_to(Xs[:, 1:] - ca.diag(1 / sc[:3]) @ Xn, 0.0, 0.0)
        a_sc = sc[1] / sc[4]
        subject_to(Xs[:, 0] - x0 / sc[:3], 0.0, 0.0)
        subject_to((X[1, -1] - term[0]) / sc[1], 0.0, 0.0)
        subject_to((A[-1] - term[1]) / a_sc, 0.0, 0.0)
        if self.kind == "min_jerk":
            # smooth joins: the jerk (hence the voltage) continues the motion before and after
            subject_to((Jk[0] - j0) / sc[5], 0.0, 0.0)
            subject_to((Jk[-1] - term[2]) / sc[5], 0.0, 0.0)
        # the CSV's finite-difference jerks: the slope of the linear a_ref and the second divided
        # difference of w_ref.  Both are weighted means of the motion's jerk (so a motion within the jerk
        # limit meets them), but the nodes' discretisation error is not: bound them too
        dA = A[:, 1:] - A[:, :-1]
        mean_a = (X[1, 1:] - X[1, :-1]) / h
        j_csv = ca.horzcat(dA / h, (mean_a[:, 1:] - mean_a[:, :-1]) / h)
        bnd = self.linear_bounds
        fam = {
            "voltage": V,
            "current": sub[0, :] if bnd else ca.horzcat(X[2, :], sub[0, :]),
            "acceleration": ca.horzcat(A, sub[1, :]),
            "jerk": ca.horzcat(Jk, sub[2, :], j_csv),
            "rate": X[1, :],
        }
        for name in self.families:
            if bnd and name in ("voltage", "rate"):
                continue  # node values only: variable bounds (_bounds); the current keeps its substep points
            k = LIMIT_NAMES.index(name)
            subject_to(ca.vec(fam[name]) / lim[k], -1.0, 1.0)
        if self.kind == "min_time":
            obj = Ts + 1e-6 * ca.sum2(J2) / (sc[5] ** 2 * sc[4])
        else:
            # int (dj/dt)^2 dt over the node jerks: its kinematic optimum with w, a, j given at both ends is
            # the quintic rate ramp, so the ends' j = 0 holds along the motion (int j^2 dt would tend to the
            # cubic ramp, whose jerk jumps at the ends, with the end conditions met only at the end nodes)
            dJ = Jk[:, 1:] - Jk[:, :-1]
            obj = ca.sum2(dJ**2) * N / T * sc[4] / sc[5] ** 2
        self.nlp = {"x": w, "p": p, "f": obj, "g": ca.vertcat(*g)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.lbx = np.full(w.shape[0], -np.inf)
        self.ubx = np.full(w.shape[0], np.inf)
        if Ts is not None:
            self.lbx[-1] = 1e-3
        self.ng = int(self.lbg.size)
        self.outputs = ca.Function("outputs", [w, p], [X, V, T, A, Jk, sub])
        self.derivatives = (derivative_functions(self._elements(plant), w.shape[0], self.ng, p.shape[0])
                            if self.derivative_mode == "assembled" else {})
        self.solver = get_solver(self.nlp, {**IPOPT_OPTIONS, **WARM_OPTIONS}, self.derivatives)

    def _elements(self, plant: SymbolicPlant) -> list[Element]:
        """The NLP of :meth:`_build` as elements (:mod:`ratetable.profiles.ocp_derivatives`): the same rows.

        Element types: ``interval`` ``k`` (continuity, the interior substep points' limits, the slope
        ``dA/h``, the objective's share), ``node`` ``k`` (the node limits), ``diff2`` ``k`` (the second
        divided difference of the rate) and ``boundary`` (the end conditions; the objective ``Ts``).  Each
        takes the scaled variables, so its derivatives carry the scalings' chain rule.
        """
        N, n_sub, fams, min_time = self.N, self.n_sub, self.families, self.kind == "min_time"
        nl = len(LIMIT_NAMES)
        n_p = 3 + 1 + 3 + nl + 6 + (0 if min_time else 1)
        ps = ca.SX.sym("p", n_p)
        x0, j0, term, lim, sc = ps[0:3], ps[3], ps[4:7], ps[7:7 + nl], ps[7 + nl:13 + nl]
        li = {name: lim[LIMIT_NAMES.index(name)] for name in LIMIT_NAMES}
        Ts = ca.SX.sym("Ts") if min_time else None
        T = Ts * sc[4] if min_time else ps[13 + nl]
        h = T / N
        tz = [Ts] if min_time else []
        F = _interval_function(plant, n_sub)
        node = _node_function(plant)
        # decision-variable indices: Xs (3, N+1) column-major, then Vs (N+1), then Ts
        ix = np.arange(3 * (N + 1)).reshape(N + 1, 3).T
        iv = 3 * (N + 1) + np.arange(N + 1)
        its = [[3 * (N + 1) + N + 1]] if min_time else []
        # constraint rows, in the order of _build's subject_to calls
        counter = iter(range(self.ng))

        def take(n, shape=None):
            r = np.array([next(counter) for _ in range(n)], dtype=np.int64)
            return r if shape is None else r.reshape(shape[::-1]).T

        rows = {"cont": take(3 * N, (3, N)), "x0": take(3), "wN": take(1), "aN": take(1)}
        if not min_time:
            rows["j0"], rows["jN"] = take(1), take(1)
        node_rows, int_rows, d2_rows = [], [], []
        bnd = self.linear_bounds
        for name in fams:
            if not (bnd and name in LINEAR_FAMILIES):
                node_rows.append(take(N + 1, (1, N + 1)))
            if name in ("current", "acceleration", "jerk"):
                int_rows.append(take(N * (n_sub - 1), (n_sub - 1, N)))
            if name == "jerk":
                int_rows.append(take(N, (1, N)))
                d2_rows.append(take(N - 1, (1, N - 1)))
        if next(counter, None) is not None:
            raise AssertionError("elements: fewer rows than the NLP has")

        def node_values(xs, vs):
            X, V = sc[:3] * xs, sc[3] * vs
            a, j = node(X, V)
            return X, V, a, j

        # interval k: z = [Xs_k, Xs_k+1, Vs_k, Vs_k+1, (Ts)]
        za, zb, va, vb = ca.SX.sym("xa", 3), ca.SX.sym("xb", 3), ca.SX.sym("va"), ca.SX.sym("vb")
        Xa, Va, Aa, Ja = node_values(za, va)
        Xb, Vb, Ab, Jb = node_values(zb, vb)
        x1, J2, sub = F(Xa, Va, Vb, h)
        r = [zb - (1 / sc[:3]) * x1]
        for name in fams:
            if name in ("current", "acceleration", "jerk"):
                r.append(ca.vec(sub[("current", "acceleration", "jerk").index(name), :]) / li[name])
            if name == "jerk":
                r.append((Ab - Aa) / h / li[name])
        if min_time:
            f = 1e-6 * J2 / (sc[5] ** 2 * sc[4])
        else:
            f = (Jb - Ja) ** 2 * N / T * sc[4] / sc[5] ** 2
        z = ca.vertcat(za, zb, va, vb, *tz)
        zi = [ix[:, :-1], ix[:, 1:], iv[None, :-1], iv[None, 1:]] + ([np.repeat(its, N, axis=1)] if min_time else [])
        elements = [Element("interval", ca.Function("interval_e", [z, ps], [ca.vertcat(*r), f]), np.vstack(zi),
                            np.vstack([rows["cont"]] + int_rows))]
        # node k: z = [Xs_k, Vs_k]
        X, V, A, J = node_values(za, va)
        nv = {"voltage": V, "current": X[2], "acceleration": A, "jerk": J, "rate": X[1]}
        r = [nv[name] / li[name] for name in fams if not (bnd and name in LINEAR_FAMILIES)]
        if r:
            elements.append(Element("node", ca.Function("node_e", [ca.vertcat(za, va), ps],
                                                        [ca.vertcat(*r), ca.SX(1, 1)]),
                                    np.vstack([ix, iv[None, :]]), np.vstack(node_rows)))
        # second divided difference of the rate k: z = [w_k, w_k+1, w_k+2, (Ts)]
        if d2_rows and N >= 2:
            wz = ca.SX.sym("w", 3)
            W = sc[1] * wz
            r = ((W[2] - W[1]) / h - (W[1] - W[0]) / h) / h / li["jerk"]
            zi = [ix[1, :-2], ix[1, 1:-1], ix[1, 2:]]
            elements.append(Element("diff2", ca.Function("diff2_e", [ca.vertcat(wz, *tz), ps], [r, ca.SX(1, 1)]),
                                    np.vstack(zi + ([np.repeat(its, N - 1, axis=1)] if min_time else [])),
                                    d2_rows[0]))
        # boundary: z = [Xs_0, Xs_N, Vs_0, Vs_N, (Ts)]
        r = [za - x0 / sc[:3], (Xb[1] - term[0]) / sc[1], (Ab - term[1]) / (sc[1] / sc[4])]
        if not min_time:
            r += [(Ja - j0) / sc[5], (Jb - term[2]) / sc[5]]
        brows = [rows["x0"], rows["wN"], rows["aN"]] + ([] if min_time else [rows["j0"], rows["jN"]])
        elements.append(Element("boundary", ca.Function("boundary_e", [z, ps], [ca.vertcat(*r), Ts if min_time
                                                                                 else ca.SX(1, 1)]),
                                np.concatenate([ix[:, 0], ix[:, N], [iv[0], iv[N]]] + ([its[0]] if min_time else [])),
                                np.concatenate(brows)))
        return elements

    def _unpack(self, wv) -> tuple[np.ndarray, np.ndarray, float | None]:
        """Scaled (Xs (3, N+1), Vs (1, N+1), Ts or None) from the decision vector."""
        wv = np.asarray(wv, float).ravel()
        n = 3 * (self.N + 1)
        Xs = wv[:n].reshape(self.N + 1, 3).T
        Vs = wv[n:n + self.N + 1].reshape(1, -1)
        return Xs, Vs, (float(wv[-1]) if self.kind == "min_time" else None)

    def _pack(self, Xs, Vs, Ts) -> np.ndarray:
        parts = [np.asarray(Xs, float).ravel(order="F"), np.asarray(Vs, float).ravel()]
        if self.kind == "min_time":
            parts.append([float(Ts)])
        return np.concatenate(parts)

    # ----------------------------------------------------------------------------------
    def solve(self, plant: SymbolicPlant, limits: Limits, x0, j0: float, term, scales, *, T: float | None = None,
              guess: dict | None = None, warm: bool = True, key=None, radius: float = WARM_RADIUS) -> OcpResult:
        """Solve with the given data.

        Parameters
        ----------
        x0 : (3,) initial state; j0 : initial jerk [rad/s^3];
        term : (w_N, a_N, j_N) terminal rate, acceleration, jerk;
        scales : (phi, w, i, v, T, j), positive;
        T : horizon [s] (min_jerk only);
        guess : dict with 'x' (3, N+1), 'v' (N+1,), and 'T' (min_time),
            used when there is no previous solution or ``warm`` is False;
        warm : start from the stored solution of this problem whose ``key``
            is nearest to this one's (states, voltages, horizon and
            multipliers), if any;
        key : (str, array_like, array_like), optional
            A tag (what the request is), its boundary values and horizon, and
            their scales; a successful solution is stored under it, and a warm
            start uses the nearest stored solution with the same tag within
            ``radius`` (default :data:`WARM_RADIUS`).
        """
        sc = np.asarray(scales, float)
        if not np.array_equal(plant.p, self.p_values):
            raise ValueError("ShootingProblem was built for other plant parameters; use get_problem()")
        lim = np.where(np.isfinite(limits.values()), limits.values(), 1.0)
        pv = np.concatenate([np.asarray(x0, float).ravel(), [float(j0)], np.asarray(term, float).ravel(), lim, sc]
                            + ([[float(T)]] if self.kind == "min_jerk" else []))
        near = self._nearest(key, radius) if warm else None
        use_warm = near is not None
        if use_warm:
            # in scaled variables: the neighbour's shape, stretched to this request's scales
            w0 = self._pack(near["Xs"], near["Vs"], near["Ts"])
            lam_g0, lam_x0 = near["lam_g"], near["lam_x"]
        elif guess is not None:
            w0 = self._pack(np.asarray(guess["x"]) / sc[:3, None], np.asarray(guess["v"]).reshape(1, -1) / sc[3],
                            float(guess["T"]) / sc[4] if self.kind == "min_time" else None)
            lam_g0, lam_x0 = np.zeros(self.ng), np.zeros(w0.size)
        else:
            raise ValueError("no initial guess and no previous solution to warm-start from")
        lbx, ubx = self._bounds(lim, sc)
        solver = self.solver.current(FROM_SOLUTION_OPTIONS if use_warm else None)
        source = self.solver.source
        t0 = time.perf_counter()
        sol = solver(x0=w0, p=pv, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg, lam_g0=lam_g0,
                     lam_x0=lam_x0)
        dt = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        ok = bool(stats.get("success", False))
        wv = np.asarray(sol["x"]).ravel()
        Xv, Vv, Tv, Av, Jv, Sv = (np.asarray(o) for o in self.outputs(wv, pv))
        Tv = float(Tv.ravel()[0]) if self.kind == "min_time" else float(T)
        res = OcpResult(t=np.linspace(0.0, Tv, self.N + 1), x=Xv, v=Vv.ravel(), a=Av.ravel(), j=Jv.ravel(),
                        T=Tv, status=status, success=ok, iterations=int(stats.get("iter_count", -1)),
                        solve_time=dt, n_sub=self.n_sub, warm=use_warm, sub=Sv.reshape(3, -1), plant=plant,
                        solver=source)
        if ok and key is not None:
            Xs, Vs, Ts = self._unpack(wv)
            store = self.solutions.setdefault(key[0], [])
            store.append({"key": np.asarray(key[1], float), "Xs": Xs, "Vs": Vs, "Ts": Ts,
                          "lam_g": np.asarray(sol["lam_g"]).ravel(), "lam_x": np.asarray(sol["lam_x"]).ravel()})
            del store[:-MAX_STORED]
        return res

    def _bounds(self, lim: np.ndarray, sc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``lbx, ubx``: the horizon's floor and, with :attr:`linear_bounds`, ``|V|, |i|, |w| <= limit`` at
        the nodes in scaled variables (``|Vs| <= v_max / sc_v``, ...)."""
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        if self.linear_bounds:
            n = 3 * (self.N + 1)
            where = {"voltage": (slice(n, n + self.N + 1), sc[3]), "current": (slice(2, n, 3), sc[2]),
                     "rate": (slice(1, n, 3), sc[1])}
            for name in LINEAR_FAMILIES:
                if name in self.families:
                    idx, s = where[name]
                    b = lim[LIMIT_NAMES.index(name)] / s
                    lbx[idx], ubx[idx] = -b, b
        return lbx, ubx

    def _nearest(self, key, radius: float = WARM_RADIUS) -> dict | None:
        """The stored solution with the same tag within ``radius`` (relative, per component), if any."""
        if key is None or not self.solutions.get(key[0]):
            return None
        store = self.solutions[key[0]]
        k = np.asarray(key[1], float)
        s = np.asarray(key[2], float)
        d = [float(np.max(np.abs(sol["key"] - k) / s)) for sol in store]
        best = int(np.argmin(d))
        return store[best] if d[best] <= radius else None


_PROBLEMS: dict[tuple, ShootingProblem] = {}


def get_problem(plant: SymbolicPlant, kind: str, N: int, n_sub: int, limits: Limits) -> ShootingProblem:
    """The cached problem for ``(model, parameters, kind, N, n_sub, finite limit families)``.

    Its derivatives and its linear limits are made as :data:`DEFAULT_DERIVATIVES` and
    :data:`DEFAULT_LINEAR_BOUNDS` say (part of the cache key).
    """
    families = tuple(n for n, v in zip(LIMIT_NAMES, limits.values()) if math.isfinite(v))
    key = (id(plant.model), plant.p.tobytes(), kind, int(N), int(n_sub), families, DEFAULT_DERIVATIVES,
           DEFAULT_LINEAR_BOUNDS)
    prob = _PROBLEMS.get(key)
    if prob is None:
        prob = _PROBLEMS[key] = ShootingProblem(plant, kind, N, n_sub, families, derivatives=DEFAULT_DERIVATIVES,
                                                linear_bounds=DEFAULT_LINEAR_BOUNDS)
    return prob
