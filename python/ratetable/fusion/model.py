"""Data of the fusion block: sensor models in, estimates out.

A *sensor model* says how one sensor's rate estimate ``y`` relates to the
true rate ``w``:

* ``kind = "rate"``:       ``y = w + e``
* ``kind = "magnitude"``:  ``y = |w| + e``  (the centripetal accelerometer)

with ``e`` drawn from the sensor's error law (a :mod:`ratetable.stats`
distribution, in rad/s).  A per-sample positive ``scale`` may stretch the law
(``e = scale * e0``), for laws that change with the conditions (the
centripetal law widens as ``1/|w|``, the encoder's scales with ``1/T0``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ratetable.errors import FusionError

__all__ = [
    "SensorModel",
    "sensor_statuses",
    "Estimate",
    "BatchEstimate",
    "USED",
    "MISSING",
    "DEGRADED",
    "GATED",
    "STATUS_NAMES",
    "FLAG_GATED",
    "FLAG_AMBIGUOUS",
    "FLAG_NO_DATA",
    "FLAG_MISSING",
    "FLAG_NAMES",
]

#: Per-sensor status codes of one sample.
USED, MISSING, DEGRADED, GATED = 0, 1, 2, 3
STATUS_NAMES = {USED: "used", MISSING: "missing", DEGRADED: "degraded", GATED: "gated"}

#: Per-sample flag bits.
FLAG_GATED = 1  # at least one reading was inconsistent with the others and left out
FLAG_AMBIGUOUS = 2  # two disjoint groups of readings tie, or the sign of w is undetermined
FLAG_NO_DATA = 4  # no usable reading: estimate is NaN
FLAG_MISSING = 8  # at least one (not degraded) sensor gave no finite reading: it was left out
FLAG_NAMES = {FLAG_GATED: "gated", FLAG_AMBIGUOUS: "ambiguous", FLAG_NO_DATA: "no_data", FLAG_MISSING: "missing"}

KINDS = ("rate", "magnitude")


@dataclass(frozen=True)
class SensorModel:
    """One sensor as the fusion block sees it.

    Parameters
    ----------
    name : str
        Sensor name (a column of the readings, a key of ``update``'s dict).
    law : ratetable.stats.Distribution
        Law of the rate error ``e`` [rad/s].
    kind : {"rate", "magnitude"}
        ``y = w + e`` or ``y = |w| + e``.
    degraded : bool
        A sensor marked degraded is left out of every sample (and flagged).
    """

    name: str
    law: object
    kind: str = "rate"
    degraded: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise FusionError(f"sensor name must be a non-empty string, got {self.name!r}")
        if self.kind not in KINDS:
            raise FusionError(f"sensor {self.name!r}: kind must be one of {KINDS}, got {self.kind!r}")
        for meth in ("logpdf", "dlogpdf", "interval", "mean", "var"):
            if not callable(getattr(self.law, meth, None)):
                raise FusionError(f"sensor {self.name!r}: law {self.law!r} has no method {meth}()")


@dataclass(frozen=True)
class Estimate:
    """Fused rate of one sample (streaming interface).

    Attributes
    ----------
    w : float
        Fused rate [rad/s]; NaN when no reading was usable.
    lo, hi : float
        Interval [rad/s]: the likelihood interval (ML), the central posterior
        interval (posterior mean) or +-1.96 sigma (least squares); level 95 %.
    method : str
        ``"ml"``, ``"lsq"`` or ``"pm"``.
    status : dict of str to str
        Per sensor: ``"used"``, ``"missing"``, ``"degraded"`` or ``"gated"``
        (a streaming estimator adds ``"dropped"``: negligible information,
        and ``"unavailable"``: no estimate at this sample).
    residual : dict of str to float
        Per sensor ``y - h(w)`` [rad/s] (NaN when the reading is missing).
    loglik : float
        Summed log-likelihood of the used readings at ``w`` (NaN for LSQ).
    flags : tuple of str
        Any of ``"gated"``, ``"ambiguous"``, ``"no_data"``, ``"missing"`` (a streaming
        estimator adds ``"held"``: no estimate, the previous one repeated).
    notes : dict of str to str, optional
        Why a sensor was not used, per sensor (a streaming estimator's
        ``"dropped"`` and ``"unavailable"`` statuses; None: no notes).
    """

    w: float
    lo: float
    hi: float
    method: str
    status: dict
    residual: dict
    loglik: float
    flags: tuple = ()
    notes: dict | None = None

    @classmethod
    def _make(cls, w, lo, hi, method, status, residual, loglik, flags, notes=None) -> "Estimate":
        # the frozen dataclass __init__ costs ~2.5 us (object.__setattr__ per field), a tenth of the
        # streaming budget; the streaming path fills the instance dict directly (same object)
        e = cls.__new__(cls)
        e.__dict__.update(w=w, lo=lo, hi=hi, method=method, status=status, residual=residual, loglik=loglik,
                          flags=flags, notes=notes)
        return e


@dataclass
class BatchEstimate:
    """Fused rates of ``N`` samples (batch interface).

    Attributes
    ----------
    w, lo, hi, loglik : numpy.ndarray, shape (N,)
        As in :class:`Estimate`.
    status : numpy.ndarray of int8, shape (N, n)
        Per-sensor status codes (:data:`USED`, :data:`MISSING`, ...).
    residual : numpy.ndarray, shape (N, n)
        ``y - h(w)`` [rad/s].
    flags : numpy.ndarray of int8, shape (N,)
        Bit set of :data:`FLAG_GATED`, :data:`FLAG_AMBIGUOUS`, :data:`FLAG_NO_DATA`, :data:`FLAG_MISSING`.
    names : tuple of str
        Sensor names, the columns of ``status`` and ``residual``.
    method : str
    """

    w: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    loglik: np.ndarray
    status: np.ndarray
    residual: np.ndarray
    flags: np.ndarray
    names: tuple
    method: str
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.w.size)

    def sample(self, i: int) -> Estimate:
        """Sample ``i`` as an :class:`Estimate`."""
        st = {n: STATUS_NAMES[int(c)] for n, c in zip(self.names, self.status[i])}
        res = {n: float(r) for n, r in zip(self.names, self.residual[i])}
        fl = tuple(name for bit, name in FLAG_NAMES.items() if int(self.flags[i]) & bit)
        return Estimate(float(self.w[i]), float(self.lo[i]), float(self.hi[i]), self.method, st, res,
                        float(self.loglik[i]), fl)


#: The note of a sensor with no estimate at a sample.
UNAVAILABLE_NOTE = "no estimate at this sample (first sample, or its law does not hold at these conditions)"


def sensor_statuses(sensors, st, dropped, texts: dict | None = None) -> tuple[dict, dict]:
    """A streaming estimator's :class:`Estimate` ``status`` and ``notes`` of every sensor in ``sensors``:
    the block's (``st``: used or gated), else ``"dropped"`` (in ``dropped``, tuples ``(name, law sd,
    limit)``: negligible information) or ``"unavailable"``.  ``texts`` caches the drop notes' formatting by
    their tuple (the same few bin values each sample)."""
    if len(st) == len(sensors):
        return {name: st[name] for name in sensors}, {}
    drop = {d[0]: d for d in dropped}
    status, notes = {}, {}
    for name in sensors:
        v = st.get(name)
        if v is not None:
            status[name] = v
        elif name in drop:
            status[name] = "dropped"
            d = drop[name]
            txt = None if texts is None else texts.get(d)
            if txt is None:
                txt = f"law std {d[1]:.3g} rad/s > drop_ratio x smallest = {d[2]:.3g} rad/s"
                if texts is not None:
                    if len(texts) > 10_000:
                        texts.clear()
                    texts[d] = txt
            notes[name] = txt
        else:
            status[name] = "unavailable"
            notes[name] = UNAVAILABLE_NOTE
    return status, notes
