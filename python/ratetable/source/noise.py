"""Virtual-sensor noise for the loop: :class:`ratetable.sensors.SensorRun` as a noise source.

The gyro and accelerometer noise does not depend on the motion and is
fetched for the whole run in one block (``SensorRun.noise_batch``).  The
encoder noise depends on the true angle (sector of its angular law and
quantisation of the reading), so it is produced per step.  Calling
``SensorRun.encoder_noise(k, phi)`` per step costs ~28 us (numpy on scalars),
more than the whole rest of a 1 ms period; :class:`SensorNoise` therefore
evaluates the same model in two parts:

* chunk by chunk (:data:`CHUNK` samples at a time, so memory does not grow
  with the run), for every law index ``i`` of the angular law (default law,
  sector laws), the unquantised errors ``e_i[k]`` of the chunk's steps, by calling
  ``SensorRun.encoder_noise`` vectorised with quantum 0 and an angle inside
  that sector (the draws are keyed by seed, sensor role and step, not by
  grade, so they are the same draws);
* per step, in plain Python floats: the law index of ``phi`` and
  ``n_enc = Q(phi + dA0(phi) + e_i[k]) - phi - dA0(phi)``.

``tests/source/test_noise.py`` checks the result against
``SensorRun.noise(k, phi)`` itself; ``exact=True`` uses that call directly.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from ratetable.errors import ConfigError
from ratetable.sensors.model import encoder_noise

__all__ = ["SensorNoise", "make_suite"]

TWO_PI = 2.0 * math.pi
#: Samples of noise generated and held at a time (memory flat over a run of any length).
CHUNK = 8192


def make_suite(T0: float, gyro: str, acc_t: str, acc_c: str, encoder: str, extra=()):
    """A :class:`ratetable.sensors.SensorSuite` from grade names (ConfigError on a bad name/kind).

    ``extra``: ``(name, kind, grade name)`` of sensors the FMU does not have.
    """
    from ratetable.sensors import KINDS, ROLES, SensorSpec, SensorSuite, get_grade

    def grade(name: str, kind: str, where: str):
        g = get_grade(name)
        want = KINDS[kind].grade
        if type(g).__name__ != want:
            raise ConfigError(f"sensor grade {name!r} is a {type(g).__name__}, not a {want} ({where})")
        return g

    names = {"gyro": gyro, "acc_t": acc_t, "acc_c": acc_c, "encoder": encoder}
    grades = {role: grade(names[role], kind, f"sensors.{role}") for role, (kind, *_) in ROLES.items()}
    specs = tuple(SensorSpec(n, k, grade(g, k, f"sensors.{n}")) for n, k, g in extra)
    return SensorSuite(T0=T0, extra=specs, **grades)


class SensorNoise:
    """Noise source (see :class:`ratetable.source.fmu_table.NoiseSource`) over a SensorRun.

    Parameters
    ----------
    suite : :class:`ratetable.sensors.SensorSuite` (its ``T0`` must equal the loop period).
    seed : seed of the run's draws.
    exact : call ``SensorRun.noise`` per step instead of the fast path.
    """

    per_step = True

    def __init__(self, suite, seed: int, exact: bool = False):
        self.suite = suite
        self.seed = seed
        self.exact = exact
        self.run = None

    def reset(self, n: int, dt: float) -> None:
        from ratetable.sensors import SensorRun, SensorSuite

        if abs(dt - self.suite.T0) > 1e-12 * dt:
            raise ConfigError(f"sensor suite T0 = {self.suite.T0!r} s differs from the loop period {dt!r} s")
        self.run = SensorRun(self.suite, seed=self.seed)
        self._n = int(n)
        enc = self.suite.encoder
        law = enc.random_law
        self._q = float(enc.quantum)
        self._enc = enc
        self._law = law
        self._sectors = [(s.lo, s.hi) for s in law.sectors]
        # unquantised errors per law index, from the same draws
        self._run0 = SensorRun(SensorSuite(T0=self.suite.T0, gyro=self.suite.gyro, acc_t=self.suite.acc_t,
                                           acc_c=self.suite.acc_c, encoder=dataclasses.replace(enc, quantum=0.0),
                                           long_time=False),  # its encoder draws only
                               seed=self.seed)
        # one angle per law index where that law holds: a sector's own edges and midpoint first
        # (a sector narrower than the grid is still found), then a 0.05 deg grid
        grid = np.linspace(0.0, TWO_PI, 7200, endpoint=False)
        own = [np.array([lo, lo + ((hi - lo) % TWO_PI) / 2]) for lo, hi in self._sectors]
        self._phi_i: list[float | None] = []
        for i in range(len(self._sectors) + 1):
            cand = np.concatenate([own[i - 1], grid]) if i else grid
            where = np.flatnonzero(law.index(cand) == i)
            # None: law never selected (sector shadowed by earlier ones)
            self._phi_i.append(float(cand[where[0]]) if where.size else None)
        self._c0 = self._c1 = 0  # samples [c0, c1) cached
        self._chunk(0)

    def _chunk(self, k: int) -> None:
        """Cache the noise of the block of CHUNK samples holding sample ``k`` (memory flat over a run)."""
        c0 = (k // CHUNK) * CHUNK
        m = max(0, min(CHUNK, self._n - c0))
        batch = self.run.noise_batch(m, start=c0)
        # arrays for rows() (a compiled loop), plain lists for sample() (per step)
        self._arrays = [np.asarray(batch[key], dtype=float) for key in ("n_gyro", "n_at", "n_ac")]
        self._g, self._t, self._c = (a.tolist() for a in self._arrays)
        steps = np.arange(c0, c0 + m)
        self._e_arrays = [None if phi is None else np.asarray(self._run0.encoder_noise(steps, np.full(m, phi)),
                                                              dtype=float) for phi in self._phi_i]
        self._e = [None if e is None else e.tolist() for e in self._e_arrays]
        self._c0, self._c1 = c0, c0 + m

    def parameter_names(self) -> tuple[str, ...]:
        """Names of the FMU parameters :meth:`parameters` will set (known before :meth:`reset`)."""
        from ratetable.sensors import SensorRun

        return tuple(SensorRun(self.suite, seed=self.seed).params)

    def parameters(self) -> Mapping[str, float]:
        """The run's FMU parameter draws (biases, scale factors, encoder harmonics)."""
        if self.run is None:
            raise ConfigError("SensorNoise.parameters() before reset()")
        return dict(self.run.params)

    def block(self, start: int, n: int) -> np.ndarray:
        raise ConfigError("SensorNoise is per-step (the encoder noise depends on the angle)")

    def encoder(self, k: int, phi: float) -> float:
        """n_enc [rad] of step ``k`` at true angle ``phi`` [rad]."""
        if not self._c0 <= k < self._c1:
            self._chunk(k)
        e = self._e[self._law.index_of(phi)][k - self._c0]
        q = self._q
        if q <= 0.0:
            return e
        # n_enc = Q(phi + dA0 + e) - (phi + dA0), Q rounding to the quantum (plain floats: fast)
        return encoder_noise(self._enc, phi, e)

    def encoder_model(self) -> dict:
        """What :meth:`sample` computes ``n_enc`` from, for a compiled loop doing the same per step
        (:mod:`ratetable.source.fmu_law`): the angular law's sectors ``[(lo, hi), ...]`` (law index 1..),
        the harmonics ``A``, ``B`` of dA0 and the quantum ``q`` [rad]."""
        enc = self._enc
        return {"sectors": list(self._sectors), "A": list(enc.harmonics_A), "B": list(enc.harmonics_B),
                "q": self._q}

    def rows(self, start: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``start .. start + n - 1`` for a compiled loop: the noise inputs ``(n, 4)`` with ``n_enc``
        NaN (it depends on the angle), and the unquantised encoder errors ``e_i`` of every law index ``i``,
        shape ``(laws, n)`` (NaN for a law no angle selects) -- the values :meth:`sample` uses."""
        out = np.full((n, 4), np.nan)
        e = np.full((len(self._sectors) + 1, n), np.nan)
        k = start
        while k < start + n:
            if not self._c0 <= k < self._c1:
                self._chunk(k)
            a, b = k - self._c0, min(self._c1, start + n) - self._c0
            r = slice(k - start, k - start + b - a)
            for j, col in enumerate(self._arrays, 1):
                out[r, j] = col[a:b]
            for i, ei in enumerate(self._e_arrays):
                if ei is not None:
                    e[i, r] = ei[a:b]
            k += b - a
        return out, e

    def sample(self, k: int, phi: float):
        if self.exact:
            d = self.run.noise(k, phi)
            return d["n_enc"], d["n_gyro"], d["n_at"], d["n_ac"]
        n_enc = self.encoder(k, phi)  # (re)fills the chunk holding k
        j = k - self._c0
        return n_enc, self._g[j], self._t[j], self._c[j]
