"""Monte Carlo validation of the fusion block with the bundled sensor grades.

One *condition* is a gyro grade, a sample period ``T0`` and a constant true
rate ``w``.  For each, ``n`` independent runs are simulated (every sample
is its own run, so the run-constant biases, scale factors and clock errors
are drawn afresh, as the error laws assume):

* encoder: two consecutive angles at a uniformly random angle of the
  circle, true period ``T0 (1 + delta)``; random error from the grade's
  angle-dependent law (:meth:`AngularLaw.transform`), quantised;
* gyro: ``M_g w + b_g + zeta``;
* tangential accelerometer: the table started from rest (``w0 = 0``
  known exactly) ``tau`` seconds ago; the sum of its ``tau/T0`` readings
  is drawn directly (bias times count plus a normal of variance count
  times ``sigma_n^2``);
* centripetal accelerometer: ``M_c K_c r w^2 / g + b_c + zeta``.

These are the per-run draws and sensor equations of
:mod:`ratetable.sensors.model` (the ones ``SensorRun`` and the FMU use),
applied to arrays of runs: the standard uniforms and normals are drawn here
(many runs at once), the model turns them into parameters and readings.
The per-sensor estimators (:mod:`ratetable.estimators`) turn readings into
rates and state the laws for the condition (the true, i.e. commanded,
rate); samples are grouped by the encoder's angle sectors (the encoder law
depends on the angle) and fused by LSQ, ML and PM.  The centripetal
estimate enters only where its linearised law is valid
(:meth:`CentripetalRate.min_rate`).

Figures per condition: RMSE of each single sensor (the centripetal one of
``|w|``), of LSQ, ML and PM, the Cramér-Rao bound (root mean of the
per-sample bound over the angle groups) and the RMSE ratios ML/LSQ, ML/PM,
PM/LSQ with their Monte Carlo standard errors (delta method on the paired
squared errors: the same samples feed every estimator).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ratetable.errors import ConfigError
from ratetable.defaults import VALIDATION as V
from ratetable.estimators import ROLE_ESTIMATES, CentripetalRate, EncoderRate, GyroRate, TangentialRate
from ratetable.fusion import METHODS
from ratetable.fusion.bounds import crlb
from ratetable.fusion.model import SensorModel
from ratetable.sensors import SensorSuite, get_grade
from ratetable.sensors import model as SM
from ratetable.units import DEG

__all__ = ["Condition", "ConditionResult", "simulate", "run_condition", "rmse_ratio", "DEFAULT_RATES_DPS",
           "DEFAULT_GYROS", "DEFAULT_T0S", "SENSORS", "METHODS"]

#: True rates of the default study [deg/s].
DEFAULT_RATES_DPS = V["rates_dps"]
#: Gyro grades of the default study.
DEFAULT_GYROS = V["gyros"]
#: Sample periods of the default study [s].
DEFAULT_T0S = V["T0s"]
#: Rate estimates, in column order (the FMU's four sensors).
SENSORS = tuple(ROLE_ESTIMATES.values())


@dataclass(frozen=True)
class Condition:
    """One condition of the study.

    Parameters
    ----------
    gyro : str
        Gyro grade name (``ratetable.sensors.GRADES``).
    T0 : float
        Sample period [s].
    w : float
        True rate [rad/s].
    tau : float
        Time since the tangential integration started from rest [s].
    r : float
        Accelerometer radius [m].
    clk_bound : float
        Bound of the reference clock's relative error [1].
    """

    gyro: str
    T0: float
    w: float
    tau: float = V["tau"]
    r: float = V["r"]
    clk_bound: float = V["clk_bound"]

    def __post_init__(self) -> None:
        for name in ("T0", "tau", "r"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"Condition.{name} must be > 0, got {v!r}")
        if self.tau < self.T0:
            raise ConfigError(f"Condition.tau ({self.tau}) must be at least one sample period ({self.T0})")

    def suite(self) -> SensorSuite:
        return SensorSuite(gyro=get_grade(self.gyro), T0=self.T0)


@dataclass
class ConditionResult:
    """Figures of one condition (RMSE in rad/s).

    Attributes
    ----------
    rmse : dict
        Per single sensor (``SENSORS``; NaN where not usable) and per method.
    crlb : float
        Cramér-Rao bound on the fused standard deviation [rad/s].
    ratios : dict
        ``"ml/lsq"``, ``"ml/pm"``, ``"pm/lsq"`` -> (ratio, standard error).
    n : int
        Samples fused.
    centripetal_used : bool
        Whether the centripetal estimate was valid (and fused).
    """

    condition: Condition
    rmse: dict
    crlb: float
    ratios: dict
    n: int
    centripetal_used: bool
    errors: dict = field(default_factory=dict, repr=False)


def rmse_ratio(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """``RMSE(a)/RMSE(b)`` of paired errors and its standard error (delta method).

    ln R = (ln A - ln B)/2,  A = mean(a^2), B = mean(b^2);
    Var(ln R) = [Var(a^2)/A^2 + Var(b^2)/B^2 - 2 Cov(a^2, b^2)/(A B)] / (4 n)
    """
    a2, b2 = np.asarray(a) ** 2, np.asarray(b) ** 2
    n = a2.size
    A, B = a2.mean(), b2.mean()
    c = np.cov(a2, b2)
    var = (c[0, 0] / A**2 + c[1, 1] / B**2 - 2.0 * c[0, 1] / (A * B)) / (4.0 * n)
    r = math.sqrt(A / B)
    return r, r * math.sqrt(max(var, 0.0))


def simulate(cond: Condition, n: int, rng: np.random.Generator) -> dict:
    """Readings of ``n`` independent runs at condition ``cond``.

    Returns a dict with ``enc_prev``, ``enc`` [rad] (angle readings),
    ``phi_prev``, ``phi`` (true angles), ``gyro_w`` [rad/s], ``acc_t_sum``
    [g] (sum of the tangential readings since rest), ``acc_c`` [g].
    """
    suite = cond.suite()
    T0, w, r = cond.T0, cond.w, cond.r
    g, at, ac, enc = suite.gyro, suite.acc_t, suite.acc_c, suite.encoder
    u = lambda: rng.uniform(-1.0, 1.0, n)  # noqa: E731
    delta = cond.clk_bound * u()  # clock: true period T0 (1 + delta)
    # encoder: enc_phi = Q(phi + dA0(phi) + e), e ~ law(phi)
    phi_prev = rng.uniform(0.0, 2.0 * math.pi, n)
    phi = phi_prev + w * T0 * (1.0 + delta)
    out = {"phi_prev": phi_prev, "phi": phi}
    for key, ph in (("enc_prev", phi_prev), ("enc", phi)):
        out[key] = SM.encoder_reading(enc, ph, enc.random_law.transform(ph, rng.random(n), rng.standard_normal(n)))
    # gyro_w = M_g cos(mis_g) w + b_g + n_gyro (draws in the order M, mis, b)
    pg = SM.gyro_params(g, M=u(), mis=u(), b=u())
    out["gyro_w"] = SM.gyro_reading(pg, w, g.noise_sigma(T0) * rng.standard_normal(n))
    # acc_t: the sum of k readings M K r a_j / g + b + noise, sum_j a_j T0 (1 + delta) = w - 0: one reading of
    # a sensor with k times the bias bound and sqrt(k) times the noise, at acceleration w / (T0 (1 + delta))
    k = max(1, int(round(cond.tau / T0)))
    pt = SM.accelerometer_params(dataclasses.replace(at, bias_bound=k * at.bias_bound), M=u(), K=u(), b=u())
    out["acc_t_sum"] = SM.tangential_reading(pt, r, w / (T0 * (1.0 + delta)),
                                             math.sqrt(k) * at.noise_sigma(T0) * rng.standard_normal(n))
    # acc_c = M_c K_c r w^2 / g + b_c + n_ac
    pc = SM.accelerometer_params(ac, M=u(), K=u(), b=u())
    out["acc_c"] = SM.centripetal_reading(pc, r, w, ac.noise_sigma(T0) * rng.standard_normal(n))
    out["k_t"] = k
    return out


def run_condition(cond: Condition, n: int, rng: np.random.Generator, methods=None) -> ConditionResult:
    """Simulate, estimate per sensor, fuse by every method; figures of one condition."""
    methods = METHODS if methods is None else methods
    suite = cond.suite()
    sim = simulate(cond, n, rng)
    T0, w = cond.T0, cond.w
    est_e = EncoderRate(suite.encoder, T0, clk_bound=cond.clk_bound)
    est_g = GyroRate(suite.gyro, T0)
    est_t = TangentialRate(suite.acc_t, T0, cond.r, clk_bound=cond.clk_bound)
    est_c = CentripetalRate(suite.acc_c, T0, cond.r)
    k = sim["k_t"]
    y = {
        "encoder": est_e.rate(sim["enc_prev"], sim["enc"]),
        "gyro": est_g.rate(sim["gyro_w"]),
        "tangential": est_t.c * T0 * sim["acc_t_sum"],  # w_t = w0 + c T0 sum acc_t, w0 = 0
        "centripetal": est_c.rate(sim["acc_c"]),
    }
    truth = {"encoder": w, "gyro": w, "tangential": w, "centripetal": abs(w)}
    use_c = abs(w) >= est_c.min_rate()
    base = {
        "gyro": SensorModel("gyro", est_g.law(w)),
        "tangential": SensorModel("tangential", est_t.law(k * T0, w)),
    }
    if use_c:
        base["centripetal"] = SensorModel("centripetal", est_c.law(w), kind="magnitude")
    names = ["encoder"] + list(base)
    # the encoder's law depends on the angle: group samples by sector pair
    law_idx = suite.encoder.random_law.index
    key = law_idx(sim["phi_prev"]) * 64 + law_idx(sim["phi"])
    fused = {m: np.full(n, np.nan) for m in methods}
    info_inv = 0.0
    Y = np.column_stack([y[nm] for nm in names])
    for kv in np.unique(key):
        idx = np.flatnonzero(key == kv)
        i0 = idx[0]
        enc_law = est_e.law(sim["phi_prev"][i0], sim["phi"][i0], w)
        sensors = [SensorModel("encoder", enc_law)] + [base[nm] for nm in names[1:]]
        for m, cls in methods.items():
            fused[m][idx] = cls(sensors).fuse(Y[idx]).w
        info_inv += idx.size / n * crlb([s.law for s in sensors]) ** 2
    errors = {nm: y[nm] - truth[nm] for nm in SENSORS}
    if not use_c:
        errors["centripetal"] = np.full(n, np.nan)
    errors.update({m: fused[m] - w for m in methods})
    ok = np.all(np.isfinite(np.column_stack([errors[m] for m in methods])), axis=1)
    rmse = {nm: float(np.sqrt(np.mean(e[ok] ** 2))) if np.all(np.isfinite(e[ok])) else math.nan
            for nm, e in errors.items()}
    ratios = {}
    for a, b in (("ml", "lsq"), ("ml", "pm"), ("pm", "lsq")):
        if a in methods and b in methods:
            ratios[f"{a}/{b}"] = rmse_ratio(errors[a][ok], errors[b][ok])
    return ConditionResult(cond, rmse, math.sqrt(info_inv), ratios, int(ok.sum()), use_c, errors)
