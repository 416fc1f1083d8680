"""The per-period source's sensor noise computed in C (``FmuTable`` with :class:`SensorNoise`: ``rt_noise_row``,
law.c's encoder noise from the angle state) against :meth:`SensorNoise.sample` in Python on the recorded true
angle: the same values, bit for bit (the same float operations; law.c's rounding is Python's half to even)."""

from __future__ import annotations

import numpy as np

from ratetable.loop import LoopRunner, PIRateController
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable
from ratetable.source.noise import SensorNoise, make_suite

DT = 1e-3


def test_per_period_noise_in_c_is_the_python_sample(table_fmu):
    suite = make_suite(DT, "tactical-fog", "servo-qa2000", "servo-qa2000", "encoder-0.3as")
    n = 1500
    with FmuTable(Plant(table_fmu), noise=SensorNoise(suite, seed=7)) as table:
        ctrl = PIRateController(lambda t: 0.05 * min(t / 0.5, 1.0), DT, feedback="w")
        rec = LoopRunner(table, ctrl, compiled=False).run(n * DT)
        assert table._nz is not None  # the C path ran
    ref = SensorNoise(suite, seed=7)
    ref.reset(n, DT)
    phi = np.asarray(rec["phi"]).tolist()
    want = np.array([ref.sample(k, phi[k]) for k in range(n)])
    got = np.column_stack([np.asarray(rec[c]) for c in ("n_enc", "n_gyro", "n_at", "n_ac")])
    np.testing.assert_array_equal(got, want)
    assert np.count_nonzero(got[:, 0]) > n // 2  # the encoder noise is there (quantised, angle-dependent)
