"""Built-in controllers (see :mod:`ratetable.loop.protocol` for the protocol).

:class:`PIRateController` is the default: a discrete PI on the rate error
with command clamping and back-calculation anti-windup (Astrom & Hagglund,
*Advanced PID Control*, 2006, sec. 3.5).
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

from ratetable.defaults import CONTROLLER, LOOP
from ratetable.errors import ConfigError
from ratetable.loop.protocol import RateReference

__all__ = ["PIRateController", "ConstantVoltage", "TableLoop"]


class PIRateController:
    """Discrete PI rate controller with anti-windup.

    At each sample ``t_k``::

        e   = w_ref(t_k) - y_k                     rate error [rad/s]
        v*  = v_ff(t_k) + kp e + I_k               unclamped command [V]
        v   = clip(v*, -v_limit, v_limit)          command held to t_k + dt
        I_{k+1} = I_k + dt (ki e + (v - v*) / t_track)

    The last term (back-calculation) bleeds the integrator while the
    command is clamped, so it does not wind up.

    Parameters
    ----------
    reference : w_ref(t) [rad/s].
    dt : period [s].
    kp : proportional gain [V/(rad/s)].
    ki : integral gain [V/rad].
    v_limit : command clamp [V], > 0.
    t_track : tracking time constant [s]; ``dt / t_track <= 1``.
    feedback : measurement name fed back (``"gyro_w"``, ``"w"``, ``"w_est"``...).
    feedforward : optional v_ff(t) [V].
    """

    def __init__(self, reference: RateReference, dt: float = 1.0 / LOOP["rate"], *,
                 kp: float = CONTROLLER["kp"], ki: float = CONTROLLER["ki"],
                 v_limit: float = CONTROLLER["v_limit"], t_track: float = CONTROLLER["t_track"],
                 feedback: str = LOOP["feedback"], feedforward: Callable[[float], float] | None = None):
        for name, val in (("dt", dt), ("v_limit", v_limit), ("t_track", t_track)):
            if not (val > 0 and math.isfinite(val)):
                raise ConfigError(f"PI {name} must be a positive number, got {val!r}")
        for name, val in (("kp", kp), ("ki", ki)):
            if not (val >= 0 and math.isfinite(val)):
                raise ConfigError(f"PI {name} must be >= 0, got {val!r}")
        if dt / t_track > 1.0:
            raise ConfigError(f"PI t_track = {t_track!r} s is shorter than the period dt = {dt!r} s "
                              f"(the discrete anti-windup would oscillate)")
        self.reference = reference
        self.dt = float(dt)
        self.kp, self.ki = float(kp), float(ki)
        self.v_limit, self.t_track = float(v_limit), float(t_track)
        self.feedback = feedback
        self.feedforward = feedforward
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0   # I [V]
        self.w_ref = math.nan  # reference of the last update [rad/s]
        self.saturated = False

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        w_ref = self.reference(t)
        self.w_ref = w_ref
        # e = w_ref - y
        e = w_ref - measurements[self.feedback]
        # v* = v_ff + kp e + I
        v_star = self.kp * e + self.integral
        if self.feedforward is not None:
            v_star += self.feedforward(t)
        # v = clip(v*, -v_limit, v_limit)
        v = min(max(v_star, -self.v_limit), self.v_limit)
        self.saturated = v != v_star
        # I += dt (ki e + (v - v*) / t_track)
        self.integral += self.dt * (self.ki * e + (v - v_star) / self.t_track)
        return v

    def compiled_law(self):
        """This law in plain numbers for a compiled period loop (:mod:`ratetable.loop.compiled`)."""
        from ratetable.loop.compiled import law_of

        return law_of(self, PIRateController, "pi", "rate", ("kp", "ki"))


class TableLoop:
    """No command from the host: the table's own controller closes the loop (``[source] loop = "table"``).

    Records the reference ``w_ref(t)`` the table flies; returns NaN (recorded as ``v_cmd``: the host sent no
    voltage)."""

    def __init__(self, reference: Callable[[float], float], dt: float = 1.0 / LOOP["rate"]):
        self.reference = reference
        self.dt = float(dt)
        self.w_ref = math.nan

    def reset(self) -> None:
        self.w_ref = math.nan

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        self.w_ref = self.reference(t)
        return math.nan


class ConstantVoltage:
    """Open loop: hold ``v`` [V] (or ``v(t)``) regardless of the measurements."""

    def __init__(self, v: float | Callable[[float], float], dt: float = 1.0 / LOOP["rate"]):
        self.v = v
        self.dt = float(dt)
        self.w_ref = math.nan

    def reset(self) -> None:
        pass

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        return float(self.v(t)) if callable(self.v) else float(self.v)
