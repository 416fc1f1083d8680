"""The profile kinds: minimum-time and minimum-jerk rate changes, dwells, sinusoids.

* :func:`min_time` - fastest change ``w0 -> w1`` under the limits (OCP);
* :func:`min_jerk` - smoothest change ``w0 -> w1`` in a given time (OCP);
* :func:`dwell` - a min-jerk entry ramp, then a constant (low) rate;
* :func:`sine` - ``w = w_c + A sin(2 pi f t)`` for whole cycles, entered
  and left by min-jerk ramps that match rate, acceleration and jerk.

Design decisions
----------------
A dwell and a sinusoid are fully prescribed motions: nothing is left to
optimise while they run, so their feed-forward is the model's exact inverse
(:mod:`ratetable.profiles.inverse`; the table is flat in its angle), and the
OCPs only build the transitions into and out of them.  Every profile is
checked against every limit at every node before it is returned; a request
that cannot be met raises :class:`InfeasibleProfileError` naming the limit
that binds, either from the cheap necessary conditions of
:mod:`ratetable.profiles.limits` (before any solve) or from the prescribed
motion's inverse dynamics.

The minimum-time problem is bracketed before it is solved: a lower bound from
the current-limited acceleration and the acceleration/jerk limits
(:func:`~ratetable.profiles.limits.time_lower_bound`) and a feasible
S-curve found by bisection on its acceleration (:func:`feasible_scurve`),
which is also the cold initial guess and the horizon that sets the number of
substeps.  A solution slower than that S-curve is a local minimum from a bad
warm start and is re-solved cold.

Closed forms first: where the optimum is known (the S-curve at the time lower bound, the quintic, the
quintic rises at the acceleration limit; the bang-bang voltage where the current and voltage limits bind,
the jerk-limited rise to the current limit under a jerk limit) and meets every limit, it is returned
without an OCP (:mod:`ratetable.profiles.closed_form`; ``method="ocp"`` solves the OCP anyway).  Those
two current-limited ones need no S-curve (their ``bounds`` hold ``None`` for it).

Limits between nodes: where the rate comes near zero the friction flips
faster than a node spacing, so the OCP is solved on a model whose friction
is smoothed and the real model's inverse dynamics gives ``v_ff`` where the
two differ (:mod:`ratetable.profiles.flip`, :func:`_ocp_model`,
:func:`_ocp_profile`); the substeps per interval follow the motion's
stiffness (:func:`_grid`).  Every profile's ``phi_ref`` is the integral of
its ``w_ref`` interpolant (:func:`ratetable.profiles.profile.integrate_rate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ratetable.errors import ConfigError
from ratetable.profiles import closed_form as cf
from ratetable.profiles.errors import InfeasibleProfileError, ProfileSolverError
from ratetable.profiles.inverse import inverse_dynamics
from ratetable.profiles.least_snap import LEAST_SNAP, least_snap_pieces
from ratetable.profiles.kinematics import Trajectory, quintic_from, quintic_to, scurve, scurve_time, smoothstep
from ratetable.profiles.limits import (LIMIT_NAMES, Limits, check_rate_holdable, current_limited_acceleration,
                                       time_lower_bound, violations)
from ratetable.profiles.limits import peaks as limit_peaks
from ratetable.profiles.ocp import OcpResult, get_problem, substeps_for
from ratetable.profiles.profile import Profile, integrate_rate
from ratetable.profiles.flip import Smoothing, compensate, real_current, smoothed_plant, tightened
from ratetable.profiles.refine import SAMPLES, flip_density, graded_times, jerk_tolerance, resolution
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["ProfileResult", "min_time", "min_jerk", "dwell", "sine", "feasible_scurve", "N_BUCKETS",
           "check_motion", "METHODS"]

#: Interval counts used (the smallest one >= T / tau_e is taken): few distinct problems, so the cache hits.
N_BUCKETS = (100, 150, 200, 300, 400, 600, 800, 1200, 1600, 2400, 3200, 4800, 6400)
#: Relative tolerance on limits when a solution or motion is checked (IPOPT meets them to ~1e-8).
LIMIT_RTOL = 1e-6
#: Nodes per period of the sinusoid (v_ff is held linearly between nodes: relative error ~ (2 pi/n)^2/8).
SINE_NODES_PER_PERIOD = 256
#: Nodes per period of the highest cogging harmonic during a dwell.
COG_NODES_PER_PERIOD = 64
#: Most nodes of a dwell's hold (beyond it, split the dwell).
MAX_HOLD_NODES = 500_000
#: Largest ``h_sub |df/dx|`` of a ROS2 substep (measured: 1.35 missed the jerk limit by 7 % on the FMU
#: replay at the corners of a bang-bang jerk, 0.67 by 3 %).
STEP_STIFFNESS = 0.7
#: Most ROS2 substeps per interval.
MAX_SUBSTEPS = 8
#: How near (per key component, relative) a stored minimum-time solution must be to warm-start a request.
#: Measured (issue 20, N = 300, requests 2.5-5 % apart): a warm start from such a neighbour took 17-22
#: IPOPT iterations and always ended above the S-curve's time, so it was re-solved cold (24-27
#: iterations): 41-49 iterations instead of 24-27.  So only a repeat of a request starts warm.
MIN_TIME_WARM_RADIUS = 1e-3
#: The minimum-time cold start is the feasible S-curve with its acceleration and jerk scaled by this factor
#: (a little longer): strictly inside the limits the optimum presses on, where an interior-point method starts
#: well.  Measured (issue 20, six requests 60-300 deg/s, N 150-400): 17-24 IPOPT iterations, mean 19.5,
#: against 18-26, mean 22.8, from the S-curve itself; the optimum the same to 1.5e-8 relative in T.
GUESS_INSIDE = 0.995
#: A warm-started minimum-time solution slower than the feasible S-curve by more than this fraction is a
#: poor local minimum and is solved again cold.  Not zero: where the acceleration and jerk limits bind the
#: S-curve is the optimum of the continuous problem, and the OCP's (limits also between the nodes and on the
#: CSV's finite differences) is slower by 4e-5 to 1.3e-4 (measured, six requests), so a 1e-6 test re-solved
#: every warm start.
MIN_TIME_SLOWER = 1e-3
#: The OCP uses the smoothed model (:mod:`ratetable.profiles.flip`) when the motion's rate comes within
#: this many ``w_min`` of zero (beyond it the two models' frictions agree to ~1e-17).
NEAR_ZERO = 20.0
#: ``method`` of the kinds: ``'auto'`` returns the closed-form optimum (the S-curve, the quintic) when it
#: meets every limit and solves the OCP otherwise (:mod:`ratetable.profiles.closed_form`); ``'ocp'`` always
#: solves the OCP.
METHODS = ("auto", "ocp")


@dataclass
class ProfileResult:
    """A generated profile and how it was obtained.

    Attributes
    ----------
    profile : Profile
    kind : str
    limits : Limits
    peaks : dict
        Largest ``|value|`` per limit family over all nodes and substep
        points, and ``'current'`` etc. in SI.
    solve_time : float
        Total IPOPT wall time [s]; iterations: total IPOPT iterations.
    bounds : (float, float | None) or None
        Minimum time only: hand lower bound and feasible S-curve time [s] (None for the current-limited
        closed forms, bang-bang and jerk-limited, which need no S-curve).
    ocp : list of OcpResult
    """

    profile: Profile
    kind: str
    limits: Limits
    peaks: dict
    solve_time: float = 0.0
    iterations: int = 0
    bounds: tuple | None = None
    ocp: list = field(default_factory=list, repr=False)


# --- helpers ----------------------------------------------------------------------------------------
def _tau_e(plant: SymbolicPlant) -> float:
    return plant.param("L") / plant.param("R")


def _grid(plant: SymbolicPlant, T: float, N: int | None, stiffness: float = 0.0) -> tuple[int, int]:
    """(intervals, substeps) for horizon ``T``: intervals <= L/R, substeps from the motion's stiffness.

    One ROS2 step per interval of ``L/R`` is accurate while the current
    equation is as stiff as ``R/L``; the amplifier's fold-back makes it
    stiffer (``|df_i/di|`` 2.5e3 1/s at 7 A, 9e3 at 9 A for the default
    table), and at the corners of a bang-bang jerk the replayed jerk then
    missed its limit by 5-7 % with one or two substeps.  So each substep is
    kept to ``h_sub * stiffness <= STEP_STIFFNESS``, ``stiffness`` [1/s] the
    largest along the hand guess (at most :data:`MAX_SUBSTEPS`).
    """
    tau_e = _tau_e(plant)
    need = substeps_for(T, tau_e)
    if N is None:
        N = next((n for n in N_BUCKETS if n >= need), None)
        if N is None:
            raise ConfigError(f"a {T:.4g} s transition needs {need} intervals of at most L/R = "
                              f"{tau_e:.3g} s; more than the largest problem ({N_BUCKETS[-1]})")
    h = T / int(N)
    n_sub = max(substeps_for(h, tau_e), math.ceil(h * stiffness / STEP_STIFFNESS - 1e-9))
    return int(N), int(min(max(n_sub, 1), MAX_SUBSTEPS))


def _stiffness(plant: SymbolicPlant, guess: dict, limits: Limits, at_current_limit: bool = False) -> float:
    """Largest ``|eig(df/dx)|`` [1/s] along a guess (and at ``i = +-i_max`` when the current may bind)."""
    x = np.asarray(guess["x"], float)
    k = np.unique(np.linspace(0, x.shape[1] - 1, 64).astype(int))
    xs, vs = x[:, k], np.asarray(guess["v"], float)[k]
    if at_current_limit:
        lim = np.vstack([xs[0], xs[1], np.sign(xs[2] + 1e-300) * limits.i_max])
        xs, vs = np.hstack([xs, lim]), np.r_[vs, vs]
    return float(np.max(plant.stiffness(xs, vs)))


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise ConfigError(f"profile method must be one of {', '.join(METHODS)}, got {method!r}")


def _violations(pk: dict[str, float], limits: Limits, rtol: float = LIMIT_RTOL) -> list[str]:
    return violations(pk, limits, rtol)


def check_motion(plant: SymbolicPlant, limits: Limits, traj: Trajectory, what: str):
    """Inverse dynamics of a prescribed motion; raise naming the binding limits if it breaks any.

    Returns the :class:`~ratetable.profiles.inverse.InverseDynamics` at the samples.
    """
    inv = inverse_dynamics(plant, traj.phi, traj.w, traj.a, traj.j)
    pk = limit_peaks(np.nan_to_num(inv.i), np.nan_to_num(inv.v), traj.a, traj.j, traj.w)
    bad = _violations(pk, limits)
    details = [f"needs {pk[n]:.4g} against the {limits.describe(n)}" for n in bad]
    if not np.all(inv.ok):
        k = int(np.flatnonzero(~inv.ok)[0])
        bad = ["voltage"] + [b for b in bad if b != "voltage"]
        details.insert(0, f"needs more voltage than the amplifier's asymptote V_max = {plant.param('V_max'):.4g} V "
                          f"from t = {traj.t[k]:.6g} s")
    if bad:
        raise InfeasibleProfileError(f"{what}: {'; '.join(details)} (binding: {', '.join(bad)})", bad)
    return inv


def feasible_scurve(plant: SymbolicPlant, limits: Limits, w0: float, w1: float, phi0: float = 0.0,
                    n: int = 401, iters: int = 30):
    """A feasible S-curve ``w0 -> w1``: the largest acceleration (bisection) whose motion meets every limit.

    The jerk is ``j_max`` when finite, else the acceleration reached in ten
    electrical time constants.  Returns ``(trajectory, inverse dynamics)``.
    """
    a_best, a_worst, _ = current_limited_acceleration(plant, limits, w0, w1)
    A0 = min(limits.a_max, a_best)
    J = limits.j_max if math.isfinite(limits.j_max) else A0 / (10 * _tau_e(plant))

    def ok(A):
        tr = scurve(w0, w1, A, J, n=n, phi0=phi0)
        try:
            return tr, check_motion(plant, limits, tr, "S-curve")
        except InfeasibleProfileError:
            return None

    got = ok(A0)
    if got is not None:
        return got
    lo, hi, best = 0.0, A0, None
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        got = ok(mid)
        if got is None:
            hi = mid
        else:
            lo, best = mid, got
    if best is None:
        raise InfeasibleProfileError(
            f"no S-curve {w0:.6g} -> {w1:.6g} rad/s meets the limits ({limits.as_meta()}) even at "
            f"{hi:.3g} rad/s2", ["voltage", "current"])
    return best


def _scales(traj: Trajectory, limits: Limits, T: float, w0: float, w1: float):
    dphi = float(np.ptp(traj.phi))
    w_s = max(abs(w0), abs(w1), abs(w1 - w0), 1e-6)
    j_s = limits.j_max if math.isfinite(limits.j_max) else max(np.max(np.abs(traj.j)), w_s / T**2)
    return np.array([max(dphi, w_s * T, 1e-9), w_s, limits.i_max, limits.v_max, T, j_s])


def _guess(plant: SymbolicPlant, traj: Trajectory, limits: Limits):
    # where the hand motion is beyond the amplifier the guess takes the limit (IPOPT repairs it)
    inv = inverse_dynamics(plant, traj.phi, traj.w, traj.a, traj.j)
    sgn = np.where(traj.a >= 0, 1.0, -1.0)
    i = np.clip(np.where(np.isfinite(inv.i), inv.i, sgn * limits.i_max), -limits.i_max, limits.i_max)
    v = np.clip(np.where(np.isfinite(inv.v), inv.v, sgn * limits.v_max), -limits.v_max, limits.v_max)
    return {"x": np.vstack([traj.phi, traj.w, i]), "v": v}


def _start_state(plant: SymbolicPlant, phi0: float, w0: float, a0: float = 0.0, j0: float = 0.0):
    inv = inverse_dynamics(plant, phi0, w0, a0, j0)
    if not np.all(inv.ok):
        raise InfeasibleProfileError(f"the start state (rate {w0:.6g} rad/s) needs more voltage than the "
                                     "amplifier can give; the voltage limit binds", ["voltage"])
    return np.array([phi0, w0, float(inv.i[0])]), float(inv.v[0])


def _diagnose(res: OcpResult, limits: Limits, what: str) -> Exception:
    pk = res.peaks()
    bad = _violations(pk, limits, rtol=1e-4)
    if bad:
        detail = "; ".join(f"{pk[n]:.4g} against the {limits.describe(n)}" for n in bad)
        return InfeasibleProfileError(
            f"{what}: IPOPT found no profile within the limits ({res.status}); its closest attempt "
            f"still exceeds {detail} (binding: {', '.join(bad)})", bad)
    return ProfileSolverError(f"{what}: IPOPT failed ({res.status}) after {res.iterations} iterations")


def _ocp_model(plant: SymbolicPlant, limits: Limits, w) -> tuple[SymbolicPlant, Smoothing | None]:
    """The model an OCP is solved on: the smoothed model when rates ``w`` come near zero.

    Only with an acceleration or jerk limit: the flip moves the acceleration, not the current (a
    state) nor the voltage, so without those limits there is nothing between the nodes to keep.
    """
    if not (math.isfinite(limits.a_max) or math.isfinite(limits.j_max)):
        return plant, None
    sm = smoothed_plant(plant, limits)
    if sm is None or np.min(np.abs(np.asarray(w, float))) > NEAR_ZERO * sm.w_min:
        return plant, None
    return sm.plant, sm


def _solve_compensated(plant: SymbolicPlant, sm: Smoothing | None, limits: Limits, run, what: str):
    """``run(ocp_limits) -> (result, solves)``, then its compensated profile: (result, solves, profile, peaks).

    The real current is the smoothed model's plus the frictions' difference; when that exceeds the
    current limit at a node, the OCP is solved again with the limit lowered by the largest difference.
    """
    res, results = run(limits)
    if sm is not None and np.max(np.abs(real_current(plant, res.x, res.a))) > limits.i_max * (1 + LIMIT_RTOL):
        res, more = run(tightened(limits, sm))
        results = results + more
    prof, peaks = _ocp_profile(plant, sm, limits, res, what)
    return res, results, prof, peaks


def _ocp_profile(plant: SymbolicPlant, sm: Smoothing | None, limits: Limits, res: OcpResult,
                 what: str) -> tuple[Profile, dict]:
    """The profile of an OCP solution, compensated for the real friction where it was smoothed, and its peaks."""
    peaks = res.peaks()
    if sm is None:
        t, phi, w, a, v = res.t, res.x[0], res.x[1], res.a, res.v
    else:
        t, phi, w, a, v, pk = compensate(plant, sm, limits, res.t, res.x, res.v, what)
        peaks = {**peaks, **{n: max(peaks[n], pk[n]) for n in pk}}
    # phi_ref: the integral of the w_ref interpolant, not the integrator's angle (they differ by its error)
    return Profile(t, integrate_rate(t, w, a, phi[0]), w, a, v), peaks


def _flip_meta(sm: Smoothing | None) -> str:
    if sm is None:
        return "none (the rate stays away from zero)"
    return (f"optimised with the friction's low-speed scales raised to {sm.w_min:.3g} rad/s, "
            "v_ff from the real model's inverse where the two differ")


_CLOSED_FLIP = "v_ff from the real model's inverse, nodes graded where the rate crosses zero"


def _consistent(prof: Profile, meta: dict) -> Profile:
    """``prof`` with ``phi_ref`` re-integrated from its first node (joins add rounding) and ``meta``."""
    return Profile(prof.t, integrate_rate(prof.t, prof.w_ref, prof.a_ref, prof.phi_ref[0]), prof.w_ref,
                   prof.a_ref, prof.v_ff, meta=meta)


def _check_result(res: OcpResult, limits: Limits, what: str) -> None:
    bad = _violations(res.peaks(), limits)
    if bad:
        pk = res.peaks()
        raise ProfileSolverError(f"{what}: the solution exceeds "
                                 + "; ".join(f"{pk[n]:.6g} against the {limits.describe(n)}" for n in bad))


# --- the kinds ----------------------------------------------------------------------------------------
def min_time(plant: SymbolicPlant, w0: float, w1: float, limits: Limits | None = None, *, N: int | None = None,
             phi0: float = 0.0, warm: bool = True, method: str = "auto") -> ProfileResult:
    """Minimum-time rate change ``w0 -> w1`` [rad/s] from a steady start to ``a = 0`` at ``w1``.

    Parameters
    ----------
    plant : SymbolicPlant
    w0, w1 : float
        Start and target rate [rad/s].
    limits : Limits, optional
        Default :meth:`Limits.from_plant` (0.9 V_max, 0.9 I_max).
    N : int, optional
        Shooting intervals; default the smallest of :data:`N_BUCKETS` with
        ``T_scurve / N <= L/R`` (the feasible S-curve bounds the optimum).
    phi0 : float
        Start angle [rad] (the cogging torque depends on it).
    warm : bool
        Allow a warm start from a stored solution of a request within
        :data:`MIN_TIME_WARM_RADIUS` (farther neighbours measured slower
        than a cold start).
    method : str
        ``'auto'`` (default): a closed form when one meets every limit along its motion, without an OCP
        (:mod:`ratetable.profiles.closed_form`): the S-curve when it takes exactly the lower bound's
        time; where the current binds, the bang-bang voltage (no jerk limit) or the jerk-limited rise to
        the current limit (see :func:`_closed_min_time`); otherwise, and always with ``'ocp'`` or an
        explicit ``N``, the OCP is solved.

    Raises
    ------
    InfeasibleProfileError
        When a rate cannot be held or reached within ``limits``.
    ProfileSolverError
        When IPOPT fails on a request the checks found feasible.
    """
    _check_method(method)
    limits = limits or Limits.from_plant(plant)
    what = f"minimum-time change {w0:.6g} -> {w1:.6g} rad/s"
    if w0 == w1:
        raise ConfigError(f"{what}: start and target rate are equal")
    check_rate_holdable(plant, limits, w0, "start rate")
    check_rate_holdable(plant, limits, w1, "target rate")
    T_lb, binding = time_lower_bound(plant, limits, w0, w1)
    if method == "auto" and N is None:
        got = _closed_min_time(plant, limits, w0, w1, phi0, T_lb)
        if got is not None:
            shape, prof, peaks = got
            upper = {"T_scurve": f"{shape.T!r} s"} if shape.status == cf.SCURVE else {}
            prof = _consistent(prof, meta={"kind": "min-time", "w0": f"{w0!r} rad/s", "w1": f"{w1!r} rad/s",
                                           "limits": limits.as_meta(), "T": f"{shape.T!r} s",
                                           "T_lower_bound": f"{T_lb!r} s ({', '.join(binding)})", **upper,
                                           "N": str(shape.t.size - 1), "n_sub": "0",
                                           "method": shape.status, "friction_flip": _CLOSED_FLIP})
            return ProfileResult(prof, "min-time", limits, peaks, 0.0, 0,
                                 (T_lb, shape.T if upper else None), [])
    bb, _inv_bb = feasible_scurve(plant, limits, w0, w1, phi0)
    T_bb = bb.duration
    op, sm = _ocp_model(plant, limits, bb.w)
    N, n_sub = _grid(op, T_bb, N, _stiffness(op, _guess(op, bb, limits), limits, "current" in binding))
    prob = get_problem(op, "min_time", N, n_sub, limits)
    x0, _v0 = _start_state(op, phi0, w0)
    # the cold start: the S-curve a little inside the acceleration and jerk it reached (see GUESS_INSIDE)
    A_g = GUESS_INSIDE * float(np.max(np.abs(bb.a)))
    J_g = GUESS_INSIDE * (limits.j_max if math.isfinite(limits.j_max) else float(np.max(np.abs(bb.j))))
    T_g = scurve_time(w1 - w0, A_g, J_g)
    guess_tr = scurve(w0, w1, A_g, J_g, t=np.linspace(0, T_g, N + 1), phi0=phi0)
    guess = {**_guess(op, guess_tr, limits), "T": T_g}
    sc = _scales(bb, limits, T_bb, w0, w1)
    key = ("up" if w1 > w0 else "down", (w0, w1), (abs(w1 - w0),) * 2)

    def run(lim):
        res = prob.solve(op, lim, x0, 0.0, (w1, 0.0, 0.0), sc, guess=guess, warm=warm, key=key,
                         radius=MIN_TIME_WARM_RADIUS)
        results = [res]
        if res.warm and (not res.success or res.T > T_bb * (1 + MIN_TIME_SLOWER)):
            res = prob.solve(op, lim, x0, 0.0, (w1, 0.0, 0.0), sc, guess=guess, warm=False, key=key)
            results.append(res)
        if not res.success:
            raise _diagnose(res, lim, what)
        _check_result(res, lim, what)
        return res, results

    res, results, prof, peaks = _solve_compensated(plant, sm, limits, run, what)
    prof = _consistent(prof, meta={"kind": "min-time", "w0": f"{w0!r} rad/s", "w1": f"{w1!r} rad/s",
                                   "limits": limits.as_meta(), "T": f"{res.T!r} s",
                                   "T_lower_bound": f"{T_lb!r} s ({', '.join(binding)})",
                                   "T_scurve": f"{T_bb!r} s", "N": str(N), "n_sub": str(n_sub),
                                   "method": "OCP", "friction_flip": _flip_meta(sm), "ipopt": res.status})
    return ProfileResult(prof, "min-time", limits, peaks, sum(r.solve_time for r in results),
                         sum(r.iterations for r in results), (T_lb, T_bb), results)


def _closed_min_time(plant: SymbolicPlant, limits: Limits, w0: float, w1: float, phi0: float, T_lb: float):
    """The closed-form minimum-time profile ``(ClosedForm, Profile, peaks)`` when one meets every limit, else None.

    * With a jerk limit, the S-curve at the lower bound's acceleration (``min(a_max, a_best)``) takes exactly
      the lower bound's time: when its motion meets every limit, nothing is faster.
    * Else, with a jerk limit and no acceleration limit below the current's, the jerk-limited rise to the
      current limit, the current held, the jerk-limited stop (:func:`closed_form.jerk_limited_pieces`).
    * Else, without a jerk limit, the bang-bang voltage (:func:`_bang_bang`), the optimum under the voltage
      and current limits, when it meets the others.
    """
    A = min(limits.a_max, current_limited_acceleration(plant, limits, w0, w1)[0])
    if math.isfinite(limits.j_max) and scurve_time(w1 - w0, A, limits.j_max) <= T_lb * (1 + 1e-12):
        try:  # the first test of feasible_scurve: 401 samples
            check_motion(plant, limits, scurve(w0, w1, A, limits.j_max, n=401, phi0=phi0), "S-curve")
        except InfeasibleProfileError:
            pass
        else:
            got = cf.closed_form_profile(plant, limits, cf.scurve_pieces(w0, w1, A, limits.j_max, phi0), cf.SCURVE)
            if got is not None:
                return got
    if math.isfinite(limits.j_max):
        if limits.a_max < current_limited_acceleration(plant, limits, w0, w1)[0]:
            return None  # the acceleration limit binds somewhere, the current elsewhere: the OCP
        pieces = cf.jerk_limited_pieces(plant, limits, _start_state(plant, phi0, w0)[0], w1)
        return None if pieces is None else cf.closed_form_profile(plant, limits, pieces, cf.JERK_LIMITED)
    return _bang_bang(plant, limits, w0, w1, phi0)


def _bang_bang(plant: SymbolicPlant, limits: Limits, w0: float, w1: float, phi0: float):
    """The bang-bang voltage's minimum-time profile (:func:`closed_form.bang_bang_pieces`) when it meets every
    limit, else None.  Skipped at once when its first jerk (the voltage's step at the start) is above a jerk
    limit, or the current limit's acceleration above an acceleration limit."""
    x0, _v0 = _start_state(plant, phi0, w0)
    s = 1.0 if w1 > w0 else -1.0
    if math.isfinite(limits.j_max) and abs(float(plant.jerk(x0, s * limits.v_max, plant.p))) > limits.j_max:
        return None
    if limits.a_max < current_limited_acceleration(plant, limits, w0, w1)[1]:
        return None
    pieces = cf.bang_bang_pieces(plant, limits, x0, w1)
    if pieces is None:
        return None
    return cf.closed_form_profile(plant, limits, pieces, cf.BANG_BANG)


def _snap_cost(res: OcpResult) -> float:
    """The min-jerk objective: ``int (dj/dt)^2 dt`` over the node jerks, intervals weighted by ``T/N`` [rad^2/s^7]."""
    return float(np.sum(np.diff(res.j) ** 2) * (res.t.size - 1) / res.T)


def _min_jerk_ocp(plant, limits, x0, j0, term, T, N, what, warm, key, guess_tr, snap_bound=None, method="auto"):
    """A min-jerk change from the real model's state ``x0``: (result, solves, n_sub, smoothing, profile, peaks).

    With ``method`` ``'auto'`` and no ``N``, the quintic through the end values when it meets every limit,
    or (rest to rest) the optimum at the acceleration limit (:func:`~ratetable.profiles.closed_form.plateau_pieces`)
    when that meets every other limit (:mod:`ratetable.profiles.closed_form`), or else the least-snap motion of
    :mod:`ratetable.profiles.least_snap` when it meets every limit along its motion (``result`` is then a
    :class:`~ratetable.profiles.closed_form.ClosedForm`, no solves, ``n_sub`` 0); else the OCP.
    """
    if method == "auto" and N is None:
        a0 = float(np.asarray(plant.accel(x0, plant.p)).ravel()[0])
        got = cf.closed_form_profile(plant, limits, cf.quintic_pieces(float(x0[1]), a0, float(j0), *map(float, term),
                                                                      float(T), float(x0[0])),
                                     "closed form: the quintic through the end values")
        rest_to_rest = (abs(a0) <= 1e-12 * max(1.0, limits.a_max if math.isfinite(limits.a_max) else 1.0)
                        and j0 == 0.0 and term[1] == 0.0 and term[2] == 0.0)
        if got is None and rest_to_rest:
            # the quintic breaks a limit: if it is the acceleration's, the optimum under it alone
            plateau = cf.plateau_pieces(float(x0[1]), float(term[0]), float(T), limits.a_max, float(x0[0]))
            if plateau is not None:
                got = cf.closed_form_profile(plant, limits, plateau,
                                             "closed form: quintic rises to the acceleration limit")
        if got is None:
            # a limit that depends on the state (the current's, the voltage's): the least-snap QPs
            pieces = least_snap_pieces(plant, limits, (float(x0[0]), float(x0[1]), a0, float(j0)),
                                       tuple(map(float, term)), float(T))
            if pieces is not None:
                got = cf.closed_form_profile(plant, limits, pieces, LEAST_SNAP)
        if got is not None:
            shape, prof, peaks = got
            return shape, [], 0, None, prof, peaks
    coarse = guess_tr(201)
    op, sm = _ocp_model(plant, limits, coarse.w)
    if sm is not None:
        # the same motion (phi, w, a, j) on the smoothed model: its own current
        x0, _ = _start_state(op, float(x0[0]), float(x0[1]), float(plant.accel(x0, plant.p)), j0)
    N, n_sub = _grid(op, T, N, _stiffness(op, _guess(op, coarse, limits), limits))
    prob = get_problem(op, "min_jerk", N, n_sub, limits)
    guess_tr = guess_tr(N + 1)
    sc = _scales(guess_tr, limits, T, float(x0[1]), float(term[0]))
    guess = _guess(op, guess_tr, limits)
    guess["x"][:, 0] = x0

    def run(lim):
        res = prob.solve(op, lim, x0, j0, term, sc, T=T, guess=guess, warm=warm, key=key)
        results = [res]
        # a warm start can land in a poor local minimum (the problem is not convex): when the hand
        # quintic's cost int (dj/dt)^2 dt is known, a warm result above it is re-solved from the quintic
        bad_local = snap_bound is not None and res.success and _snap_cost(res) > snap_bound * (1 + 1e-3)
        if res.warm and (not res.success or bad_local):
            res = prob.solve(op, lim, x0, j0, term, sc, T=T, guess=guess, warm=False, key=key)
            results.append(res)
        if not res.success:
            raise _diagnose(res, lim, what)
        _check_result(res, lim, what)
        return res, results

    res, results, prof, peaks = _solve_compensated(plant, sm, limits, run, what)
    return res, results, n_sub, sm, prof, peaks


def min_jerk(plant: SymbolicPlant, w0: float, w1: float, T: float, limits: Limits | None = None, *,
             N: int | None = None, phi0: float = 0.0, a1: float = 0.0, warm: bool = True,
             method: str = "auto") -> ProfileResult:
    """Smoothest (least ``int (dj/dt)^2 dt``) rate change ``w0 -> w1`` in ``T`` seconds.

    Starts steady (``a = j = 0``) and ends with acceleration ``a1`` [rad/s^2]
    and zero jerk.  ``N`` defaults to the smallest of :data:`N_BUCKETS` with
    ``T / N <= L/R``; ``phi0``, ``warm`` as for :func:`min_time`.  ``T`` below the hand lower bound raises
    :class:`InfeasibleProfileError` naming the limits that set the bound.  ``method`` ``'auto'`` (default)
    returns the quintic through the end values when it meets every limit along its motion (it is then
    the optimum, :mod:`ratetable.profiles.closed_form`), or, when only the acceleration limit stops it, the
    optimum at that limit if it meets every other; or else (a limit that depends on the state binds: the
    current's, the voltage's) the least-snap motion by a few QPs (:mod:`ratetable.profiles.least_snap`) when it
    meets every limit along its motion; else it solves the OCP; ``'ocp'`` always solves it.
    """
    _check_method(method)
    limits = limits or Limits.from_plant(plant)
    what = f"minimum-jerk change {w0:.6g} -> {w1:.6g} rad/s in {T:.6g} s"
    if not T > 0:
        raise ConfigError(f"{what}: the duration must be > 0")
    check_rate_holdable(plant, limits, w0, "start rate")
    check_rate_holdable(plant, limits, w1, "target rate")
    if w0 != w1 and a1 == 0.0:
        T_lb, binding = time_lower_bound(plant, limits, w0, w1)
        if T < T_lb:
            raise InfeasibleProfileError(
                f"{what}: no rate change is faster than {T_lb:.6g} s under "
                + ", ".join(limits.describe(b) for b in binding) + f" (binding: {', '.join(binding)})", binding)
    x0, _ = _start_state(plant, phi0, w0)
    key = ("ramp-up" if w1 >= w0 else "ramp-down", (w0, w1, a1, T),
           (max(abs(w1 - w0), 1e-3),) * 2 + (max(abs(w1 - w0) / T, 1e-3), T))
    # the quintic's int (dj/dt)^2 dt = 720 dw^2 / T^5
    res, results, n_sub, sm, prof, peaks = _min_jerk_ocp(plant, limits, x0, 0.0, (w1, a1, 0.0), T, N, what, warm, key,
                                                 lambda n: smoothstep(w0, w1, T, n=n, phi0=phi0),
                                                 snap_bound=720 * (w1 - w0) ** 2 / T**5 if a1 == 0.0 else None,
                                                 method=method)
    N = res.x.shape[1] - 1
    closed = isinstance(res, cf.ClosedForm)
    prof = _consistent(prof, meta={"kind": "min-jerk", "w0": f"{w0!r} rad/s", "w1": f"{w1!r} rad/s",
                                   "T": f"{T!r} s", "limits": limits.as_meta(), "N": str(N), "n_sub": str(n_sub),
                                   "method": res.status if closed else "OCP",
                                   "friction_flip": _CLOSED_FLIP if closed else _flip_meta(sm),
                                   "ipopt": "not run" if closed else res.status})
    return ProfileResult(prof, "min-jerk", limits, peaks, sum(r.solve_time for r in results),
                         sum(r.iterations for r in results), None, results)


def _merge_peaks(*dicts):
    return {n: max(d[n] for d in dicts) for n in LIMIT_NAMES}


def _hold_profile(plant, limits, traj: Trajectory, what: str) -> tuple[Profile, dict]:
    inv = check_motion(plant, limits, traj, what)
    return Profile(traj.t, traj.phi, traj.w, traj.a, inv.v), limit_peaks(inv.i, inv.v, traj.a, traj.j, traj.w)


def dwell(plant: SymbolicPlant, rate: float, duration: float, limits: Limits | None = None, *, w0: float = 0.0,
          ramp: float | None = None, N: int | None = None, phi0: float = 0.0, warm: bool = True,
          method: str = "auto") -> ProfileResult:
    """A min-jerk ramp ``w0 -> rate`` in ``ramp`` seconds, then ``duration`` seconds at ``rate`` [rad/s].

    The hold's nodes resolve the cogging torque (:data:`COG_NODES_PER_PERIOD` per
    period of its highest harmonic), so ``v_ff`` carries the cogging and
    friction feed-forward of the model.  ``ramp`` defaults to twice the hand
    lower bound of the rate change (at least 0.1 s).  ``method`` as for :func:`min_jerk` (the ramp).
    """
    _check_method(method)
    limits = limits or Limits.from_plant(plant)
    if not duration > 0:
        raise ConfigError(f"dwell duration must be > 0, got {duration!r}")
    check_rate_holdable(plant, limits, rate, "dwell rate")
    parts, peaks, results = [], [], []
    phi = phi0
    if rate != w0:
        if ramp is None:
            ramp = max(0.1, 2 * time_lower_bound(plant, limits, w0, rate)[0])
        r = min_jerk(plant, w0, rate, ramp, limits, N=N, phi0=phi0, warm=warm, method=method)
        parts.append(r.profile)
        peaks.append(r.peaks)
        results += r.ocp
        phi = float(r.profile.phi_ref[-1])
    n_cog = plant.param("N_cog")
    period = 2 * np.pi / (3 * n_cog * abs(rate)) if rate != 0 else duration
    n = max(2, math.ceil(duration / period * COG_NODES_PER_PERIOD) + 1)
    if n > MAX_HOLD_NODES:
        raise ConfigError(f"dwell of {duration!r} s at {rate!r} rad/s needs {n} nodes to resolve the cogging "
                          f"(> {MAX_HOLD_NODES}); split it into shorter dwells")
    t = np.linspace(0.0, duration, n)
    hold = Trajectory(t, phi + rate * t, np.full(n, float(rate)), np.zeros(n), np.zeros(n))
    prof, pk = _hold_profile(plant, limits, hold, f"dwell at {rate:.6g} rad/s")
    parts.append(prof)
    peaks.append(pk)
    out = parts[0]
    for p in parts[1:]:
        out = out.then(p)
    out = _consistent(out,
                      meta={"kind": "dwell", "rate": f"{rate!r} rad/s", "duration": f"{duration!r} s",
                        "w0": f"{w0!r} rad/s", "ramp": f"{ramp!r} s", "limits": limits.as_meta()})
    return ProfileResult(out, "dwell", limits, _merge_peaks(*peaks), sum(r.solve_time for r in results),
                         sum(r.iterations for r in results), None, results)


def sine(plant: SymbolicPlant, amplitude: float, frequency: float, cycles: int = 5, limits: Limits | None = None, *,
         offset: float = 0.0, ramp: float | None = None, N: int | None = None, phi0: float = 0.0,
         warm: bool = True, method: str = "auto") -> ProfileResult:
    """``w = offset + amplitude sin(2 pi frequency t)`` for ``cycles`` whole periods, with ramps in and out.

    The table starts and ends holding ``offset`` [rad/s]; min-jerk ramps of
    ``ramp`` seconds (default one period, at least 0.1 s) bring rate,
    acceleration and jerk to the sinusoid's at phase 0 and back.  ``method`` as for :func:`min_jerk` (the
    ramps).
    """
    _check_method(method)
    limits = limits or Limits.from_plant(plant)
    if not (amplitude > 0 and frequency > 0):
        raise ConfigError(f"sine amplitude and frequency must be > 0, got {amplitude!r}, {frequency!r}")
    if int(cycles) != cycles or cycles < 1:
        raise ConfigError(f"sine cycles must be a positive integer, got {cycles!r}")
    what = f"sine {amplitude:.6g} rad/s at {frequency:.6g} Hz about {offset:.6g} rad/s"
    check_rate_holdable(plant, limits, offset, "sine offset rate")
    om = 2 * np.pi * frequency
    D = cycles / frequency
    n = int(cycles * SINE_NODES_PER_PERIOD) + 1

    def motion(t):
        # phi = phi_s + offset t + A/om (1 - cos(om t)); w, a, j its derivatives
        s, c = np.sin(om * t), np.cos(om * t)
        return (offset * t + amplitude / om * (1 - c), offset + amplitude * s, amplitude * om * c,
                -amplitude * om**2 * s)

    t = np.linspace(0.0, D, n)
    eps = jerk_tolerance(limits, D / (n - 1))
    if eps is not None:
        # nodes graded where the rate crosses zero: the friction flips faster than the base spacing
        ts = np.linspace(0.0, D, 8 * (n - 1) * SAMPLES + 1)  # ~ 15 us: the flip takes ~ w_eps / (A om)
        m = motion(ts)
        rho = flip_density(plant, phi0 + m[0], m[1], m[2], eps)
        if resolution(t, ts, rho) > 1.0:
            t = graded_times(ts, rho, (n - 1) / D)
    traj_rel = motion(t)
    # the prescribed part first: an infeasible request fails before any OCP is solved
    check_motion(plant, limits, Trajectory(t, phi0 + traj_rel[0], *traj_rel[1:]), what)
    if ramp is None:
        ramp = max(0.1, 1.0 / frequency)
    a_s = amplitude * om
    # the entry ramp's guess meets its end conditions (the sine's acceleration a_s at phase 0): the rate dips
    # below the offset and comes back, instead of sitting on it where the friction is stiffest
    entry_guess = lambda n: quintic_to(offset, offset, a_s, ramp, n=n, phi0=phi0)  # noqa: E731
    x0, _ = _start_state(plant, phi0, offset)
    r_in, res_in, _, _, p_in, pk_in = _min_jerk_ocp(plant, limits, x0, 0.0, (offset, a_s, 0.0), ramp, N, what + " (entry ramp)",
                                    warm, ("sine-entry", (offset, a_s, ramp), (amplitude, a_s, ramp)), entry_guess,
                                    method=method)
    phi_s = float(r_in.x[0, -1])
    traj = Trajectory(t, phi_s + traj_rel[0], *traj_rel[1:])
    body, pk_body = _hold_profile(plant, limits, traj, what)
    x_end, _ = _start_state(plant, float(traj.phi[-1]), offset, a_s, 0.0)
    # the exit ramp's guess likewise leaves the sine's end state (acceleration a_s) instead of sitting on the offset
    exit_guess = lambda n: quintic_from(offset, a_s, offset, ramp, n=n, phi0=float(traj.phi[-1]))  # noqa: E731
    r_out, res_out, _, _, p_out, pk_out = _min_jerk_ocp(plant, limits, x_end, 0.0, (offset, 0.0, 0.0), ramp, N,
                                      what + " (exit ramp)", warm, ("sine-exit", (offset, a_s, ramp), (amplitude, a_s, ramp)), exit_guess,
                                      method=method)
    out = p_in.then(body).then(p_out)
    out = _consistent(out,
                      meta={"kind": "sine", "amplitude": f"{amplitude!r} rad/s", "frequency": f"{frequency!r} Hz",
                        "cycles": str(int(cycles)), "offset": f"{offset!r} rad/s", "ramp": f"{ramp!r} s",
                        "sine_start": f"{r_in.T!r} s", "limits": limits.as_meta()})
    results = res_in + res_out
    return ProfileResult(out, "sine", limits, _merge_peaks(pk_in, pk_body, pk_out),
                         sum(r.solve_time for r in results), sum(r.iterations for r in results), None, results)
