"""Limits of a profile and the necessary conditions checked before any solve.

The limit families, in the order used everywhere (:data:`LIMIT_NAMES`):

========== ================================ =====================
name       bound                            default
========== ================================ =====================
voltage    ``|v_cmd| <= v_max``  [V]         ``margin * V_max``
current    ``|i| <= i_max``      [A]         ``margin * I_max``
acceleration ``|a| <= a_max``    [rad/s^2]   none (inf)
jerk       ``|j| <= j_max``      [rad/s^3]   none (inf)
rate       ``|w| <= w_max``      [rad/s]     none (inf)
========== ================================ =====================

``V_max`` and ``I_max`` are the amplifier's smooth limits in the model; the
default margin (0.9) leaves the feedback controller headroom above the
feed-forward and keeps the OCP out of the amplifier's fold-back region.

Necessary conditions (cheap, from the model over a grid of angles, so
cogging is covered): a rate can be held only if its steady-state current and
voltage are within the limits; a rate change is possible only if the
current-limited torque beats friction at every rate on the way; and no rate
change ``dw`` is faster than the S-curve time with ``A = min(a_max,
a_cur)``, ``a_cur`` the largest current-limited acceleration on the way.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ratetable.profiles.errors import InfeasibleProfileError
from ratetable.profiles.inverse import mapped, steady_state
from ratetable.profiles.kinematics import scurve_time
from ratetable.profiles.symbolic import SymbolicPlant

__all__ = ["Limits", "LIMIT_NAMES", "DEFAULT_MARGIN", "angle_grid", "check_rate_holdable",
           "current_limited_acceleration", "time_lower_bound", "peaks", "violations"]

LIMIT_NAMES = ("voltage", "current", "acceleration", "jerk", "rate")
#: Fraction of the amplifier's V_max and I_max the profiles may use.
DEFAULT_MARGIN = 0.9
_UNITS = {"voltage": "V", "current": "A", "acceleration": "rad/s2", "jerk": "rad/s3", "rate": "rad/s"}
_SYMBOL = {"voltage": "|v_cmd|", "current": "|i|", "acceleration": "|a|", "jerk": "|j|", "rate": "|w|"}


@dataclass(frozen=True)
class Limits:
    """Bounds on command voltage, current, acceleration, jerk and rate (SI)."""

    v_max: float
    i_max: float
    a_max: float = math.inf
    j_max: float = math.inf
    w_max: float = math.inf

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            v = float(v)
            if not v > 0:
                raise ValueError(f"limit {k} must be > 0, got {v!r}")
            object.__setattr__(self, k, v)

    @classmethod
    def from_plant(cls, plant: SymbolicPlant, margin: float = DEFAULT_MARGIN, *, v_max: float | None = None,
                   i_max: float | None = None, a_max: float = math.inf, j_max: float = math.inf,
                   w_max: float = math.inf) -> "Limits":
        """Limits from the model's amplifier (``margin * V_max``, ``margin * I_max``) and explicit bounds."""
        if not 0 < margin <= 1:
            raise ValueError(f"margin must be in (0, 1], got {margin!r}")
        return cls(margin * plant.param("V_max") if v_max is None else v_max,
                   margin * plant.param("I_max") if i_max is None else i_max, a_max, j_max, w_max)

    def values(self) -> np.ndarray:
        """Bounds in :data:`LIMIT_NAMES` order, shape (5,)."""
        return np.array([self.v_max, self.i_max, self.a_max, self.j_max, self.w_max])

    def value(self, name: str) -> float:
        return float(self.values()[LIMIT_NAMES.index(name)])

    def describe(self, name: str) -> str:
        """E.g. ``'current |i| <= 9 A'``."""
        return f"{name} {_SYMBOL[name]} <= {self.value(name):.6g} {_UNITS[name]}"

    def as_meta(self) -> str:
        return ", ".join(self.describe(n) for n in LIMIT_NAMES if math.isfinite(self.value(n)))


def peaks(i, v, a, j, w) -> dict[str, float]:
    """The largest ``|value|`` of each limit family over samples of current, voltage, acceleration, jerk, rate."""
    return {"voltage": float(np.max(np.abs(v))), "current": float(np.max(np.abs(i))),
            "acceleration": float(np.max(np.abs(a))), "jerk": float(np.max(np.abs(j))),
            "rate": float(np.max(np.abs(w)))}


def violations(pk: dict[str, float], limits: Limits, rtol: float) -> list[str]:
    """The limit families whose peak in ``pk`` is above its limit by more than the fraction ``rtol``."""
    return [n for n in LIMIT_NAMES if pk[n] > limits.value(n) * (1 + rtol)]


#: Results of current_limited_acceleration (a grid of ~2e4 model evaluations) by request.
_CLA_CACHE: dict[tuple, tuple[float, float, float]] = {}


def angle_grid(n: int = 2048) -> np.ndarray:
    """``n`` angles evenly spread over one revolution [rad]."""
    return np.linspace(0.0, 2 * np.pi, n, endpoint=False)


#: _holding results by (model, parameter values, rate): a steady state over 2048 angles each.
_HOLD_CACHE: dict[tuple, tuple[float, bool, float]] = {}
#: Most entries of _HOLD_CACHE (the oldest goes first).
HOLD_CACHE_SIZE = 256


def _holding(plant: SymbolicPlant, w: float) -> tuple[float, bool, float]:
    """Largest steady-state ``|i|`` [A] over the angles, whether every voltage is reachable, largest ``|v|`` [V]."""
    key = (id(plant.model), plant.p.tobytes(), float(w))
    hit = _HOLD_CACHE.get(key)
    if hit is not None:
        return hit
    ss = steady_state(plant, w, angle_grid())
    out = _HOLD_CACHE[key] = (float(np.nanmax(np.abs(ss.i))), bool(np.all(ss.ok)), float(np.max(np.abs(ss.v))))
    if len(_HOLD_CACHE) > HOLD_CACHE_SIZE:
        _HOLD_CACHE.pop(next(iter(_HOLD_CACHE)))
    return out


def check_rate_holdable(plant: SymbolicPlant, limits: Limits, w: float, what: str = "rate") -> None:
    """Raise :class:`InfeasibleProfileError` if rate ``w`` [rad/s] cannot be held at every angle.

    The steady state over the angles depends on the model and the rate only: it is kept per
    ``(model, parameter values, rate)`` (the last :data:`HOLD_CACHE_SIZE`), so a repeated rate (the
    common start at rest) costs no model evaluation.
    """
    if abs(w) > limits.w_max:
        raise InfeasibleProfileError(f"{what} {w:.6g} rad/s exceeds the {limits.describe('rate')}", ["rate"])
    i_need, all_ok, v_need = _holding(plant, w)
    if i_need > limits.i_max:
        raise InfeasibleProfileError(
            f"holding the {what} {w:.6g} rad/s needs up to {i_need:.4g} A against friction and cogging; "
            f"the {limits.describe('current')} binds", ["current"])
    if not all_ok:
        raise InfeasibleProfileError(
            f"holding the {what} {w:.6g} rad/s needs more than the amplifier's voltage asymptote "
            f"(V_max = {plant.param('V_max'):.4g} V); the voltage limit binds", ["voltage"])
    if v_need > limits.v_max:
        raise InfeasibleProfileError(
            f"holding the {what} {w:.6g} rad/s needs up to {v_need:.4g} V (back-EMF and IR drop); "
            f"the {limits.describe('voltage')} binds", ["voltage"])


def current_limited_acceleration(plant: SymbolicPlant, limits: Limits, w0: float, w1: float,
                                 n_w: int = 41, n_phi: int = 512) -> tuple[float, float, float]:
    """Acceleration towards ``w1`` available at ``|i| = i_max`` between ``w0`` and ``w1``.

    Returns
    -------
    a_best : float
        Largest ``|a|`` over all rates on the way and all angles [rad/s^2]
        (an upper bound on what any trajectory achieves).
    a_worst : float
        Smallest over the rates of the best angle's ``|a|``; ``<= 0`` means
        the rate change is impossible.
    w_worst : float
        The rate where ``a_worst`` occurs [rad/s].
    """
    key = (id(plant.model), plant.p.tobytes(), limits.i_max, float(w0), float(w1), n_w, n_phi)
    hit = _CLA_CACHE.get(key)
    if hit is not None:
        return hit
    s = 1.0 if w1 >= w0 else -1.0
    ws = np.linspace(w0, w1, n_w)
    ph = angle_grid(n_phi)
    W, PH = np.meshgrid(ws, ph, indexing="ij")
    X = np.vstack([PH.ravel(), W.ravel(), np.full(W.size, s * limits.i_max)])
    n = X.shape[1]
    a = s * np.asarray(mapped(plant.accel, n)(X, plant.p)).reshape(W.shape)
    per_w = a.max(axis=1)
    k = int(np.argmin(per_w))
    out = _CLA_CACHE[key] = (float(a.max()), float(per_w[k]), float(ws[k]))
    if len(_CLA_CACHE) > 256:
        _CLA_CACHE.pop(next(iter(_CLA_CACHE)))
    return out


def time_lower_bound(plant: SymbolicPlant, limits: Limits, w0: float, w1: float) -> tuple[float, tuple[str, ...]]:
    """Lower bound [s] on the time of any rate change ``w0 -> w1``, and the limits that set it.

    Raises :class:`InfeasibleProfileError` when the current-limited torque
    cannot overcome friction somewhere on the way.
    """
    a_best, a_worst, w_worst = current_limited_acceleration(plant, limits, w0, w1)
    if a_worst <= 0:
        raise InfeasibleProfileError(
            f"at {w_worst:.6g} rad/s friction exceeds the torque of the {limits.describe('current')}; "
            f"the rate change {w0:.6g} -> {w1:.6g} rad/s is impossible (current limit binds)", ["current"])
    A = min(limits.a_max, a_best)
    binding = ["acceleration" if limits.a_max <= a_best else "current"]
    T = scurve_time(w1 - w0, A, limits.j_max)
    if math.isfinite(limits.j_max):
        if abs(w1 - w0) < A * A / limits.j_max:
            binding = ["jerk"]
        else:
            binding.append("jerk")
    return T, tuple(binding)
