"""Hand-built rate trajectories of a double integrator (no plant physics).

Used as initial guesses for the OCPs, as the bang-bang reference of the
minimum-time test, and for the time lower bound of a rate change.

* :func:`scurve` - the time-optimal rate change ``w0 -> w1`` under
  ``|a| <= A`` and ``|j| <= Jm`` with ``a = 0`` at both ends (bang-bang in
  jerk: ``+Jm``, ``0``, ``-Jm``);
* :func:`smoothstep` - the quintic ``w0 + dw (10 s^3 - 15 s^4 + 6 s^5)``,
  zero acceleration and jerk at both ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Trajectory", "scurve_time", "scurve", "smoothstep"]


@dataclass(frozen=True)
class Trajectory:
    """Samples of a kinematic trajectory, arrays of shape (n,).

    ``t`` [s], ``phi`` [rad], ``w`` [rad/s], ``a`` [rad/s^2], ``j`` [rad/s^3].
    """

    t: np.ndarray
    phi: np.ndarray
    w: np.ndarray
    a: np.ndarray
    j: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def scurve_time(dw: float, a_max: float, j_max: float = math.inf) -> float:
    """Minimum time [s] of a rate change ``|dw|`` with ``|a| <= a_max``, ``|j| <= j_max``.

    With ``a = 0`` at both ends: ``T = |dw|/A + A/Jm`` when ``|dw| >= A^2/Jm``
    (the acceleration limit is reached), else ``T = 2 sqrt(|dw|/Jm)``.
    """
    dw = abs(dw)
    if not (a_max > 0 and j_max > 0):
        raise ValueError(f"limits must be positive, got a_max={a_max!r}, j_max={j_max!r}")
    if math.isinf(j_max):
        return dw / a_max
    if dw >= a_max * a_max / j_max:
        return dw / a_max + a_max / j_max
    return 2.0 * math.sqrt(dw / j_max)


def _phases(dw: float, a_max: float, j_max: float):
    """(duration, jerk, acceleration at start) of the S-curve's phases, for dw >= 0."""
    if math.isinf(j_max):
        return [(dw / a_max, 0.0, a_max)]
    if dw >= a_max * a_max / j_max:
        t1, t2, A = a_max / j_max, dw / a_max - a_max / j_max, a_max
    else:
        t1 = math.sqrt(dw / j_max)
        t2, A = 0.0, j_max * t1
    return [(t1, j_max, 0.0), (t2, 0.0, A), (t1, -j_max, A)]


def scurve(w0: float, w1: float, a_max: float, j_max: float = math.inf, n: int = 201,
           phi0: float = 0.0, t: np.ndarray | None = None) -> Trajectory:
    """The time-optimal S-curve from ``w0`` to ``w1`` sampled at ``n`` points (or at ``t``).

    Parameters
    ----------
    w0, w1 : float
        Start and end rate [rad/s].
    a_max, j_max : float
        Acceleration [rad/s^2] and jerk [rad/s^3] limits (``j_max`` may be inf:
        acceleration steps).
    n : int
        Number of samples over ``[0, T]`` (ignored when ``t`` is given).
    phi0 : float
        Start angle [rad].
    """
    sign = 1.0 if w1 >= w0 else -1.0
    phases = _phases(abs(w1 - w0), a_max, j_max)
    T = sum(p[0] for p in phases)
    tq = np.linspace(0.0, T, n) if t is None else np.asarray(t, float)
    phi = np.full(tq.shape, phi0, float)
    w = np.full(tq.shape, w0, float)
    a = np.zeros(tq.shape)
    j = np.zeros(tq.shape)
    # exact integration of piecewise-constant jerk, phase by phase
    ts, ph_s, w_s = 0.0, phi0, w0
    for dur, jk, a_s in phases:
        a_s, jk = sign * a_s, sign * jk
        m = (tq >= ts) & (tq <= ts + dur) if dur > 0 else np.zeros(tq.shape, bool)
        tau = tq[m] - ts
        # a = a0 + j tau; w = w0 + a0 tau + j tau^2/2; phi = phi0 + w0 tau + a0 tau^2/2 + j tau^3/6
        a[m] = a_s + jk * tau
        w[m] = w_s + a_s * tau + jk * tau**2 / 2
        phi[m] = ph_s + w_s * tau + a_s * tau**2 / 2 + jk * tau**3 / 6
        j[m] = jk
        ph_s += w_s * dur + a_s * dur**2 / 2 + jk * dur**3 / 6
        w_s += a_s * dur + jk * dur**2 / 2
        ts += dur
    after = tq > ts
    w[after] = w1
    phi[after] = ph_s + w1 * (tq[after] - ts)
    a[after] = 0.0
    j[after] = 0.0
    return Trajectory(tq, phi, w, a, j)


def quintic_to(w0: float, w1: float, a1: float, T: float, n: int = 201, phi0: float = 0.0) -> Trajectory:
    """Quintic rate ramp ``w0 -> w1`` in ``T`` [s] from rest (``a = j = 0``) to acceleration ``a1`` [rad/s^2] and
    zero jerk: ``w = w0 + dw (10 s^3 - 15 s^4 + 6 s^5) + a1 T (-4 s^3 + 7 s^4 - 3 s^5)``, ``s = t / T``."""
    tq = np.linspace(0.0, T, n)
    s = tq / T
    dw = w1 - w0
    w = w0 + dw * (10 * s**3 - 15 * s**4 + 6 * s**5) + a1 * T * (-4 * s**3 + 7 * s**4 - 3 * s**5)
    a = dw / T * (30 * s**2 - 60 * s**3 + 30 * s**4) + a1 * (-12 * s**2 + 28 * s**3 - 15 * s**4)
    j = dw / T**2 * (60 * s - 180 * s**2 + 120 * s**3) + a1 / T * (-24 * s + 84 * s**2 - 60 * s**3)
    phi = phi0 + w0 * tq + dw * T * (2.5 * s**4 - 3 * s**5 + s**6) + a1 * T**2 * (-s**4 + 1.4 * s**5 - 0.5 * s**6)
    return Trajectory(tq, phi, w, a, j)


def quintic_from(w0: float, a0: float, w1: float, T: float, n: int = 201, phi0: float = 0.0) -> Trajectory:
    """Quintic rate ramp ``w0 -> w1`` in ``T`` [s] from acceleration ``a0`` [rad/s^2] and zero jerk to rest:
    :func:`quintic_to` run backwards in time, ``w(t) = w1 - e(T - t)`` with ``e = quintic_to(0, w1 - w0, a0,
    T)`` (so ``a(t) = e'(T - t)``, ``j(t) = -e''(T - t)``, ``phi(t) = phi0 + w1 t - (E(T) - E(T - t))``, ``E`` the
    integral of ``e``)."""
    e = quintic_to(0.0, w1 - w0, a0, T, n=n)
    tq = e.t
    phi = phi0 + w1 * tq - (e.phi[-1] - e.phi[::-1])
    return Trajectory(tq, phi, w1 - e.w[::-1], e.a[::-1].copy(), -e.j[::-1])


def smoothstep(w0: float, w1: float, T: float, n: int = 201, phi0: float = 0.0,
               t: np.ndarray | None = None) -> Trajectory:
    """Quintic rate ramp ``w0 -> w1`` in ``T`` [s] with zero acceleration and jerk at the ends."""
    tq = np.linspace(0.0, T, n) if t is None else np.asarray(t, float)
    s = np.clip(tq / T, 0.0, 1.0)
    dw = w1 - w0
    # w = w0 + dw (10 s^3 - 15 s^4 + 6 s^5)
    w = w0 + dw * (10 * s**3 - 15 * s**4 + 6 * s**5)
    a = dw / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
    j = dw / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    phi = phi0 + w0 * np.minimum(tq, T) + dw * T * (2.5 * s**4 - 3 * s**5 + s**6)
    phi = phi + w1 * np.maximum(tq - T, 0.0)
    return Trajectory(tq, phi, w, a, j)
