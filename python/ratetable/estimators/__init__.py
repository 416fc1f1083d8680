"""Per-sensor rate estimators (DESIGN.md §2): readings in, rate and error law out.

Every estimator implements :class:`SensorEstimator` (a frame's channel(s)
in, a rate estimate with its law and validity out, with the conditions it
needs); a new sensor kind is one such class plus a grade
(:data:`ESTIMATOR_OF_KIND`, :func:`sensor_estimator`).

Stable names: :class:`EncoderRate` (differencing, clock error),
:class:`GyroRate` (scale-factor correction), :class:`TangentialRate` /
:class:`TangentialIntegrator` (integration from a known initial rate),
:class:`CentripetalRate` (square root, ``|w|`` only), the result type
:class:`RateEstimate`, :func:`uniform_sum_law` and :func:`suite_estimators`.

Each estimator states its error law for the current conditions as a
:mod:`ratetable.stats` distribution, which is what the fusion block
(:mod:`ratetable.fusion`) needs in its :class:`~ratetable.fusion.SensorModel`.
"""

from ratetable.estimators.accelerometer import CentripetalRate, TangentialIntegrator, TangentialRate
from ratetable.estimators.base import Conditions, RateEstimate, SensorEstimator, uniform_sum_law
from ratetable.estimators.encoder import EncoderRate
from ratetable.estimators.gyro import GyroRate

__all__ = [
    "RateEstimate",
    "SensorEstimator",
    "Conditions",
    "uniform_sum_law",
    "EncoderRate",
    "GyroRate",
    "TangentialRate",
    "TangentialIntegrator",
    "CentripetalRate",
    "ESTIMATOR_OF_KIND",
    "ROLE_ESTIMATES",
    "sensor_estimator",
    "suite_estimators",
]

#: Sensor kind (:data:`ratetable.sensors.KINDS`) -> its estimator class.
ESTIMATOR_OF_KIND = {"encoder": EncoderRate, "gyro": GyroRate, "tangential": TangentialRate,
                     "centripetal": CentripetalRate}

#: The FMU's sensor roles (:data:`ratetable.sensors.ROLES`) -> the name of their rate estimate.
#: A raw reading and a rate estimate never share a name: the accelerometers read ``acc_t``, ``acc_c`` [g],
#: their rate estimates are ``tangential``, ``centripetal`` [rad/s].
ROLE_ESTIMATES = {"encoder": "encoder", "gyro": "gyro", "acc_t": "tangential", "acc_c": "centripetal"}


def sensor_estimator(kind: str, grade, T0: float, *, name: str, channel: str, r: float = 0.1,
                     clk_bound: float = 0.0) -> SensorEstimator:
    """The estimator of a sensor of ``kind`` with ``grade``, reading frame channel ``channel``."""
    if kind == "encoder":
        return EncoderRate(grade, T0, clk_bound=clk_bound, name=name, channel=channel)
    if kind == "gyro":
        return GyroRate(grade, T0, name=name, channel=channel)
    if kind == "tangential":
        return TangentialRate(grade, T0, r, clk_bound=clk_bound, name=name, channel=channel)
    if kind == "centripetal":
        return CentripetalRate(grade, T0, r, name=name, channel=channel)
    from ratetable.errors import ConfigError

    raise ConfigError(f"no estimator for sensor kind {kind!r}; kinds: {', '.join(ESTIMATOR_OF_KIND)}")


def suite_estimators(suite, r: float = 0.1, *, clk_bound: float = 0.0) -> dict:
    """The estimators of every sensor of a :class:`ratetable.sensors.SensorSuite` at radius ``r`` [m].

    Keys: the estimate names, the FMU's sensors (:data:`ROLE_ESTIMATES`) then the suite's extra sensors.
    """
    from ratetable.sensors import ROLES

    out = {}
    for role, (kind, channel, _, _) in ROLES.items():
        name = ROLE_ESTIMATES[role]
        out[name] = sensor_estimator(kind, getattr(suite, role), suite.T0, name=name, channel=channel, r=r,
                                     clk_bound=clk_bound)
    for spec in suite.extra:
        out[spec.name] = sensor_estimator(spec.kind, spec.grade, suite.T0, name=spec.name, channel=spec.channel,
                                          r=r, clk_bound=clk_bound)
    return out
