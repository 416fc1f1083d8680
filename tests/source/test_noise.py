"""Virtual-sensor noise source of the loop against ratetable.sensors.SensorRun itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.loop import LoopRunner, PIRateController
from ratetable.source.noise import SensorNoise, make_suite
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable
from ratetable.sensors import SensorRun
from ratetable.units import DEG

DT = 1e-3
ORDER = ("n_enc", "n_gyro", "n_at", "n_ac")


def suite():
    return make_suite(DT, "nav-fog", "servo-qa2000", "servo-qa2000", "encoder-0.3as")


def angles(n, seed=0):
    """Angles over several turns, both signs, plus the sector edges of the encoder law exactly."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(-4 * math.pi, 6 * math.pi, n)
    edges = np.array([60, 115, 270, 345, 0, 360]) * DEG
    phi[: 4 * edges.size] = np.concatenate([edges, np.nextafter(edges, -np.inf), edges + 2 * math.pi,
                                            edges - 2 * math.pi])
    return phi


@pytest.mark.parametrize("seed", [0, 7])
def test_fast_path_equals_sensorrun_noise(seed):
    # n spans more than one noise block (sensors.run.BLOCK = 8192 steps)
    n = 9000
    src = SensorNoise(suite(), seed=seed)
    src.reset(n, DT)
    ref = SensorRun(suite(), seed=seed)
    phi = angles(n, seed)
    ks = np.r_[np.arange(0, 300), np.arange(8100, 8300), np.arange(300, n, 37)]
    got = np.array([src.sample(int(k), float(phi[k])) for k in ks])
    want = np.array([[ref.noise(int(k), float(phi[k]))[c] for c in ORDER] for k in ks])
    # same draws, same formula: equal to rounding (a flip of the quantiser would be 1.2e-8 rad)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    assert src.parameters() == ref.params


def test_exact_mode_is_sensorrun_noise():
    n = 500
    src = SensorNoise(suite(), seed=4, exact=True)
    src.reset(n, DT)
    ref = SensorRun(suite(), seed=4)
    phi = angles(n, 1)
    for k in range(0, n, 13):
        d = ref.noise(k, float(phi[k]))
        assert tuple(src.sample(k, float(phi[k]))) == tuple(d[c] for c in ORDER)


def test_seeds_reproducible_and_distinct():
    n = 2000
    phi = angles(n, 2)

    def draw(seed):
        s = SensorNoise(suite(), seed=seed)
        s.reset(n, DT)
        return np.array([s.sample(k, float(phi[k])) for k in range(n)]), s.parameters()

    a, pa = draw(11)
    b, pb = draw(11)
    c, pc = draw(12)
    assert np.array_equal(a, b) and pa == pb
    # another seed: different noise and different per-run draws, same statistics
    assert not np.any(a[:, 1] == c[:, 1])
    assert pa["b_g"] != pc["b_g"]
    sig_g = suite().gyro.noise_sigma(DT)
    # sample std of 2000 normals within 10 % of sigma (5 standard errors: 1/sqrt(2 n) = 1.6 %)
    assert abs(np.std(a[:, 1]) / sig_g - 1) < 0.08
    # a second reset replays the same run
    s = SensorNoise(suite(), seed=11)
    s.reset(n, DT)
    first = [s.sample(k, float(phi[k])) for k in range(50)]
    s.reset(n, DT)
    assert [s.sample(k, float(phi[k])) for k in range(50)] == first


def test_bad_inputs_named():
    with pytest.raises(ConfigError, match="encoder-0.3as.*not a GyroGrade.*sensors.gyro"):
        make_suite(DT, "encoder-0.3as", "servo-qa2000", "servo-qa2000", "encoder-0.3as")
    with pytest.raises(ConfigError, match="unknown sensor grade 'fog'"):
        make_suite(DT, "fog", "servo-qa2000", "servo-qa2000", "encoder-0.3as")
    s = SensorNoise(suite(), seed=0)
    with pytest.raises(ConfigError, match="before reset"):
        s.parameters()
    with pytest.raises(ConfigError, match="differs from the loop period"):
        s.reset(10, 2e-3)
    s.reset(10, DT)
    with pytest.raises(ConfigError, match="per-step"):
        s.block(0, 10)


def test_in_the_loop_fast_equals_exact_and_encoder_is_quantised(table_fmu):
    """Through the FMU: the fast and exact sources give the same run; enc_phi lands on the quantum grid."""
    n = 400
    runs = []
    with Plant(table_fmu) as p:
        for exact in (False, True):
            ctrl = PIRateController(lambda t: 2 * DEG, DT)
            runs.append(LoopRunner(FmuTable(p, noise=SensorNoise(suite(), seed=5, exact=exact)), ctrl, rate=1 / DT).run(n * DT))
    fast, exact = runs
    for c in ("n_enc", "n_gyro", "enc_phi", "gyro_w", "w", "v_cmd"):
        np.testing.assert_allclose(fast[c], exact[c], rtol=0, atol=1e-15, err_msg=c)
    assert fast.meta["parameters"]["b_g"] == SensorRun(suite(), seed=5).params["b_g"]
    q = suite().encoder.quantum
    m = fast["enc_phi"] / q
    # enc_phi = phi + dA0(phi) + n_enc = Q(...): integer multiples of q (|enc_phi| < 1 rad: m < 1e8)
    assert np.max(np.abs(m - np.round(m))) < 1e-4
    assert np.std(fast["enc_phi"] - fast["phi"]) > 0  # the noise is actually applied


def test_narrow_and_shadowed_sectors():
    """A sector narrower than any grid spacing, and one fully shadowed by an earlier sector."""
    from ratetable.sensors import AngularLaw, EncoderGrade, Sector
    from ratetable.stats import Normal

    base = suite().encoder
    law = AngularLaw(default=Normal(0.0, 1e-7), sectors=(
        Sector(1.0, 1.0 + 1e-6, Normal(5e-6, 1e-7)),   # 1 urad wide
        Sector(2.0, 3.0, Normal(-5e-6, 1e-7)),
        Sector(2.2, 2.4, Normal(9e-6, 1e-7)),          # inside the previous one: never selected
    ))
    enc = EncoderGrade("narrow", law, base.harmonics_A, base.harmonics_B, base.quantum)
    s = make_suite(DT, "nav-fog", "servo-qa2000", "servo-qa2000", "encoder-0.3as")
    import dataclasses

    s = dataclasses.replace(s, encoder=enc)
    src = SensorNoise(s, seed=2)
    src.reset(100, DT)
    ref = SensorRun(s, seed=2)
    for k, phi in enumerate([1.0, 1.0 + 5e-7, 0.5, 2.3, 2.9, 1.0 + 2 * math.pi]):
        assert src.sample(k, phi)[0] == pytest.approx(ref.noise(k, phi)["n_enc"], abs=1e-15)
    # the narrow sector's law is the one applied inside it (mean 5 urad, quantum 1.2e-8)
    assert abs(src.sample(0, 1.0)[0] - 5e-6) < 1e-6
