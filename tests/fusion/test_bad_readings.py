"""Missing, non-finite and degraded readings are left out and flagged; an
inconsistent reading is gated and reported, never fused.

The reference for "left out" is the same estimator built without that
sensor: its estimate must be identical.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.fusion import LeastSquaresFusion, MaximumLikelihoodFusion, PosteriorMeanFusion, SensorModel
from ratetable.errors import FusionError
from ratetable.fusion.model import DEGRADED, FLAG_GATED, FLAG_MISSING, FLAG_NO_DATA, GATED, MISSING, USED
from ratetable.stats import Normal, PolyGaussian, UniformNormal

METHODS = (LeastSquaresFusion, MaximumLikelihoodFusion, PosteriorMeanFusion)
LAWS = {"enc": PolyGaussian((0.5, 0.5), (-1.0, 1.0), (0.5, 0.5)), "gyro": UniformNormal(0.5, 0.2),
        "acc": Normal(0.0, 1.0)}


def _sensors(names=tuple(LAWS), degraded=()):
    return [SensorModel(n, LAWS[n], degraded=n in degraded) for n in names]


@pytest.mark.parametrize("cls", METHODS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None])
def test_missing_or_nonfinite_reading_left_out(cls, bad):
    full = cls(_sensors())
    ref = cls(_sensors(("enc", "acc")))
    e = full.update({"enc": 3.1, "gyro": bad, "acc": 2.7})
    r = ref.update({"enc": 3.1, "acc": 2.7})
    assert e.status == {"enc": "used", "gyro": "missing", "acc": "used"}
    assert e.w == pytest.approx(r.w, abs=1e-12)
    assert math.isnan(e.residual["gyro"])
    # absent key = missing too
    assert full.update({"enc": 3.1, "acc": 2.7}).status["gyro"] == "missing"
    # batch: NaN/inf in a column
    if bad is not None:
        y = np.array([[3.1, bad, 2.7], [3.0, 3.2, 2.9]])
        b = full.fuse(y)
        assert b.status[0].tolist() == [USED, MISSING, USED] and b.status[1].tolist() == [USED] * 3
        assert b.w[0] == pytest.approx(r.w, abs=1e-9)
        # the sample's flags say a sensor was left out, the complete sample's do not
        assert b.flags[0] & FLAG_MISSING and not b.flags[1] & FLAG_MISSING
        assert "missing" in b.sample(0).flags
    assert "missing" in e.flags
    assert "missing" not in full.update({"enc": 3.1, "gyro": 3.0, "acc": 2.7}).flags


@pytest.mark.parametrize("cls", METHODS)
def test_degraded_sensor_left_out(cls):
    full = cls(_sensors(degraded=("enc",)))
    ref = cls(_sensors(("gyro", "acc")))
    e = full.update([3.1, 3.0, 2.7])
    assert e.status["enc"] == "degraded"
    assert "missing" not in e.flags  # degraded is the configured state, not a missing reading
    assert e.w == pytest.approx(ref.update([3.0, 2.7]).w, abs=1e-12)
    b = full.fuse(np.array([[3.1, 3.0, 2.7]] * 3))
    assert np.all(b.status[:, 0] == DEGRADED)
    np.testing.assert_allclose(b.w, ref.fuse(np.array([[3.0, 2.7]] * 3)).w, atol=1e-9)


@pytest.mark.parametrize("cls", METHODS)
def test_no_usable_reading_gives_nan_and_flag(cls):
    e = cls(_sensors()).update({"enc": None, "gyro": math.nan})
    assert math.isnan(e.w) and "no_data" in e.flags
    b = cls(_sensors()).fuse(np.full((2, 3), np.nan))
    assert np.all(np.isnan(b.w)) and np.all(b.flags & FLAG_NO_DATA)


@pytest.mark.parametrize("cls", METHODS)
def test_inconsistent_reading_gated_and_reported(cls):
    full = cls(_sensors())
    ref = cls(_sensors(("enc", "gyro")))
    # acc reads 40 sigma away from the two others, which agree
    e = full.update({"enc": 3.1, "gyro": 3.0, "acc": 43.0})
    assert e.status == {"enc": "used", "gyro": "used", "acc": "gated"}
    assert "gated" in e.flags
    assert e.residual["acc"] == pytest.approx(43.0 - e.w)  # reported with its residual
    assert e.w == pytest.approx(ref.update({"enc": 3.1, "gyro": 3.0}).w, abs=1e-12)
    # batch agrees, and a consistent sample in the same batch is not flagged
    b = full.fuse(np.array([[3.1, 3.0, 43.0], [3.1, 3.0, 2.9]]))
    assert b.status[0].tolist() == [USED, USED, GATED] and b.flags[0] & FLAG_GATED
    assert b.status[1].tolist() == [USED] * 3 and not b.flags[1] & FLAG_GATED
    assert b.w[0] == pytest.approx(e.w, abs=1e-9)


@pytest.mark.parametrize("cls", METHODS)
def test_streaming_equals_batch(cls):
    rng = np.random.default_rng(3)
    sensors = _sensors()
    y = np.column_stack([5.0 + LAWS[n].rvs(300, rng) for n in LAWS])
    y[::17, 1] = np.nan
    block = cls(sensors)
    b = block.fuse(y)
    s = np.array([block.update(list(row)).w for row in y])
    np.testing.assert_allclose(s, b.w, rtol=0, atol=1e-7)


@pytest.mark.parametrize("cls", METHODS)
def test_per_sample_scale_equals_scaled_law(cls):
    """A per-sample scale f on a sensor is the law of f*e: same estimate as a block built with law.scaled(f)."""
    rng = np.random.default_rng(8)
    y = np.column_stack([4.0 + LAWS[n].rvs(200, rng) for n in LAWS])
    f = 2.5
    scaled = [SensorModel(n, LAWS[n].scaled(f) if n == "gyro" else LAWS[n]) for n in LAWS]
    ref = cls(scaled).fuse(y)
    got = cls(_sensors()).fuse(y, scales=np.array([1.0, f, 1.0]))
    sd = 0.2  # below every fused standard deviation here
    np.testing.assert_allclose(got.w, ref.w, rtol=0, atol=1e-6 * sd)
    one = cls(_sensors()).update(dict(zip(LAWS, y[0])), scales={"gyro": f})
    assert one.w == pytest.approx(ref.w[0], abs=1e-6 * sd)


@pytest.mark.parametrize("cls", METHODS)
def test_bad_scales_are_refused_with_their_names(cls):
    """Wrong-length, unknown-name, non-numeric and wrongly shaped scales: a FusionError naming them."""
    block = cls(_sensors())
    y = {"enc": 3.1, "gyro": 3.0, "acc": 2.7}
    with pytest.raises(FusionError, match="expected 3 scales .* got 2"):
        block.update(y, scales=[1.0, 2.0])
    with pytest.raises(FusionError, match=r"unknown sensor\(s\) \['gyr0'\]"):
        block.update(y, scales={"gyr0": 2.0})
    with pytest.raises(FusionError, match="scales must be numbers"):
        block.update(y, scales={"gyro": "big"})
    with pytest.raises(FusionError, match=r"shape \(4, 3\) .* or \(3,\) .* got \(4, 2\)"):
        block.fuse(np.full((4, 3), 3.0), scales=np.ones((4, 2)))
    with pytest.raises(FusionError, match=r"got \(2,\)"):
        block.fuse(np.full((4, 3), 3.0), scales=np.ones(2))
    # the documented shapes still work and agree
    a = block.fuse(np.full((4, 3), 3.0), scales=np.array([1.0, 2.0, 1.0]))
    b = block.fuse(np.full((4, 3), 3.0), scales=np.tile([1.0, 2.0, 1.0], (4, 1)))
    np.testing.assert_array_equal(a.w, b.w)


def test_law_outside_float_range_is_a_fusion_error():
    """sigma = 1e300 rad/s squares to an overflow: named sensor and law, not an OverflowError."""
    with pytest.raises(FusionError, match=r"sensor 'big': law Normal\(.*1e\+300.*floating-point range"):
        PosteriorMeanFusion([SensorModel("big", Normal(0.0, 1e300)), SensorModel("acc", LAWS["acc"])])
