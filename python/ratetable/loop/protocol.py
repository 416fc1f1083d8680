"""Protocol of the discrete control loop's controllers.

A **controller** is any object with

* ``dt`` — its period [s] (the loop period);
* ``reset()`` — called before each run;
* ``update(t, frame) -> v_cmd`` — called once per period at the sample
  instant ``t`` [s]; returns the amplifier command [V] that the source holds
  (zero-order hold) from ``t`` to ``t + dt``.

``frame`` maps the source's channel names to their values at ``t``: the
readings (``enc_phi``, ``gyro_w``, ``acc_t``, ``acc_c``, ``i_motor`` for
ratetable's table; SI, accelerometers in g), the truth (``phi``, ``w``,
``a``) when the source is a simulation, and ``"w_est"`` when a rate
estimator is in the loop.  Controllers own their reference (a callable
``w_ref(t)`` or a profile) and may expose the last ``w_ref`` [rad/s] as an
attribute; the runner then records it.

The virtual sensors' noise is not the loop's business: it is part of the
simulated table (:class:`ratetable.source.fmu_table.NoiseSource`).
"""

from __future__ import annotations

from typing import Callable, Mapping, Protocol, runtime_checkable

__all__ = ["Controller", "RateReference"]

#: A rate reference w_ref(t) [rad/s].
RateReference = Callable[[float], float]


@runtime_checkable
class Controller(Protocol):
    """Discrete controller run by :class:`ratetable.loop.runner.LoopRunner`."""

    dt: float

    def reset(self) -> None:
        """Forget all internal state before a run."""

    def update(self, t: float, measurements: Mapping[str, float]) -> float:
        """Return the amplifier command v_cmd [V] to hold from ``t`` to ``t + dt``."""
