"""Closed-form optima: the S-curve and the quintic, when they meet every limit.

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

Then no OCP is solved: the motion is evaluated in closed form on nodes that resolve what a
``v_ff`` linear between nodes must carry, and ``v_ff`` is the real model's inverse dynamics
there, as for a dwell or a sinusoid.  The OCP's own solution differs from these by its
discretisation (its minimum time is 4e-5-1.3e-4 longer, measured), and it takes 0.3-2 s;
this path takes milliseconds.  When the closed form breaks a limit (a current- or
voltage-limited change, a quintic above the acceleration limit, ...), the caller solves the OCP.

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

import math
from dataclasses import dataclass

import numpy as np

from ratetable.profiles.flip import LOW_SPEED_SCALES
from ratetable.profiles.inverse import inverse_dynamics
from ratetable.profiles.kinematics import _phases
from ratetable.profiles.limits import LIMIT_NAMES, Limits, violations
from ratetable.profiles.limits import peaks as limit_peaks
from ratetable.profiles.profile import Profile, integrate_rate
from ratetable.profiles.refine import flip_density, graded_times, jerk_tolerance
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["ClosedForm", "NODES_PER_TAU", "CORNER_GAP", "scurve_pieces", "quintic_pieces", "plateau_pieces",
           "motion_nodes", "closed_form_profile"]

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


def closed_form_profile(plant: SymbolicPlant, limits: Limits, pieces: list[Piece], status: str):
    """The profile of a closed-form motion and its peaks, or None when it breaks a limit.

    Returns ``(ClosedForm, Profile, peaks)``: the nodes with the real model's current and voltage,
    the profile (``phi_ref`` the integral of its ``w_ref``), the largest ``|value|`` per limit
    family over the nodes and the midpoints next to a node near the current or voltage limit.
    """
    grids = motion_nodes(plant, limits, pieces)
    ts, ph, ws, as_, js = [], [], [], [], []
    for k, (pc, tn) in enumerate(zip(pieces, grids)):
        last = k == len(pieces) - 1
        t_here = tn if last else tn[:-1]
        if not last:
            # the corner: a node just before it with this piece's jerk (the next piece's first node is the
            # corner itself, with its jerk)
            gap = min(CORNER_GAP, 0.25 * (tn[-1] - tn[-2]))
            t_here = np.r_[t_here, tn[-1] - gap]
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
        mp = [np.empty(tm.size) for _ in range(4)]
        for pc in pieces:
            sel = (tm >= pc.t0) & (tm <= pc.t1)
            for q, v in enumerate(pc.at(tm[sel])):
                mp[q][sel] = v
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

