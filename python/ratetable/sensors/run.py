"""Virtual sensors: per-run draws and per-step noise inputs of the FMU.

One :class:`SensorRun` is one run of the table.  Seeded with a
``numpy.random.SeedSequence`` (or an int), it gives

- ``params``: the FMU parameters drawn once per run (biases uniform on
  ``[-d, d]``, scale factors ``1 + dM``, misalignment, mounting
  coefficients) plus the encoder's systematic harmonics;
- ``noise(k, phi)``: the noise inputs ``n_enc, n_gyro, n_at, n_ac`` of step
  ``k`` at true angle ``phi`` (a gyro's or accelerometer's noise: white
  noise plus, with ``SensorSuite.long_time``, its bias instability and rate
  random walk, :mod:`ratetable.sensors.long_time`);
- ``noise_batch(n_steps, start, phi)``: the same for a whole span of steps,
  vectorised.

Reproducibility: each sensor gets its own child seed sequence, keyed by the
sensor's role name (not by spawn order), and its noise is generated in
blocks of ``BLOCK`` steps, each block from its own child sequence.  So the
noise of step ``k`` depends only on (seed, sensor role, k): the same whether
fetched one step at a time or in batches, in any order, and whatever other
consumers of randomness exist or which other sensors are fitted.  The
long-time terms have their own child sequence per sensor (the white
noise's draws do not change with them).
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ratetable.errors import ConfigError
from ratetable.sensors import model as M
from ratetable.sensors.long_time import LongTimeNoise
from ratetable.sensors.model import KINDS, NOISE_INPUTS, ROLES, dA0
from ratetable.sensors.grades import (
    ENCODER_03,
    NAV_FOG,
    SERVO_ACCELEROMETER,
    AccelerometerGrade,
    EncoderGrade,
    GyroGrade,
)

__all__ = ["SensorSuite", "SensorSpec", "SensorRun", "ExtraSensors", "dA0", "BLOCK", "NOISE_INPUTS", "ROLES"]

#: Steps per noise block.
BLOCK = 8192


@dataclass(frozen=True)
class SensorSuite:
    """The sensors on the platform and the sample period.

    Parameters
    ----------
    gyro : GyroGrade
    acc_t, acc_c : AccelerometerGrade
        Tangential and centripetal accelerometers.
    encoder : EncoderGrade
        The table FMU's four sensors (``ROLES``).
    T0 : float
        Sample (step) period [s]; sets the per-sample noise std.
    extra : sequence of SensorSpec
        Sensors the FMU does not have (a second gyro): their readings come
        from this Python model on the true motion (:class:`ExtraSensors`).
    long_time : bool
        Add the gyros' and accelerometers' long-time terms (bias instability,
        rate random walk: :mod:`ratetable.sensors.long_time`) to their white
        noise; False: white noise only (the draws before these terms existed).
    """

    gyro: GyroGrade = NAV_FOG
    acc_t: AccelerometerGrade = SERVO_ACCELEROMETER
    acc_c: AccelerometerGrade = SERVO_ACCELEROMETER
    encoder: EncoderGrade = ENCODER_03
    T0: float = 1e-3
    extra: tuple = ()
    long_time: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.T0) and self.T0 > 0):
            raise ConfigError(f"SensorSuite.T0 must be > 0 [s], got {self.T0!r}")
        object.__setattr__(self, "extra", tuple(self.extra))
        seen = set(ROLES) | set(KINDS)
        for spec in self.extra:
            if not isinstance(spec, SensorSpec):
                raise ConfigError(f"SensorSuite.extra holds SensorSpec, got {spec!r}")
            if spec.name in seen:
                raise ConfigError(f"extra sensor name {spec.name!r} is taken (by the FMU's sensors, a sensor kind "
                                  f"or another extra sensor)")
            seen.add(spec.name)

    def grade(self, name: str):
        """Grade of the sensor ``name`` (a role or an extra sensor)."""
        if name in ROLES:
            return getattr(self, name)
        for spec in self.extra:
            if spec.name == name:
                return spec.grade
        raise ConfigError(f"no sensor {name!r} in the suite (sensors: {', '.join(self.names())})")

    def names(self) -> tuple:
        """Sensor names: the FMU's roles, then the extra sensors."""
        return tuple(ROLES) + tuple(s.name for s in self.extra)

    def error_laws(self) -> dict[str, object]:
        """Per-reading error laws: gyro [rad/s], acc_t/acc_c [g], encoder angle [rad]."""
        return {
            "gyro": self.gyro.error_law(self.T0),
            "acc_t": self.acc_t.error_law(self.T0),
            "acc_c": self.acc_c.error_law(self.T0),
            "encoder": self.encoder.error_law(),
        }


_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class SensorSpec:
    """A sensor the table FMU does not have: name, kind (:data:`ratetable.sensors.model.KINDS`) and grade.

    Its reading is the frame channel ``name + KINDS[kind].suffix`` (``gyro2`` -> ``gyro2_w``); its
    random draws are keyed by ``name`` (adding it changes no other sensor's draws).
    """

    name: str
    kind: str
    grade: object

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and _NAME_RE.match(self.name)):
            raise ConfigError(f"sensor name must be letters, digits and '_' (starting with a letter), "
                              f"got {self.name!r}")
        if self.kind not in KINDS:
            raise ConfigError(f"sensor {self.name!r}: kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        want = KINDS[self.kind].grade
        if type(self.grade).__name__ != want:
            raise ConfigError(f"sensor {self.name!r} of kind {self.kind!r} needs a {want}, got "
                              f"{type(self.grade).__name__} {getattr(self.grade, 'name', self.grade)!r}")

    @property
    def channel(self) -> str:
        """Frame channel of its reading."""
        return self.name + KINDS[self.kind].suffix


def _child(parent: np.random.SeedSequence, *key: int) -> np.random.SeedSequence:
    # A child sequence addressed by key, independent of spawn order.
    return np.random.SeedSequence(parent.entropy, spawn_key=tuple(parent.spawn_key) + tuple(key))


def _role_key(role: str) -> int:
    return zlib.crc32(role.encode("ascii"))


class _Stream:
    """Block-addressed standard draws of one sensor (normals, and uniforms for the encoder)."""

    def __init__(self, seq: np.random.SeedSequence, uniforms: bool) -> None:
        self._seq = seq
        self._uniforms = uniforms
        self._cache: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}

    def _block(self, b: int):
        blk = self._cache.get(b)
        if blk is None:
            gen = np.random.default_rng(_child(self._seq, 1, b))
            z = gen.standard_normal(BLOCK)
            u = gen.random(BLOCK) if self._uniforms else None
            if len(self._cache) >= 4:  # keep a few blocks: sequential stepping and short look-backs
                self._cache.pop(next(iter(self._cache)))
            blk = self._cache[b] = (z, u)
        return blk

    def get(self, start: int, n: int):
        """Draws of steps [start, start + n)."""
        if start < 0 or n < 0:
            raise ConfigError(f"step range must be non-negative, got start={start}, n={n}")
        b0, b1 = start // BLOCK, (start + n - 1) // BLOCK if n else start // BLOCK
        blocks = [self._block(b) for b in range(b0, b1 + 1)]
        lo = start - b0 * BLOCK
        z = np.concatenate([blk[0] for blk in blocks])[lo : lo + n]
        u = np.concatenate([blk[1] for blk in blocks])[lo : lo + n] if self._uniforms else None
        return z, u

    def one(self, k: int):
        z, u = self._block(k // BLOCK)
        i = k % BLOCK
        return z[i], (u[i] if u is not None else None)


@dataclass
class SensorRun:
    """One run's virtual sensor errors.

    Parameters
    ----------
    suite : SensorSuite
        Sensor grades and sample period.
    seed : int, SeedSequence or None
        Root of the run's randomness (None: fresh entropy, recorded in
        ``seed_entropy`` so the run can be replayed).

    Attributes
    ----------
    params : dict[str, float]
        FMU parameter values for the run: ``b_g, M_g, mis_g, b_t, M_t, K_t,
        b_c, M_c, K_c`` and ``enc_A[k], enc_B[k]`` (k = 1..4).
    """

    suite: SensorSuite = field(default_factory=SensorSuite)
    seed: int | np.random.SeedSequence | None = 0
    params: dict[str, float] = field(init=False)

    def __post_init__(self) -> None:
        root = self.seed if isinstance(self.seed, np.random.SeedSequence) else np.random.SeedSequence(self.seed)
        self._root = root
        self.seed_entropy = root.entropy
        s = self.suite
        # one child sequence per sensor, keyed by its name (roles, then extra sensors)
        kinds = {r: v[0] for r, v in ROLES.items()} | {e.name: e.kind for e in s.extra}
        seqs = {r: _child(root, _role_key(r)) for r in kinds}
        self._streams = {r: _Stream(seqs[r], uniforms=(kd == "encoder")) for r, kd in kinds.items()}
        draws = {r: self._draw(kd, s.grade(r), seqs[r]) for r, kd in kinds.items()}
        p: dict[str, float] = {}
        for role, (kind, _, _, sfx) in ROLES.items():
            p.update({f"{k}_{sfx}": v for k, v in draws[role].items()})
        for k in range(4):
            p[f"enc_A[{k + 1}]"] = s.encoder.harmonics_A[k]
            p[f"enc_B[{k + 1}]"] = s.encoder.harmonics_B[k]
        self.params = p
        #: per-run draws of the extra sensors: name -> {"b", "M", ...} (not FMU parameters)
        self.extra_params = {e.name: draws[e.name] for e in s.extra}
        self._sig = {r: s.grade(r).noise_sigma(s.T0) for r, kd in kinds.items() if kd != "encoder"}
        self._sig_g, self._sig_t, self._sig_c = self._sig["gyro"], self._sig["acc_t"], self._sig["acc_c"]
        # bias instability + rate random walk per gyro/accelerometer (none: absent or switched off)
        self._long = {}
        if s.long_time:
            for r in self._sig:
                g = s.grade(r)
                lt = LongTimeNoise(g.bias_instability, g.rrw, g.flicker_taus, s.T0, _child(seqs[r], 2))
                if lt:
                    self._long[r] = lt

    @staticmethod
    def _draw(kind: str, grade, seq) -> dict[str, float]:
        # per-run draws u ~ U[-1, 1] from the sensor's own "params" child, in the order b, M, (mis | K)
        if kind == "encoder":
            return {}
        g = np.random.default_rng(_child(seq, 0))
        if kind == "gyro":
            d = M.gyro_params(grade, b=g.uniform(-1, 1), M=g.uniform(-1, 1), mis=g.uniform(-1, 1))
        else:
            d = M.accelerometer_params(grade, b=g.uniform(-1, 1), M=g.uniform(-1, 1), K=g.uniform(-1, 1))
        return {k: float(v) for k, v in d.items()}

    # ------------------------------------------------------------ encoder
    def encoder_noise(self, steps: ArrayLike | int, phi: ArrayLike, sensor: str = "encoder") -> np.ndarray | float:
        """``n_enc`` [rad] for step index(es) ``steps`` at true angle(s) ``phi`` (of encoder ``sensor``).

        n_enc = Q(phi + dA0(phi) + e) - phi - dA0(phi),  e ~ law(phi),
        Q rounding to the encoder quantum; so that the FMU's
        ``enc_phi = phi + dA0(phi) + n_enc`` is the quantised reading
        (:func:`ratetable.sensors.model.encoder_noise`).
        """
        enc = self.suite.grade(sensor)
        st = self._streams[sensor]
        if np.ndim(steps) == 0:
            z, u = st.one(int(steps))
        else:
            ks = np.asarray(steps, dtype=np.int64)
            if ks.size and np.all(np.diff(ks) == 1):
                z, u = st.get(int(ks[0]), ks.size)
            else:
                zu = [st.one(int(k)) for k in ks]
                z, u = np.array([a for a, _ in zu]), np.array([b for _, b in zu])
        phi_a = np.asarray(phi, dtype=float)
        e = M.encoder_noise(enc, phi_a, enc.random_law.transform(phi_a, u, z))
        return float(e) if np.ndim(e) == 0 else e

    def noise_of(self, sensor: str, n_steps: int, start: int = 0) -> np.ndarray:
        """Per-sample noise [reading unit] of a gyro or accelerometer ``sensor``, steps ``start ..``.

        White noise ``sigma z``, plus the long-time terms when the suite has them on.
        """
        white = self._sig[sensor] * self._streams[sensor].get(start, int(n_steps))[0]
        lt = self._long.get(sensor)
        return white if lt is None else white + lt.get(start, int(n_steps))

    def bias_of(self, sensor: str, n_steps: int, start: int = 0) -> np.ndarray:
        """The true additive bias [reading unit] of a gyro or accelerometer ``sensor``, steps ``start ..``.

        The run's draw ``b`` (the FMU's ``b_g``, ``b_t``, ``b_c``; an extra sensor's own) plus the
        long-time terms (bias instability, rate random walk) when the suite has them on: the bias a
        long-time estimator tracks, the reading minus ``M cos(mis) w`` (or ``M K r a / g``...) minus
        the white noise.  Shape (n_steps,).
        """
        if sensor in self._sig:
            b = (self.params[f"b_{ROLES[sensor][3]}"] if sensor in ROLES else self.extra_params[sensor]["b"])
        else:
            raise ConfigError(f"bias_of: {sensor!r} is not a gyro or accelerometer of the suite; "
                              f"those are {', '.join(self._sig)}")
        out = np.full(int(n_steps), float(b))
        lt = self._long.get(sensor)
        return out if lt is None else out + lt.get(start, int(n_steps))

    def _noise_one(self, sensor: str, k: int) -> float:
        # noise_of at one step, the same value (the same float operations)
        white = float(self._sig[sensor] * self._streams[sensor].one(k)[0])
        lt = self._long.get(sensor)
        return white if lt is None else white + lt.one(k)

    # ------------------------------------------------------------ all inputs
    def noise(self, k: int, phi: float) -> dict[str, float]:
        """Noise inputs of step ``k`` at true angle ``phi`` [rad]."""
        k = int(k)
        if k < 0:
            raise ConfigError(f"step index must be >= 0, got {k}")
        return {
            "n_enc": self.encoder_noise(k, phi),
            "n_gyro": self._noise_one("gyro", k),
            "n_at": self._noise_one("acc_t", k),
            "n_ac": self._noise_one("acc_c", k),
        }

    def noise_batch(self, n_steps: int, start: int = 0, phi: ArrayLike | None = None) -> dict[str, np.ndarray]:
        """Noise inputs of steps ``start .. start + n_steps - 1``, shape (n_steps,) each.

        ``phi`` (true angles, shape (n_steps,) or scalar) is needed for
        ``n_enc``; without it ``n_enc`` is omitted (fetch it per step with
        :meth:`encoder_noise` once the angle is known, e.g. in closed loop).
        """
        n = int(n_steps)
        out = {ROLES[r][2]: self.noise_of(r, n, start) for r in ("gyro", "acc_t", "acc_c")}
        if phi is not None:
            phi_a = np.broadcast_to(np.asarray(phi, dtype=float), (n,))
            out = {"n_enc": self.encoder_noise(np.arange(start, start + n), phi_a), **out}
        return out

    def readings(self, phi: ArrayLike, w: ArrayLike, a: ArrayLike, r: float, start: int = 0) -> dict[str, np.ndarray]:
        """Sensor readings for a given true motion, with the FMU's sensor equations.

        For open-loop studies without the FMU: the equations of
        :mod:`ratetable.sensors.model` applied to arrays of true angle
        ``phi`` [rad], rate ``w`` [rad/s], acceleration ``a`` [rad/s^2] at
        radius ``r`` [m], steps ``start ..``; the FMU's four readings, then
        the extra sensors' (``SensorSpec.channel``).
        """
        phi, w, a = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (phi, w, a)))
        n = phi.size
        nz = self.noise_batch(n, start, phi.ravel())
        p, sh = self.params, phi.shape
        role = {r_: {k: p[f"{k}_{ROLES[r_][3]}"] for k in ("b", "M", "mis", "K") if f"{k}_{ROLES[r_][3]}" in p}
                for r_ in ("gyro", "acc_t", "acc_c")}
        out = {
            # enc_phi = phi + dA0(phi) + n_enc (the FMU's equation; n_enc quantises it)
            "enc_phi": phi + dA0(phi, self.suite.encoder.harmonics_A, self.suite.encoder.harmonics_B)
            + nz["n_enc"].reshape(sh),
            "gyro_w": M.gyro_reading(role["gyro"], w, nz["n_gyro"].reshape(sh)),
            "acc_t": M.tangential_reading(role["acc_t"], r, a, nz["n_at"].reshape(sh)),
            "acc_c": M.centripetal_reading(role["acc_c"], r, w, nz["n_ac"].reshape(sh)),
        }
        truth = {"phi": phi, "w": w, "a": a}
        for spec in self.suite.extra:
            out[spec.channel] = _reading(spec, self.extra_params[spec.name], truth[KINDS[spec.kind].truth], r,
                                         self._extra_noise(spec, n, start, phi.ravel()).reshape(sh))
        return out

    def _extra_noise(self, spec, n: int, start: int, phi) -> np.ndarray:
        if spec.kind == "encoder":
            st = self._streams[spec.name]
            z, u = st.get(start, n)
            return spec.grade.random_law.transform(phi, u, z)  # the random error e, quantised in _reading
        return self.noise_of(spec.name, n, start)


def _reading(spec, p, x, r: float, n):
    """Reading of an extra sensor of ``spec.kind`` from its truth ``x`` and noise (or random error) ``n``."""
    kind = spec.kind
    if kind == "gyro":
        return M.gyro_reading(p, x, n)
    if kind == "tangential":
        return M.tangential_reading(p, r, x, n)
    if kind == "centripetal":
        return M.centripetal_reading(p, r, x, n)
    return M.encoder_reading(spec.grade, x, n)


@dataclass(frozen=True)
class _Fitted:
    """A sensor ExtraSensors computes: its name (the key of its draws), kind, grade and reading channel."""

    name: str
    kind: str
    grade: object
    channel: str


class ExtraSensors:
    """Readings of sensors from the true motion, one sample at a time, with the Python sensor model.

    What a table source that has the true motion but not these sensors adds
    to each frame: the suite's extra sensors (the FMU has one gyro) and,
    with ``roles=True``, the FMU's four sensors too (a *plant-only* FMU: a
    user's table model without ratetable's sensors; readings ``enc_phi``,
    ``gyro_w``, ``acc_t``, ``acc_c`` as the FMU would give them).  The same
    draws and equations as :meth:`SensorRun.readings` (the noise held
    ``BLOCK`` samples at a time, so memory does not grow with the run).

    Parameters
    ----------
    run : SensorRun
    n : int
        Samples of the run.
    r : float
        Accelerometer radius [m].
    ideal : bool
        No errors: unit scale factors, no bias, misalignment or noise (an
        extra encoder still quantises; the roles' encoder reads ``phi``
        exactly, as the FMU's ideal encoder does).
    roles : bool
        Also compute the four sensors of :data:`ROLES` (before the extra ones).
    """

    def __init__(self, run: SensorRun, n: int, r: float, ideal: bool = False, roles: bool = False) -> None:
        suite = run.suite
        role_specs = [_Fitted(role, kind, suite.grade(role), out) for role, (kind, out, _, _) in ROLES.items()] \
            if roles else []
        self.specs = tuple(role_specs) + tuple(_Fitted(e.name, e.kind, e.grade, e.channel) for e in suite.extra)
        self.channels = tuple(s.channel for s in self.specs)
        self.r = float(r)
        self._ideal = bool(ideal)
        if any(s.kind in ("tangential", "centripetal") for s in self.specs) and not (math.isfinite(self.r)
                                                                                   and self.r > 0):
            raise ConfigError(f"accelerometers computed from the true motion need the radius r > 0 [m], got {r!r}")
        none = {"b": 0.0, "M": 1.0, "mis": 0.0, "K": 1.0}
        p_role = {role: {k: run.params[f"{k}_{sfx}"] for k in none if f"{k}_{sfx}" in run.params}
                  for role, (_, _, _, sfx) in ROLES.items()}
        drawn = {**p_role, **run.extra_params}
        self._p = [{k: none[k] for k in drawn[s.name]} if ideal else drawn[s.name] for s in self.specs]
        self._truth = [("phi", "w", "a").index(KINDS[s.kind].truth) for s in self.specs]
        self._exact = [ideal and s.name in ROLES and s.kind == "encoder" for s in self.specs]
        self._run, self._len = run, int(n)
        self._c0 = self._c1 = 0  # samples [c0, c1) of the noise held (BLOCK at a time: memory flat)
        self._chunk(0)

    def _chunk(self, k: int) -> None:
        c0 = (k // BLOCK) * BLOCK
        m = max(0, min(BLOCK, self._len - c0))
        self._enc, self._n = {}, []
        for s in self.specs:
            if s.kind == "encoder":
                z, u = self._run._streams[s.name].get(c0, m)
                self._enc[s.name] = (z, u)
                self._n.append(None)
            else:
                self._n.append([0.0] * m if self._ideal else self._run.noise_of(s.name, m, c0).tolist())
        self._c0, self._c1 = c0, c0 + m

    def readings(self, k: int, phi: float, w: float, a: float) -> list[float]:
        """Readings of sample ``k`` at true angle ``phi`` [rad], rate ``w`` [rad/s], acceleration ``a``."""
        if not self._c0 <= k < self._c1:
            self._chunk(k)
        truth = (phi, w, a)
        out = []
        i = k - self._c0
        for spec, p, j, nz, exact in zip(self.specs, self._p, self._truth, self._n, self._exact):
            if exact:
                out.append(float(phi))
            elif nz is None:
                z, u = self._enc[spec.name]
                e = 0.0 if self._ideal else float(spec.grade.random_law.transform(np.asarray(phi), u[i], z[i]))
                out.append(float(M.encoder_reading(spec.grade, phi, e)))
            else:
                out.append(float(_reading(spec, p, truth[j], self.r, nz[i])))
        return out
