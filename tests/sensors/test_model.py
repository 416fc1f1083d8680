"""The Python sensor model (ratetable.sensors.model) equals the Modelica sensor models inside the FMU.

The FMU computes its readings from its true motion, the per-run parameter
draws (FMU parameters) and the noise inputs of each sample; the recording
keeps all three.  The Python equations applied to the recorded truth, the
same draws and the same noise must give the FMU's readings to rounding
(the FMU's C code orders the products its own way: relative 1e-12, and for
the angle 1e-12 rad absolute).  Then the extra sensors a table source adds
(a second gyro, accelerometers, an encoder the FMU does not have), read one
sample at a time from the FMU's truth in the loop, equal
``SensorRun.readings`` on the recorded truth (the vectorised form of the
same draws and equations).
"""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.loop import ConstantVoltage, LoopRunner
from ratetable.plant import Plant
from ratetable.sensors import ENCODER_03, NAV_FOG, SERVO_ACCELEROMETER, TACTICAL_GYRO, SensorRun, SensorSpec, SensorSuite
from ratetable.sensors import model as M
from ratetable.source.fmu_table import ExtraReadings, FmuTable
from ratetable.source.noise import SensorNoise

DT = 1e-3
SEED = 7


@pytest.fixture(scope="module")
def run(table_fmu):
    extra = (SensorSpec("gyro2", "gyro", TACTICAL_GYRO), SensorSpec("acc2", "tangential", SERVO_ACCELEROMETER),
             SensorSpec("acc3", "centripetal", SERVO_ACCELEROMETER), SensorSpec("enc2", "encoder", ENCODER_03))
    suite = SensorSuite(gyro=NAV_FOG, T0=DT, extra=extra)
    with Plant(table_fmu) as p:
        table = FmuTable(p, noise=SensorNoise(suite, seed=SEED), extra=ExtraReadings(suite, seed=SEED))
        rec = LoopRunner(table, ConstantVoltage(lambda t: 20.0 if t < 0.2 else -5.0, DT)).run(0.4)
        r = p.parameters["r"]
    return suite, rec, r


def test_python_equations_equal_the_fmu_sensors(run):
    suite, rec, r = run
    sr = SensorRun(suite, seed=SEED)
    p = sr.params
    role = lambda s: {k: p[f"{k}_{s}"] for k in ("b", "M", "mis", "K") if f"{k}_{s}" in p}  # noqa: E731
    phi, w, a = rec["phi"], rec["w"], rec["a"]
    assert np.ptp(w) > 0.1 and np.ptp(a) > 1.0  # the table moves: every term of the equations matters
    enc = suite.encoder
    np.testing.assert_allclose(rec["enc_phi"], phi + M.dA0(phi, enc.harmonics_A, enc.harmonics_B) + rec["n_enc"],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec["gyro_w"], M.gyro_reading(role("g"), w, rec["n_gyro"]), rtol=1e-12)
    np.testing.assert_allclose(rec["acc_t"], M.tangential_reading(role("t"), r, a, rec["n_at"]), rtol=1e-12)
    np.testing.assert_allclose(rec["acc_c"], M.centripetal_reading(role("c"), r, w, rec["n_ac"]), rtol=1e-12)
    # and the noise the table applied is SensorRun's (draws keyed by seed, role and step)
    nz = sr.noise_batch(len(rec), phi=phi)
    for k in ("n_gyro", "n_at", "n_ac"):
        np.testing.assert_array_equal(rec[k], nz[k])
    np.testing.assert_allclose(rec["n_enc"], nz["n_enc"], rtol=0, atol=1e-15)
    # the scalar dA0 (per step) is the vectorised one
    for x in (0.0, 0.3, 2.0, 5.9):
        assert M.dA0(x, enc.harmonics_A, enc.harmonics_B) == pytest.approx(
            float(M.dA0(np.array(x), enc.harmonics_A, enc.harmonics_B)), rel=1e-14, abs=1e-22)


def test_extra_sensors_in_the_loop_equal_the_vectorised_model(run):
    suite, rec, r = run
    ref = SensorRun(suite, seed=SEED).readings(rec["phi"], rec["w"], rec["a"], r)
    for spec in suite.extra:
        if spec.kind == "encoder":
            np.testing.assert_allclose(rec[spec.channel], ref[spec.channel], rtol=0, atol=1e-15)
        else:
            np.testing.assert_allclose(rec[spec.channel], ref[spec.channel], rtol=1e-14)
    # its own draws: not the FMU gyro's, and the FMU's readings do not change when extras are added
    assert not np.allclose(rec["gyro2_w"] - rec["w"], rec["gyro_w"] - rec["w"])
    base = SensorRun(SensorSuite(gyro=NAV_FOG, T0=DT), seed=SEED)
    assert base.params == SensorRun(suite, seed=SEED).params
