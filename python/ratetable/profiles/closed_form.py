"""Closed-form optima: the S-curve, the quintic, the bang-bang voltage, when they meet every limit.

Why
---
The table is differentially flat in its angle (:mod:`ratetable.profiles.inverse`): any smooth
motion ``phi(t)`` is flown by the voltage its inverse dynamics gives, so the OCPs' only
constraints on the *motion* are the limits.  Two of the kinds then have a known optimum:

* **minimum time.** :func:`~ratetable.profiles.limits.time_lower_bound` is a lower bound on
  the duration of *any* motion within the limits (the acceleration and jerk limits, and the
  acceleration the current limit allows).  When the S-curve of
  :func:`~ratetable.profiles.generate.feasible_scurve` takes exactly that time and meets every
  limit along its motion, nothing is faster: it is the optimum (bang-bang in jerk).
* **minimum jerk.** ``int (dj/dt)^2 dt`` with the rate, acceleration and jerk given at both
  ends is least for the quintic rate polynomial through those six values (calculus of
  variations: ``w^(6) = 0``).  When that quintic meets every limit along its motion, it is the
  optimum of the limited problem too, whose feasible motions are a subset.  When only the
  acceleration limit stops the quintic (rest to rest), the optimum under that limit alone is known
  too (:func:`plateau_pieces`: quintic rises to ``a_max``, held, or touched at mid-time), and is
  used when it meets every other limit.
* **minimum time where the current and voltage limits bind** (no jerk limit below the amplifier's
  own, ~1e5 rad/s^3 for the default table).  The voltage enters the model through an increasing
  function in ``di/dt`` only, so by the minimum principle it sits at ``+-v_max`` except on arcs where
  the current is held at ``+-i_max``: :func:`bang_bang_pieces` flies that law on the model (RK4) and
  finds its one switch to ``-v_max`` by root finding.  Its motion is not a polynomial but the model's
  response to the voltage, as pieces (:class:`Flown`) with the same ``at(t)``.
* **minimum time under a jerk limit where the current binds** (:func:`jerk_limited_pieces`): the
  same structure with ``+-j_max`` in place of the voltage's steps.  Not derived here; checked against
  the OCP of the same requests (never faster, within half an interval).

Then no OCP is solved: the motion is evaluated in closed form on nodes that resolve what a
``v_ff`` linear between nodes must carry, and ``v_ff`` is the real model's inverse dynamics
there, as for a dwell or a sinusoid.  The OCP's own solution differs from these by its
discretisation (its minimum time is 4e-5-1.3e-4 longer than the S-curve's, measured, and 0.004-0.19
of an interval longer than the bang-bang's, whose voltage it can only ramp over an interval), and it
takes 0.3-2 s; this path takes milliseconds (the bang-bang about 0.1 s).  When the closed form breaks a
limit (a current-limited change under a jerk limit, a quintic above the current limit, ...), the caller
solves the OCP.

Nodes (:func:`motion_nodes`)
----------------------------
Per piece of the motion (between the S-curve's jerk corners), graded with the density
``max(rho_base, rho_cog, rho_flip)`` [nodes/s]: ``rho_base = NODES_PER_TAU / (L/R)`` (the OCP's
spacing is ``<= L/R``); ``rho_cog`` gives :data:`COG_NODES_PER_PERIOD` nodes per period of the highest
cogging harmonic at the local rate (the dwell's rule, with fewer nodes);
``rho_flip`` resolves the friction flip where the rate crosses zero
(:func:`~ratetable.profiles.refine.flip_density`, the sinusoid's rule).  At an interior jerk corner
the voltage steps (``L J dj / kt``: 0.23 V for the default table at 20000 deg/s^3), so the corner
gets two nodes :data:`CORNER_GAP` apart, the first with the jerk before it, the second with the
jerk after.  Every limit is checked at the nodes, and at the midpoints between them where a node
is near the current or voltage limit (:data:`NEAR_LIMIT`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ratetable.profiles.flip import LOW_SPEED_SCALES
from ratetable.profiles.inverse import inverse_current, inverse_dynamics, mapped
from ratetable.profiles.kinematics import _phases
from ratetable.profiles.limits import LIMIT_NAMES, Limits, current_limited_acceleration, violations
from ratetable.profiles.limits import peaks as limit_peaks
from ratetable.profiles.profile import Profile, integrate_rate
from ratetable.profiles.refine import flip_density, graded_times, jerk_tolerance
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["ClosedForm", "NODES_PER_TAU", "CORNER_GAP", "scurve_pieces", "quintic_pieces", "plateau_pieces",
           "bang_bang_pieces", "jerk_limited_pieces", "Flown", "motion_nodes", "pieces_at", "closed_form_profile"]

#: Base node density: nodes per electrical time constant L/R.
NODES_PER_TAU = 2.0
#: Gap [s] between the two nodes of an interior jerk corner (where the voltage steps).
CORNER_GAP = 1e-6
#: Samples per base node spacing at which the node density is evaluated: few away from zero rate, many
#: where the friction flips (``|w|`` within :data:`FLIP_ZONE` times the model's low-speed scales).
SAMPLES, SAMPLES_FLIP = 2, 16
#: Half-width of the zone around zero rate sampled densely, in the largest of the model's low-speed friction
#: scales (:data:`ratetable.profiles.flip.LOW_SPEED_SCALES`; beyond 50 of them the flip's density is 0 to
#: double precision for the tanh and Stribeck terms).
FLIP_ZONE = 50.0
#: Relative tolerance on the limits (as :data:`ratetable.profiles.generate.LIMIT_RTOL`).
LIMIT_RTOL = 1e-6
#: Largest miss of the linear ``v_ff`` between nodes against the model's voltage at the midpoint, in
#: ``v_max`` (0.4 mV for the default table), and the most rounds of halving that resolve it.
V_TOL = 1e-5
V_ROUNDS = 8
#: Nodes per period of the highest cogging harmonic.  Fewer than a dwell's 64: over a transition the
#: cogging torque (5 mN.m for the default table) is a ripple on the torque the motion needs, and 16 nodes
#: hold its feed-forward to ``(2 pi/16)^2/8`` = 2 % of its ~6 mV.
COG_NODES_PER_PERIOD = 16
#: Between nodes the limits are also checked at the midpoints of the intervals where a node's current or
#: voltage is within this fraction of its limit (elsewhere the smooth motion cannot reach it in half a node
#: spacing).
NEAR_LIMIT = 0.99


@dataclass(frozen=True)
class Piece:
    """A polynomial piece of a motion on ``[t0, t1]``: ``w(t0 + tau) = sum c_k tau^k`` (rate, rad/s)."""

    t0: float
    t1: float
    phi0: float
    c: tuple[float, ...]

    def at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``phi, w, a, j`` at times ``t`` (inside the piece)."""
        tau = np.asarray(t, float) - self.t0
        c = np.asarray(self.c, float)
        k = np.arange(c.size)
        w = np.polyval(c[::-1], tau)
        a = np.polyval((c[1:] * k[1:])[::-1], tau) if c.size > 1 else np.zeros_like(tau)
        j = np.polyval((c[2:] * k[2:] * (k[2:] - 1))[::-1], tau) if c.size > 2 else np.zeros_like(tau)
        phi = self.phi0 + tau * np.polyval((c / (k + 1))[::-1], tau)
        return phi, w, a, j

    def end(self) -> tuple[float, float]:
        """(angle, rate) at ``t1``."""
        phi, w, _a, _j = self.at(np.array([self.t1]))
        return float(phi[0]), float(w[0])


@dataclass(frozen=True)
class ClosedForm:
    """A closed-form motion on nodes, for the callers of the OCP path.

    ``t`` node times [s]; ``x`` (3, n) angle, rate and the real model's current [rad, rad/s, A];
    ``v`` node voltages [V]; ``a``, ``j`` node acceleration and jerk; ``T`` duration [s];
    ``status`` what it is (written into the profile's metadata).
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    T: float
    status: str


def scurve_pieces(w0: float, w1: float, a_max: float, j_max: float, phi0: float = 0.0) -> list[Piece]:
    """The S-curve ``w0 -> w1`` of :func:`ratetable.profiles.kinematics.scurve` as polynomial pieces (one per
    phase of constant jerk; phases of zero length left out)."""
    sign = 1.0 if w1 >= w0 else -1.0
    pieces = []
    ts, ph, w = 0.0, float(phi0), float(w0)
    for dur, jk, a_s in _phases(abs(w1 - w0), a_max, j_max):
        a_s, jk = sign * a_s, sign * jk
        if dur > 0:
            pieces.append(Piece(ts, ts + dur, ph, (w, a_s, jk / 2)))
        ph += w * dur + a_s * dur**2 / 2 + jk * dur**3 / 6
        w += a_s * dur + jk * dur**2 / 2
        ts += dur
    return pieces


def quintic_pieces(w0: float, a0: float, j0: float, w1: float, a1: float, j1: float, T: float,
                   phi0: float = 0.0) -> list[Piece]:
    """The quintic rate ``w(t)`` on ``[0, T]`` with ``w, a, j`` given at both ends (one piece)."""
    c0, c1, c2 = float(w0), float(a0), float(j0) / 2
    # the three end conditions on c3, c4, c5
    M = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
    r = np.array([w1 - (c0 + c1 * T + c2 * T**2), a1 - (c1 + 2 * c2 * T), j1 - 2 * c2])
    c3, c4, c5 = np.linalg.solve(M, r)
    return [Piece(0.0, float(T), float(phi0), (c0, c1, c2, float(c3), float(c4), float(c5)))]


def plateau_pieces(w0: float, w1: float, T: float, a_max: float, phi0: float = 0.0) -> list[Piece] | None:
    """The least ``int (dj/dt)^2 dt`` rest-to-rest change ``w0 -> w1`` in ``T`` under ``|a| <= a_max`` alone,
    when that limit binds (the quintic's peak ``1.875 |dw| / T`` is above it); None when it does not bind
    or no motion fits (``|dw| >= a_max T``).

    The problem in ``a(t)`` is convex (``int (a'')^2`` with ``a = a' = 0`` at both ends, ``int a = dw``,
    ``a <= A``), so its KKT point is the unique optimum: off the limit ``a'''' = lambda`` (a quartic), on it
    ``a = A``, and ``a, a', a''`` continuous where they meet (the obstacle problem of a beam; ``a'''`` may
    jump there, by a non-negative point multiplier).  With ``r = |dw| / (A T)``:

    * ``r >= 0.6``: a quartic rise over ``tau = 1.25 (T - |dw|/A)`` to ``A`` with ``a' = a'' = 0`` there
      (``a = A (6 y^2 - 8 y^3 + 3 y^4)``, ``y = t/tau``, covering ``0.6 A tau``), ``A`` held, its mirror image;
    * ``8/15 < r < 0.6``: two quartic halves that touch ``A`` at ``T/2`` (``a = A``, ``a' = 0``), ``dw/2`` each;

    each quartic rise is the quintic rate through its six end values (:func:`quintic_pieces`).
    """
    dw = w1 - w0
    s = 1.0 if dw >= 0 else -1.0
    A = float(a_max)
    if not (math.isfinite(A) and A > 0 and T > 0):
        return None
    r = abs(dw) / (A * T)
    if not (8.0 / 15.0 < r < 1.0):
        return None
    tau = min(0.5 * T, 1.25 * (T - abs(dw) / A))
    w_a = w0 + s * (0.6 * A * tau if tau < 0.5 * T else 0.5 * abs(dw))
    rise = quintic_pieces(w0, 0.0, 0.0, w_a, s * A, 0.0, tau, phi0)[0]
    phi_a, _ = rise.end()
    pieces = [rise]
    w_b, phi_b = w_a, phi_a
    hold = T - 2 * tau
    if hold > 0:
        pieces.append(Piece(tau, tau + hold, phi_a, (w_a, s * A)))
        phi_b, w_b = pieces[-1].end()
    fall = quintic_pieces(w_b, s * A, 0.0, w1, 0.0, 0.0, tau, phi_b)[0]
    pieces.append(Piece(T - tau, T, fall.phi0, fall.c))
    return pieces


def pieces_at(pieces: list, t) -> list[np.ndarray]:
    """``[phi, w, a, j]`` of a motion made of ``pieces`` at times ``t`` (a time on a join: the later piece)."""
    t = np.asarray(t, float)
    out = [np.empty(t.shape) for _ in range(4)]
    for pc in pieces:
        sel = (t >= pc.t0) & (t <= pc.t1)
        for q, v in enumerate(pc.at(t[sel])):
            out[q][sel] = v
    return out


def motion_nodes(plant: SymbolicPlant, limits: Limits, pieces: list[Piece]) -> list[np.ndarray]:
    """Node times per piece (ends included) that resolve the base spacing, the cogging and the flip (module)."""
    tau_e = plant.param("L") / plant.param("R")
    rho_base = NODES_PER_TAU / tau_e
    n_cog = plant.param("N_cog") if "N_cog" in plant.p_names else 0.0
    eps = jerk_tolerance(limits, 1.0 / rho_base)
    scales = [plant.param(n) for n in LOW_SPEED_SCALES if n in plant.p_names]
    zone = FLIP_ZONE * max(scales) if scales else math.inf
    out = []
    for pc in pieces:
        m = max(2, math.ceil((pc.t1 - pc.t0) * rho_base * SAMPLES) + 1)
        ts = np.linspace(pc.t0, pc.t1, m)
        if eps is not None:
            # densely where the rate is near zero (intervals of the coarse samples with an end in the zone)
            wc = pc.at(ts)[1]
            near = np.abs(wc) <= zone
            iv = np.flatnonzero(near[:-1] | near[1:] | (np.sign(wc[:-1]) != np.sign(wc[1:])))
            if iv.size:
                k = SAMPLES_FLIP // SAMPLES
                fine = (ts[iv, None] + (ts[iv + 1] - ts[iv])[:, None] * (np.arange(1, k) / k)[None, :]).ravel()
                ts = np.union1d(ts, fine)
        phi, w, a, _j = pc.at(ts)
        rho = COG_NODES_PER_PERIOD * 3 * n_cog * np.abs(w) / (2 * np.pi)
        if eps is not None:
            rho = np.maximum(rho, flip_density(plant, phi, w, a, eps))
        out.append(graded_times(ts, rho, rho_base))
    return out


def _voltage_resolved(plant: SymbolicPlant, limits: Limits, pieces: list,
                      grids: list[np.ndarray]) -> list[np.ndarray] | None:
    """``grids`` with midpoints added (in rounds, per piece) wherever the linear ``v_ff`` between two nodes
    misses the model's inverse voltage at the midpoint by more than :data:`V_TOL` ``v_max``; None when a
    limit is broken at the nodes already (the motion is refused then anyway: a failing quintic's voltage,
    beyond the amplifier over much of the motion, took 8 rounds of halving and 1-2 s, measured).

    Near the current limit the amplifier's fold-back (``R_lim`` times the current's excess over its smooth
    limit) bends the voltage a motion needs: on the jerk-limited rise to the current limit, 0.5 ms nodes
    left the FMU's rate 1e-5 of the change off the profile's (measured).
    """
    tol = V_TOL * limits.v_max
    grids = [np.asarray(g, float) for g in grids]
    # every piece's nodes in one evaluation (the calls' overhead, not the columns, is most of the cost)
    vals = [pc.at(g) for pc, g in zip(pieces, grids)]
    phi, w, a, j = (np.concatenate([v[q] for v in vals]) for q in range(4))
    if not np.all(np.abs(inverse_current(plant, phi, w, a)) <= limits.i_max * (1 + LIMIT_RTOL)):
        return None  # the current first: one call, where the voltage's Newton iterations take 40
    inv = inverse_dynamics(plant, phi, w, a, j)
    if not np.all(inv.ok) or violations(limit_peaks(inv.i, inv.v, a, j, w), limits, LIMIT_RTOL):
        return None  # broken at the nodes already: no refinement can mend it
    v_nodes = np.split(inv.v, np.cumsum([g.size for g in grids])[:-1])
    active = [np.arange(g.size - 1) for g in grids]
    for _ in range(V_ROUNDS):
        mids = [0.5 * (g[k] + g[k + 1]) for g, k in zip(grids, active)]
        if not sum(m.size for m in mids):
            break
        vals = [pc.at(m) for pc, m in zip(pieces, mids)]
        v_m = inverse_dynamics(plant, *(np.concatenate([v[q] for v in vals]) for q in range(4))).v
        done = 0
        changed = False
        for n, (g, k, m) in enumerate(zip(grids, active, mids)):
            vm = v_m[done:done + m.size]
            done += m.size
            lerp = 0.5 * (v_nodes[n][k] + v_nodes[n][k + 1])
            bad = ~(np.abs(vm - lerp) <= tol)  # NaN (beyond the amplifier) counts as bad: refined, then refused
            if not bad.any():
                active[n] = np.arange(0)
                continue
            changed = True
            t_new = np.concatenate([g, m[bad]])
            order = np.argsort(t_new, kind="stable")
            grids[n] = t_new[order]
            v_nodes[n] = np.concatenate([v_nodes[n], vm[bad]])[order]
            # the two halves of each refined interval are checked next round
            pos = np.searchsorted(grids[n], m[bad])
            active[n] = np.unique(np.concatenate([pos - 1, pos]))
        if not changed:
            break
    return grids


def closed_form_profile(plant: SymbolicPlant, limits: Limits, pieces: list[Piece], status: str):
    """The profile of a closed-form motion and its peaks, or None when it breaks a limit.

    Returns ``(ClosedForm, Profile, peaks)``: the nodes with the real model's current and voltage,
    the profile (``phi_ref`` the integral of its ``w_ref``), the largest ``|value|`` per limit
    family over the nodes and the midpoints next to a node near the current or voltage limit.
    """
    grids = _voltage_resolved(plant, limits, pieces, motion_nodes(plant, limits, pieces))
    if grids is None:
        return None
    # at each interior corner two nodes a gap apart: the first with this piece's jerk, the second with the
    # next one's.  Kinematic pieces: the second is the corner itself.  Flown pieces (the bang-bang voltage,
    # steps of 2 v_max): the pair is centred on the corner, so the linear v_ff between them keeps the step's
    # voltage integral (the current it drives; off by v_max gap / L = 0.02 A otherwise)
    gaps = [min(CORNER_GAP, 0.25 * (a[-1] - a[-2]), 0.25 * (b[1] - b[0])) for a, b in zip(grids[:-1], grids[1:])]
    centred = any(isinstance(pc, Flown) for pc in pieces)
    ts, ph, ws, as_, js = [], [], [], [], []
    for k, (pc, tn) in enumerate(zip(pieces, grids)):
        t_here = tn.copy()
        if k > 0 and centred:
            t_here[0] += 0.5 * gaps[k - 1]
        if k < len(pieces) - 1:
            t_here[-1] -= (0.5 if centred else 1.0) * gaps[k]
        vals = pc.at(t_here)
        for lst, v in zip((ts, ph, ws, as_, js), (t_here, *vals)):
            lst.append(v)
    t, phi, w, a, j = (np.concatenate(z) for z in (ts, ph, ws, as_, js))
    inv = inverse_dynamics(plant, phi, w, a, j)
    if not np.all(inv.ok):
        return None
    peaks = limit_peaks(inv.i, inv.v, a, j, w)
    # the midpoints of the intervals next to a node near the current or voltage limit
    close = (np.abs(inv.i) > NEAR_LIMIT * limits.i_max) | (np.abs(inv.v) > NEAR_LIMIT * limits.v_max)
    if close.any():
        tm = 0.5 * (t[1:] + t[:-1])[close[1:] | close[:-1]]
        mp = pieces_at(pieces, tm)
        inv_m = inverse_dynamics(plant, *mp)
        if not np.all(inv_m.ok):
            return None
        pk_m = limit_peaks(inv_m.i, inv_m.v, mp[2], mp[3], mp[1])
        peaks = {n: max(peaks[n], pk_m[n]) for n in LIMIT_NAMES}
    if violations(peaks, limits, LIMIT_RTOL):
        return None
    cf = ClosedForm(t, np.vstack([phi, w, inv.i]), inv.v, a, j, float(t[-1] - t[0]), status)
    prof = Profile(t, integrate_rate(t, w, a, phi[0]), w, a, inv.v)
    return cf, prof, peaks



# --- minimum time where the current or the voltage binds: the bang-bang voltage --------------------------

#: Under a jerk limit the held current goes round the friction's flip by a descent at the jerk limit that
#: meets the current-limited acceleration where it falls at ``(1 - ROUND_MARGIN) j_max`` (the held arc after
#: it then keeps the jerk inside the limit by that much; the descent is above the limit by ~1e-10 A for it).
ROUND_MARGIN = 1e-4

#: Integration steps of the bang-bang motion (classical RK4), in electrical time constants ``tau_e = L/R``
#: and over the model's stiffness ``lambda`` at the current limit.  Where the voltage steps (the start,
#: the stop) the current's fast transient needs ``h = min(tau_e/128, 0.05/lambda)`` (RK4's error at
#: ``h lambda = 0.05`` ~1e-9 of a step's change); after the current arc the voltage joins continuously and
#: ``min(tau_e/8, 1/lambda)`` follows the slow motion (the stiff mode is not excited; RK4 damps it at
#: ``h lambda = 1``; the durations equal those of ``tau_e/32, 0.3/lambda`` to 5e-15); on the current arc
#: (angle and rate only, not stiff)
#: ``tau_e/8`` and 32 steps per period of the highest cogging harmonic; within :data:`HELD_FLIP_ZONE` of the
#: largest low-speed friction scale of zero rate, steps that change the rate by a quarter of the smallest.
FINE = (1.0 / 128, 0.05)
SMOOTH = (1.0 / 8, 1.0)
HELD_PER_TAU, HELD_PER_COG = 1.0 / 8, 32
HELD_FLIP_ZONE = 10.0
#: Steps per compiled call (``mapaccum``, expanded to one SX function and compiled) of the integrations.
CHUNK = 64
#: Most arcs of the accelerating part (voltage at its limit, current held, voltage at its limit, ...).
MAX_ARCS = 6
#: The profile metadata's ``method`` of an S-curve minimum-time profile.
SCURVE = "closed form: the S-curve reaches the lower bound"
#: The profile metadata's ``method`` of a bang-bang minimum-time profile.
BANG_BANG = "closed form: the bang-bang voltage, the current held at its limit (minimum principle)"
#: The profile metadata's ``method`` of a jerk-limited minimum-time profile where the current binds.
JERK_LIMITED = ("closed form: the jerk limit up to the current limit, the current held, the jerk limit down "
                "(checked against the OCP)")
#: Tolerance [s] of the switching time and of the events inside a step.
EVENT_XTOL = 1e-14


def _rk4(f, x, h):
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@functools.lru_cache(maxsize=8)
def _steps(f_v: ca.Function, accel: ca.Function, jerk: ca.Function, n_p: int):
    """One RK4 step at a constant voltage and one with the current held, as SX functions.

    ``volt(x, h, v, p) -> (x_next, a_next, j_next)``; ``held(z, h, i, v, p) -> (z_next, a_next, j_next,
    s_next)`` for ``z = (phi, w)`` at the current ``i``, with ``s`` the ``di/dt`` the voltage ``v`` would
    give there (where it changes sign, ``v`` no longer holds the current).
    """
    x, z = ca.SX.sym("x", 3), ca.SX.sym("z", 2)
    h, v, i = ca.SX.sym("h"), ca.SX.sym("v"), ca.SX.sym("i")
    p = ca.SX.sym("p", n_p)
    xn = _rk4(lambda y: f_v(y, v, p), x, h)
    volt = ca.Function("bb_volt", [x, h, v, p], [xn, accel(xn, p), jerk(xn, v, p)])
    zi = lambda y: ca.vertcat(y, i)  # noqa: E731
    zn = _rk4(lambda y: ca.vertcat(y[1], accel(zi(y), p)), z, h)
    a_z = accel(zi(z), p)
    j_z = ca.Function("j_held", [z, i, p], [ca.mtimes(ca.jacobian(a_z, z), ca.vertcat(z[1], a_z))])
    a_n, j_n = accel(zi(zn), p), j_z(zn, i, p)
    held = ca.Function("bb_held", [z, h, i, v, p], [zn, a_n, j_n, f_v(zi(zn), v, p)[2]])
    return volt, held


def _compiled(fn: ca.Function):
    from ratetable.profiles.ocp_cache import fast

    return fast(fn)


@functools.lru_cache(maxsize=32)
def _chunk_sx(fn: ca.Function) -> ca.Function:
    return fn.mapaccum(fn.name() + "_chunk", CHUNK).expand()


def _chunk(fn: ca.Function) -> ca.Function:
    """``CHUNK`` steps of ``fn`` in one call, compiled when it can be (:func:`ocp_cache.fast`)."""
    return _compiled(_chunk_sx(fn))


@dataclass(frozen=True)
class Flown:
    """A piece of a motion flown by a voltage law on ``[t0, t1]``: the model's RK4 states on a grid.

    ``tg`` grid times, ``xg`` the states there (``phi, w, i``), ``h`` the step; ``v`` the constant
    voltage [V], or None where the current is held at ``i_held`` [A] (the voltage is what holds it).
    ``at(t)`` gives ``phi, w, a, j`` like :class:`Piece`, by one step from the grid point before ``t``.
    """

    t0: float
    t1: float
    tg: np.ndarray = field(repr=False)
    xg: np.ndarray = field(repr=False)
    plant: SymbolicPlant = field(repr=False)
    v: float | None
    i_held: float | None = None
    v_limit: float = 0.0

    def _eval(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        k = np.clip(np.searchsorted(self.tg, t, side="right") - 1, 0, self.tg.size - 1)
        dt = (t - self.tg[k])[None, :]
        volt, held = _steps(self.plant.f_v, self.plant.accel, self.plant.jerk, self.plant.p.size)
        n = t.size
        if self.v is None:
            zn, a, j, _s = mapped(held, n)(self.xg[:2, k], dt, self.i_held, self.v_limit, self.plant.p)
            x = np.vstack([np.asarray(zn), np.full(n, self.i_held)])
        else:
            xn, a, j = mapped(volt, n)(self.xg[:, k], dt, self.v, self.plant.p)
            x = np.asarray(xn)
        return x, np.asarray(a).ravel(), np.asarray(j).ravel()

    def state(self, t) -> np.ndarray:
        return self._eval(t)[0]

    def at(self, t):
        x, a, j = self._eval(t)
        return x[0], x[1], a, j


def _fly(plant: SymbolicPlant, x, t, step, v, held_i, v_lim, watch, t_stop):
    """Integrate from ``(t, x)`` until ``watch(x, a, j, s)`` (vectorised over a chunk) turns positive.

    ``step(x)`` is the step [s] of the chunk that starts at ``x``.  Returns ``(tg, xg, k)``: the grid
    (the start included) up to the first point where ``watch`` is positive (``k``, its index in the
    grid), or ``k = None`` when ``t_stop`` came first.
    """
    volt, held = _steps(plant.f_v, plant.accel, plant.jerk, plant.p.size)
    tgs, xgs = [np.array([t])], [np.asarray(x, float)[:, None]]
    x = np.asarray(x, float)
    n = 1
    fn = _chunk(volt if held_i is None else held)
    while t < t_stop:
        h = step(x)
        if held_i is None:
            xs, a, j = fn(x, h, v, plant.p)
            xs, s_ = np.asarray(xs), None
        else:
            zs, a, j, s_ = fn(x[:2], h, held_i, v_lim, plant.p)
            xs = np.vstack([np.asarray(zs), np.full(CHUNK, held_i)])
            s_ = np.asarray(s_).ravel()
        a, j = np.asarray(a).ravel(), np.asarray(j).ravel()
        tgs.append(t + h * (1 + np.arange(CHUNK)))
        xgs.append(xs)
        hit = np.flatnonzero(watch(xs, a, j, s_))
        if hit.size:
            return np.concatenate(tgs), np.hstack(xgs), n + int(hit[0])
        n += CHUNK
        t, x = float(tgs[-1][-1]), xs[:, -1]
    return np.concatenate(tgs), np.hstack(xgs), None


def _root_in_step(g, h, dg=None) -> float:
    """The root of ``g(dt)`` on ``[0, h]`` (``g(0) <= 0 < g(h)``): Newton's method when ``dg(dt) -> (g, g')``
    is given (kept inside the bracket), else :func:`_bracketed_root`.  0 when ``g(0) > 0`` already: the event
    held where the step began (the arc's first point, which the chunks' watch does not see; e.g. a
    jerk-limited rise that reaches the current limit where the voltage cannot hold it)."""
    if g(0.0) > 0:
        return 0.0
    if dg is not None:
        lo, hi, dt = 0.0, h, 0.5 * h
        for _ in range(12):
            gv, d = dg(dt)
            if gv > 0:
                hi = dt
            else:
                lo = dt
            new = dt - gv / d if d > 0 else 0.5 * (lo + hi)
            if not lo <= new <= hi:
                new = 0.5 * (lo + hi)
            if abs(new - dt) <= EVENT_XTOL:
                return float(new)
            dt = new
    if not g(h) > 0:
        return h  # the chunk's step saw the event, the single step not: they differ by rounding only
    return _bracketed_root(g, 0.0, h)


def _bracketed_root(g, lo: float, hi: float) -> float:
    """The root of ``g`` in ``[lo, hi]``, ``g(lo) <= 0 < g(hi)``, to :data:`EVENT_XTOL` (or 4 eps relative):
    the Illinois variant of regula falsi, bisecting when two steps did not halve the bracket (a ``-inf`` end
    bisects too).  ValueError when ``g`` does not change sign.  Here rather than scipy's ``brentq``: the
    first import of ``scipy.optimize`` takes 1.0 s in a process (measured), paid by its first request."""
    g_lo, g_hi = g(lo), g(hi)
    if not g_lo <= 0 < g_hi:
        raise ValueError(f"no sign change of the event function on [{lo!r}, {hi!r}]: {g_lo!r}, {g_hi!r}")
    side, widths = 0, [hi - lo] * 2
    for _ in range(200):
        if hi - lo <= EVENT_XTOL + 4 * np.finfo(float).eps * abs(hi):
            break
        q = lo - g_lo * (hi - lo) / (g_hi - g_lo) if math.isfinite(g_lo) and math.isfinite(g_hi) else math.nan
        if not lo < q < hi or hi - lo > 0.5 * widths[-2]:
            q = 0.5 * (lo + hi)
        widths.append(hi - lo)
        gq = g(q)
        if gq == 0:
            return float(q)
        if gq > 0:
            hi, g_hi = q, gq
            if side > 0:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = q, gq
            if side < 0:
                g_hi *= 0.5
            side = -1
    return float(0.5 * (lo + hi))


def _switch(g, t_hi: float, g_hi: float, slope: float) -> float:
    """The root of the increasing ``g`` on ``(0, t_hi]`` (``g(t_hi) = g_hi > 0``): secant steps from the
    estimate ``t_hi - g_hi / slope``, kept inside the bracket (bisection when a step leaves it), to
    :data:`EVENT_XTOL`; ValueError when they do not converge."""
    lo, hi = 0.0, t_hi
    q_prev, g_prev = t_hi, g_hi
    q = min(max(t_hi - g_hi / slope, 0.5 * t_hi), t_hi)
    for _ in range(40):
        gq = g(q)
        if gq == 0:
            return q
        if gq > 0:
            hi = q
        else:
            lo = q
        new = q - gq * (q - q_prev) / (gq - g_prev) if gq != g_prev else 0.5 * (lo + hi)
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        if abs(new - q) <= EVENT_XTOL:
            return float(new)
        q_prev, g_prev, q = q, gq, new
    raise ValueError("the switching time did not converge")


class _Flight:
    """The integration settings of one minimum-time request ``x0 -> w1`` and the arcs both constructions share.

    ``s`` the direction, ``V = s v_max``, ``I = s i_max``; the steps (module constants); ``one_volt`` and
    ``one_held`` single steps (for the events inside a step).
    """

    def __init__(self, plant: SymbolicPlant, limits: Limits, x0, w1: float):
        self.plant, self.limits = plant, limits
        self.x0 = np.asarray(x0, float)
        self.w0, self.w1 = float(self.x0[1]), float(w1)
        self.s = s = 1.0 if w1 > self.w0 else -1.0
        self.V, self.I = s * limits.v_max, s * limits.i_max
        self.volt, self.held = _steps(plant.f_v, plant.accel, plant.jerk, plant.p.size)
        self.tau_e = tau_e = plant.param("L") / plant.param("R")
        stiff = float(np.max(plant.stiffness(np.array([[self.x0[0]], [self.w0], [self.I]]), self.V)))
        self.h_fine = min(FINE[0] * tau_e, FINE[1] / stiff)
        self.h_smooth = min(SMOOTH[0] * tau_e, SMOOTH[1] / stiff)
        self.n_cog = plant.param("N_cog") if "N_cog" in plant.p_names else 0.0
        self.scales = [plant.param(n) for n in LOW_SPEED_SCALES if n in plant.p_names]
        self.zone = HELD_FLIP_ZONE * max(self.scales) if self.scales else 0.0
        self.a_best, self.a_up, _w = current_limited_acceleration(plant, limits, self.w0, w1)
        #: the jerk limit the arcs keep round the friction's flip (set by :func:`jerk_limited_pieces`)
        self.j_lim: float | None = None
        # far beyond any reach of w1 (a_up: the slowest rate's best acceleration)
        self.t_stop = 4.0 * abs(w1 - self.w0) / self.a_up + 100 * tau_e if self.a_up > 0 else 0.0

    def _round_the_flip(self, t_p: float, x_p, rise: Piece | None = None):
        """Under the jerk limit ``j_lim``, round the friction's flip at zero rate with the current held: from
        ``(t_p, x_p)`` (the arc's state where its rate entered the flip's zone) the held current on to ``t_a``,
        then ``j = -s j_lim`` until the rate reaches ``w_m``, where the current-limited acceleration ``A(w)``
        (``s accel(phi, w, I)``) falls at ``(1 - ROUND_MARGIN) j_lim`` per second on the foot of its drop past
        zero, with ``a = A(w_m)`` there: the largest acceleration under ``A`` whose jerk stays within the limit
        (``A`` drops at the flip faster than ``j_lim``; before and after it changes slower).  ``t_a`` is the
        root of that condition.

        ``rise``: the jerk-limited rise (a :class:`Piece` ending at ``t_p``) when it reached the current limit
        inside the zone.  Where the descent must start before ``t_p`` (it lands above ``A(w_m)`` from there,
        or the rate has passed zero already), ``t_a`` is on the rise, which it cuts.

        Returns ``(pieces, t_m, x_m, cut)`` to go on holding the current from ``(t_m, x_m)``: ``pieces`` follow
        the arc that ended at ``t_p``, or with ``cut`` they replace ``rise`` (the first is the rise up to
        ``t_a``); None when it cannot be built.  Not derived: checked against the OCP
        (tests/profiles/test_closed_form.py)."""
        plant, s, I, J = self.plant, self.s, self.I, self.j_lim

        def a_cur(w):
            return s * np.asarray(mapped(plant.accel, w.size)(np.vstack([np.full(w.size, x_p[0]), w,
                                                                          np.full(w.size, I)]), plant.p)).ravel()

        wz = s * np.linspace(-self.zone, self.zone, 4001)
        A = a_cur(wz)
        # along the held arc u = s w grows at A, so A changes at A_u A per second: the descent (slope -J) must
        # meet A where that slope is -J on the convex foot of the drop (the last such rate before A's least),
        # so that below it A falls no faster than J and the held current can follow again
        k_min = int(np.argmin(np.where(s * wz > 0, A, np.inf)))
        k_top = int(np.argmax(A[:k_min + 1]))
        rate = np.gradient(A, s * wz) * A
        steep = np.flatnonzero(rate[k_top:k_min + 1] <= -J)
        if not steep.size:
            return [], t_p, np.asarray(x_p, float), False  # the flip is within the jerk limit: hold on through it
        # the crossing of -J (1 - ROUND_MARGIN) between that grid rate and the next, on a finer grid
        k = k_top + int(steep[-1])
        uf = np.linspace(s * wz[max(k - 1, 0)], s * wz[min(k + 2, wz.size - 1)], 2001)
        Af = a_cur(s * uf)
        rf = np.gradient(Af, uf) * Af + J * (1 - ROUND_MARGIN)
        cross = np.flatnonzero((rf[:-1] <= 0) & (rf[1:] > 0))
        if not cross.size:
            return None
        q = int(cross[-1])
        w_m = float(s * (uf[q] - rf[q] * (uf[q + 1] - uf[q]) / (rf[q + 1] - rf[q])))
        if s * x_p[1] >= s * w_m:
            return [], t_p, np.asarray(x_p, float), False  # past the drop already: hold on

        def descent(state):
            phi_a, w_a, a_a, _j = (float(np.asarray(z).ravel()[0]) for z in state)
            disc = a_a * a_a - 2.0 * J * s * (w_m - w_a)
            if disc < 0:
                return None  # the acceleration would reach zero before the rate reaches w_m
            return phi_a, w_a, a_a, (s * a_a - math.sqrt(disc)) / J

        def landing(state):
            # how far the descent from ``state`` lands above the current-limited acceleration at w_m
            d = descent(state)
            if d is None:
                return -math.inf
            phi_a, w_a, a_a, tau = d
            a_m = a_a - s * J * tau
            phi_m = phi_a + tau * (w_a + tau * (a_a / 2 - s * J * tau / 6))
            return s * (a_m - float(plant.accel(np.array([phi_m, w_m, I]), plant.p)))

        def down_from(t_a, state):
            phi_a, w_a, a_a, tau = descent(state)
            down = Piece(t_a, t_a + tau, phi_a, (w_a, a_a, -s * J / 2))
            return down, t_a + tau, np.array([down.end()[0], w_m, I])

        here = landing((x_p[0], x_p[1], float(plant.accel(np.array([x_p[0], x_p[1], I]), plant.p)), 0.0))
        if s * x_p[1] < 0 and here < 0:
            # the held current on towards zero rate (fine steps: the flip's zone), where the descent starts
            tg, xg, k = _fly(plant, x_p, t_p, self.held_step, None, I, self.V,
                             lambda xs, a, j, sv: s * xs[1] >= 0, self.t_stop)
            if k is None:
                return None
            held = Flown(t_p, float(tg[k]), tg[:k + 1], xg[:, :k + 1], plant, None, I, self.V)
            g = lambda t_a: landing(held.at(np.array([t_a])))  # noqa: E731
            if not g(float(tg[k])) > 0:
                return None
            t_a = _bracketed_root(g, t_p, float(tg[k]))
            m = int(np.searchsorted(tg[:k + 1], t_a, side="right"))
            bridge = Flown(t_p, t_a, tg[:m], xg[:, :m], plant, None, I, self.V)
            down, t_m, x_m = down_from(t_a, held.at(np.array([t_a])))
            return [bridge, down], t_m, x_m, False
        if rise is None or not here > 0:
            return None
        # the descent starts on the rise, before it reaches the current limit
        g = lambda t_a: landing(rise.at(np.array([t_a])))  # noqa: E731
        if not g(rise.t0) < 0:
            return None
        t_a = _bracketed_root(g, rise.t0, t_p)
        down, t_m, x_m = down_from(t_a, rise.at(np.array([t_a])))
        return [Piece(rise.t0, t_a, rise.phi0, rise.c), down], t_m, x_m, True

    def held_step(self, x) -> float:
        h = HELD_PER_TAU * self.tau_e
        if self.n_cog > 0:
            h = min(h, 2 * np.pi / (3 * self.n_cog * max(abs(self.w0), abs(self.w1))) / HELD_PER_COG)
        # near zero rate (where this chunk's rates, at most a_best h CHUNK on, reach the flip's zone) a step
        # that changes the rate by a quarter of the smallest low-speed scale
        w_a, w_b = x[1], x[1] + self.s * self.a_best * h * CHUNK
        if self.scales and min(w_a, w_b) <= self.zone and max(w_a, w_b) >= -self.zone:
            h = min(h, 0.25 * min(self.scales) / self.a_best)
        return h

    def one_volt(self, x, dt, v):
        xn, a, j = self.volt(x, dt, v, self.plant.p)
        return np.asarray(xn).ravel(), float(a), float(j)

    def one_held(self, z, dt):
        zn, a, j, sv = self.held(z[:2], dt, self.I, self.V, self.plant.p)
        return np.r_[np.asarray(zn).ravel(), self.I], float(a), float(j), float(sv)

    def arcs(self, t: float, x, on_arc: bool, first_fine: bool) -> list[Flown] | None:
        """From ``(t, x)``: ``v = V`` until the current reaches ``I``, the current held until ``V`` no longer
        holds it, ``v = V`` again, ...  until the rate passes ``w1``; None when it does not within ``t_stop``."""
        plant, s, V, I, w1 = self.plant, self.s, self.V, self.I, self.w1
        pieces: list[Flown] = []
        x = np.asarray(x, float).copy()
        reached = lambda xs: s * (xs[1] - w1) > 0  # noqa: E731
        for _ in range(MAX_ARCS):
            # under a jerk limit the held current cannot follow the friction's flip at zero rate (a jerk of
            # ~1600 rad/s^3 for the default table): the arc stops short of the flip's zone to go round it
            flip_ahead = on_arc and self.j_lim is not None and self.scales and s * x[1] < -self.zone
            if on_arc:
                watch = lambda xs, a, j, sv: (reached(xs) | (s * sv < 0)  # noqa: E731
                                              | (flip_ahead & (s * xs[1] >= -self.zone)))
                tg, xg, k = _fly(plant, x, t, self.held_step, None, I, V, watch, self.t_stop)
                if k is not None and flip_ahead and s * xg[1, k] >= -self.zone and not reached(xg[:, k:k + 1])[0] \
                        and not s * float(self.one_held(xg[:, k], 0.0)[3]) < 0:
                    pieces.append(Flown(t, float(tg[k]), tg[:k + 1], xg[:, :k + 1], plant, None, I, V))
                    went = self._round_the_flip(float(tg[k]), xg[:, k])
                    if went is None:
                        return None
                    pieces += went[0]  # (no rise given: never a cut)
                    t, x = went[1], went[2]
                    continue
            else:
                # an arc that starts with a step of the voltage needs the fine step; one that joins the
                # current arc smoothly the coarser
                h_v = self.h_fine if (first_fine and not pieces) else self.h_smooth
                watch = lambda xs, a, j, sv: reached(xs) | (s * xs[2] > self.limits.i_max)  # noqa: E731
                tg, xg, k = _fly(plant, x, t, lambda _x: h_v, V, None, 0.0, watch, self.t_stop)
            if k is None:
                return None
            if reached(xg[:, k:k + 1])[0]:
                pieces.append(Flown(t, float(tg[k]), tg[:k + 1], xg[:, :k + 1], plant, None if on_arc else V,
                                    I if on_arc else None, V))
                return pieces
            # the event inside step k-1 -> k
            xk, h = xg[:, k - 1], float(tg[k] - tg[k - 1])
            if on_arc:
                dt = _root_in_step(lambda d: -s * self.one_held(xk, d)[3], h)
                x_new = self.one_held(xk, dt)[0]
            else:
                dt = _root_in_step(lambda d: s * self.one_volt(xk, d, V)[0][2] - self.limits.i_max, h)
                x_new = self.one_volt(xk, dt, V)[0]
                x_new[2] = I
            t_new = float(tg[k - 1] + dt)
            if t_new > t:  # an arc whose event held at its start is left out
                pieces.append(Flown(t, t_new, tg[:k], xg[:, :k], plant, None if on_arc else V,
                                    I if on_arc else None, V))
            t, x, on_arc = t_new, x_new, not on_arc
        return None

    @staticmethod
    def cut(pieces: list, ts: float) -> list:
        """``pieces`` up to the switch at ``ts``."""
        kept = [q for q in pieces if q.t0 < ts]
        q = kept[-1]
        if isinstance(q, Flown):
            n = int(np.searchsorted(q.tg, ts, side="right"))
            kept[-1] = Flown(q.t0, ts, q.tg[:n], q.xg[:, :n], q.plant, q.v, q.i_held, q.v_limit)
        else:
            kept[-1] = Piece(q.t0, ts, q.phi0, q.c)
        return kept

    @staticmethod
    def state_at(pieces: list, ts: float):
        """``phi, w, a, j`` at ``ts`` on the piece that holds it."""
        pc = next((q for q in pieces if q.t0 <= ts <= q.t1), pieces[-1])
        return [float(np.asarray(z).ravel()[0]) for z in pc.at(np.array([ts]))]


def bang_bang_pieces(plant: SymbolicPlant, limits: Limits, x0, w1: float) -> list[Flown] | None:
    """The minimum-time change from the steady state ``x0 = (phi0, w0, i0)`` to ``w1`` with ``a = 0``, under
    the voltage and current limits alone, as pieces flown by the model; None when it cannot be built.

    The voltage enters the model through the amplifier's increasing ``v_sat(v)`` in ``di/dt`` only, so by the
    minimum principle it sits at a limit (``v = +-v_max``) except on arcs where the current is held at
    ``+-i_max``.  Towards ``w1`` (sign ``s``): ``v = s v_max`` until the current reaches ``s i_max``; the
    current held there (the largest torque at every instant) until the voltage that holds it reaches
    ``s v_max``; ``v = s v_max`` again (the back-EMF lowers the current); and from the switching time
    ``t_s`` on, ``v = -s v_max`` (the current falls as fast as the amplifier can drive it) until the
    acceleration is zero.  ``t_s`` is where that stop lands on ``w1`` (a root in one variable, by secant
    steps: the stop lands later the later the switch).  The cogging torque (mN.m against the current
    limit's N.m) is left to the check of the result against the OCP (tests/profiles/test_closed_form.py).
    """
    fl = _Flight(plant, limits, x0, w1)
    if not fl.a_up > 0:
        return None
    s, V = fl.s, fl.V
    pieces = fl.arcs(0.0, fl.x0, False, True)
    if pieces is None:
        return None

    def stop(ts):
        """The ``v = -V`` stop from the switch at ``ts``: its grid and its end (``a = 0``)."""
        pc = next((q for q in pieces if q.t0 <= ts <= q.t1), pieces[-1])
        xs = pc.state(np.array([ts]))[:, 0]
        tg, xg, k = _fly(plant, xs, ts, lambda _x: fl.h_fine, -V, None, 0.0, lambda xq, a, j, sv: s * a <= 0,
                         ts + fl.t_stop)
        if k is None:
            raise ValueError("the stop did not end")
        xk = xg[:, k - 1]

        def a_and_j(d):
            _x, a, j = fl.one_volt(xk, d, -V)
            return -s * a, -s * j

        dt = _root_in_step(lambda d: a_and_j(d)[0], tg[k] - tg[k - 1], a_and_j)
        x_end = fl.one_volt(xk, dt, -V)[0]
        return tg[:k], xg[:, :k], float(tg[k - 1] + dt), x_end

    t_reach = pieces[-1].t1
    g = lambda q: s * (stop(q)[3][1] - w1)  # noqa: E731
    try:
        ts = _switch(g, t_reach, g(t_reach), abs(fl.state_at(pieces, t_reach)[2]))
        tg, xg, T, x_end = stop(ts)
    except ValueError:
        return None
    if not abs(x_end[1] - w1) <= 1e-9 * abs(w1 - fl.w0):
        return None
    return _Flight.cut(pieces, ts) + [Flown(ts, T, tg, xg, plant, -V, None, V)]


def jerk_limited_pieces(plant: SymbolicPlant, limits: Limits, x0, w1: float) -> list | None:
    """The minimum-time change from the steady state ``x0`` to ``w1`` with ``a = 0`` under a jerk limit
    ``J = j_max`` where the current limit binds (and no acceleration limit below it), as pieces; None when it
    cannot be built.

    The structure of the bang-bang voltage with the jerk in place of the voltage: the jerk ``s J`` from rest
    until the current reaches ``s i_max`` (a polynomial :class:`Piece`, the current from the model's inverse
    dynamics), or the voltage ``s v_max`` first (then ``v = s v_max`` until the current reaches its limit);
    the current held (:class:`Flown`) while the voltage holds it, ``v = s v_max`` after; from the
    switching time ``t_s`` on, the jerk ``-s J`` until ``a = 0`` (a polynomial; it lands on
    ``w_s + s a_s^2 / (2 J)``, so ``t_s`` is a root in one variable).  Not a theorem here: the OCP of the
    same request is the check (tests/profiles/test_closed_form.py).
    """
    fl = _Flight(plant, limits, x0, w1)
    J = limits.j_max
    if not (fl.a_up > 0 and math.isfinite(J)):
        return None
    fl.j_lim = J
    s, I = fl.s, fl.I
    phi0, w0 = float(fl.x0[0]), fl.w0
    # the rise: a = s J t until the current reaches I (before a reaches a_best, the most the current gives)
    t_cap = 1.05 * fl.a_best / J
    rise = Piece(0.0, t_cap, phi0, (w0, 0.0, s * J / 2))

    def excess(t):
        # (current, voltage) beyond their limits along the rise; beyond the amplifier counts as beyond
        phi, w, a, j = rise.at(np.atleast_1d(t))
        inv = inverse_dynamics(plant, phi, w, a, j)
        return s * inv.i - limits.i_max, np.where(np.isfinite(inv.v), s * inv.v - limits.v_max, np.inf)

    ts_grid = np.linspace(0.0, t_cap, 65)
    ci, cv = excess(ts_grid)
    over = np.flatnonzero((ci > 0) | (cv > 0))
    if not over.size:
        return None
    k = int(over[0])
    if k == 0:
        return None
    # the rise ends where the current reaches its limit, or the voltage first (from a rate where the
    # back-EMF and the amplifier's fold-back leave less than the rise's voltage: then v = V until the current
    # reaches its limit, and on as for the bang-bang)
    ends = []
    for q, exc in enumerate((ci, cv)):
        if exc[k] > 0 and exc[k - 1] <= 0:
            ends.append((_bracketed_root(lambda t, q=q: float(excess(t)[q][0]), ts_grid[k - 1], ts_grid[k]), q))
    if not ends:
        return None
    t1, by = min(ends)
    phi1, w_1, _a, _j = (float(z[0]) for z in rise.at(np.array([t1])))
    if s * (w_1 - w1) >= 0:
        return None  # w1 reached before the current binds: not this case (the S-curve's)
    rise = Piece(0.0, t1, phi0, rise.c)
    i_1 = I if by == 0 else float(inverse_dynamics(plant, *rise.at(np.array([t1]))).i[0])
    pieces, t_go, x_go = [rise], t1, np.array([phi1, w_1, i_1])
    if by == 0 and fl.scales and abs(w_1) <= fl.zone:
        # the rise reached the current limit inside the friction's flip zone: round the flip from there
        # (or from the rise, before it reached the limit)
        went = fl._round_the_flip(t1, x_go, rise)
        if went is None:
            return None
        got, t_go, x_go, cut = went
        pieces = got if cut else pieces + got
    arcs = fl.arcs(t_go, x_go, by == 0, False)
    if arcs is None:
        return None
    pieces = pieces + arcs

    def g(q):
        _phi, w, a, _j = _Flight.state_at(pieces, q)
        return s * (w + s * a * a / (2 * J) - w1)

    t_reach = pieces[-1].t1
    try:
        g_hi = g(t_reach)
        if not g(t_go) < 0:
            return None
        ts = _switch(g, t_reach, g_hi, abs(_Flight.state_at(pieces, t_reach)[2]))
    except ValueError:
        return None
    phi_s, w_s, a_s, _j = _Flight.state_at(pieces, ts)
    tau = abs(a_s) / J
    return _Flight.cut(pieces, ts) + [Piece(ts, ts + tau, phi_s, (w_s, a_s, -s * J / 2))]
