"""The C per-sample path (``FusedRateEstimator``, built-in sensors: ``fusion/online_native.py``) against the
Python hot path (``native=False``) and the reference path (``fast=False``).

The C step repeats the Python steppers' arithmetic operation for operation (the same libm for ``log2``,
``cos``, ``sin``, ``sqrt``; no contraction into FMA), so against the Python hot path everything must be
equal bit for bit: rates, the full :class:`Estimate` (statuses, residuals, bounds, flags, notes), counts
and history.  Against the reference path the tolerance is the hot path's (the encoder's ``dA0`` sum, see
tests/fusion/test_online_fast.py).  Each case puts the path where it hands back to Python: law and block
misses (a fresh estimator; evictions with a small ``max_blocks``), non-finite readings, held estimates,
lost frames, and a user's estimator, which keeps the Python path.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.estimators.gyro import GyroRate
from ratetable.fusion.online import FusedRateEstimator
from ratetable.loop import LoopRunner, PIRateController
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable
from ratetable.source.noise import SensorNoise
from tests.fusion.test_online_fast import DT, frames_of, reference, suite, tolerance


@pytest.fixture(scope="module", params=["ml", "pm", "lsq"])
def run(request, table_fmu):
    s = suite()
    est = FusedRateEstimator(s, method=request.param)
    assert est._nat is not None  # the loop ran the C path
    with Plant(table_fmu) as p:
        ctrl = PIRateController(reference, DT, feedback="w_est")
        rec = LoopRunner(FmuTable(p, noise=SensorNoise(s, seed=12)), ctrl, estimator=est).run(1.2)
    return request.param, rec, est


def same(x, y) -> bool:
    """Equal, NaN equal to NaN, recursively through dicts and tuples."""
    if isinstance(x, float) and isinstance(y, float):
        return x == y or (math.isnan(x) and math.isnan(y))
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
    if isinstance(x, tuple):
        return isinstance(y, tuple) and len(x) == len(y) and all(same(a, b) for a, b in zip(x, y))
    return x == y


def drive(est, frames, lost=(), full=True):
    """Reset and feed ``frames``; the frames at indices in ``lost`` are skipped; the estimates (or rates)."""
    est.reset()
    out = []
    for i, f in enumerate(frames):
        if i in lost:
            est.skip({"t": f["t"]})
            out.append(None)
        else:
            out.append(est.update(f) if full else est.update_rate(f))
    return out


def assert_equal_runs(a, b, ea, eb):
    for i, (x, y) in enumerate(zip(ea, eb)):
        if isinstance(x, float) or x is None:
            assert same(x, y), i
        else:
            assert same(x.__dict__, y.__dict__), (i, x, y)
    assert a.stats() == b.stats()
    ha, hb = a.history(), b.history()
    np.testing.assert_array_equal(ha["w_est"], hb["w_est"])
    np.testing.assert_array_equal(ha["sd_pred"], hb["sd_pred"])
    assert list(ha["flags"]) == list(hb["flags"])


def test_c_path_equals_the_python_hot_path_bit_for_bit(run):
    method, rec, loop_est = run
    frames = frames_of(rec)
    a = FusedRateEstimator(suite(), method=method)
    b = FusedRateEstimator(suite(), method=method, native=False)
    assert a._nat is not None and b._nat is None
    assert_equal_runs(a, b, drive(a, frames), drive(b, frames))
    assert_equal_runs(a, b, drive(a, frames, full=False), drive(b, frames, full=False))
    # and the loop's own estimator (C path) recorded what the Python path computes
    np.testing.assert_array_equal(b.replay(rec.signals), rec["w_est"])
    np.testing.assert_array_equal(loop_est.history()["w_est"], rec["w_est"])
    # the reference path, within the hot path's stated tolerance (the encoder's dA0 rounding)
    r = FusedRateEstimator(suite(), method=method, fast=False)
    wr = np.array([e.w for e in r.batch(frames)])
    assert np.max(np.abs(np.array([e.w for e in drive(a, frames)]) - wr)) <= tolerance(rec)
    assert a.stats() == r.stats()


def test_misses_and_evictions_count_as_the_python_path(run):
    """A small block cache: blocks dropped (least recently used) and rebuilt; the same blocks built."""
    method, rec, _ = run
    frames = frames_of(rec)
    a = FusedRateEstimator(suite(), method=method, max_blocks=2)
    b = FusedRateEstimator(suite(), method=method, max_blocks=2, native=False)
    for _ in range(2):  # the second run meets the first one's blocks again: rebuilt after eviction
        assert_equal_runs(a, b, drive(a, frames, full=False), drive(b, frames, full=False))
    big = FusedRateEstimator(suite(), method=method)
    for _ in range(2):
        drive(big, frames, full=False)
    assert a.stats()["blocks_built"] > big.stats()["blocks_built"] > 1  # evictions did happen


def test_non_finite_readings_lost_frames_and_mixed_calls(run):
    method, rec, _ = run
    frames = frames_of(rec)
    for i in range(30, len(frames), 89):  # a lost gyro reading, an acc_c that is not a number, an angle NaN
        frames[i]["gyro_w"] = math.nan
        frames[i + 2]["acc_c"] = math.inf
        frames[i + 5]["enc_phi"] = math.nan
    lost = set(range(64, len(frames), 211)) | {65, 66}
    a = FusedRateEstimator(suite(), method=method)
    b = FusedRateEstimator(suite(), method=method, native=False)
    assert_equal_runs(a, b, drive(a, frames, lost), drive(b, frames, lost))
    assert a.stats()["skipped"] == len(lost) and a.stats()["flags"].get("missing", 0) > 0
    # update() and update_rate() alternating: the same state as either alone
    a.reset()
    b.reset()
    for i, f in enumerate(frames):
        wa = a.update(f).w if i % 3 else a.update_rate(f)
        assert same(wa, b.update(f).w)
    assert a.stats() == b.stats()


def test_held_estimates_are_counted_alike():
    """Readings that disagree beyond their laws (a gyro 1 rad/s off): gated, ambiguous, held samples."""
    frames, phi = [], 0.2
    rng = np.random.default_rng(5)
    for k in range(1500):
        w = 0.03 * min(k * DT / 0.3, 1.0)
        phi += w * DT
        frames.append({"t": k * DT, "enc_phi": phi + 1e-6 * rng.standard_normal(),
                       "gyro_w": w + (1.0 if 700 <= k < 900 else 0.0) + 1e-5 * rng.standard_normal(),
                       "acc_t": 1e-5 * rng.standard_normal(), "acc_c": w * w * 0.1 / 9.80665})
    for method in ("ml", "pm"):
        a = FusedRateEstimator(suite(), method=method)
        b = FusedRateEstimator(suite(), method=method, native=False)
        ea, eb = drive(a, frames), drive(b, frames)
        assert_equal_runs(a, b, ea, eb)
        assert a.stats()["held"] > 0 and any("held" in e.flags for e in ea)


def test_a_user_estimator_keeps_the_python_path():
    @dataclasses.dataclass(eq=False)
    class MyGyro(GyroRate):
        pass

    g = suite()
    base = FusedRateEstimator(g, method="ml")
    mine = MyGyro(grade=base._by_name["gyro"].grade, T0=DT, name="gyro")
    est = FusedRateEstimator([mine, base._by_name["encoder"]], T0=DT, method="ml")
    assert est._nat is None
    ref = FusedRateEstimator([base._by_name["gyro"], base._by_name["encoder"]], T0=DT, method="ml")
    assert ref._nat is not None
    frames = [{"t": k * DT, "gyro_w": 1e-3, "enc_phi": 1e-6 * k} for k in range(200)]
    assert same(tuple(e.w for e in est.batch(frames)), tuple(e.w for e in ref.batch(frames)))


def test_errors_are_the_python_paths():
    est = FusedRateEstimator(suite(), method="ml")
    est.update({"t": 0.0, "enc_phi": 0.0, "gyro_w": 0.0, "acc_t": 0.0, "acc_c": 0.0})
    with pytest.raises(ConfigError, match=r"sample 1 at t = 0.5 s is not one period"):
        est.update_rate({"t": 0.5, "enc_phi": 0.0, "gyro_w": 0.0, "acc_t": 0.0, "acc_c": 0.0})
    with pytest.raises(ConfigError, match="frame channel 'gyro_w' missing"):
        est.update_rate({"t": DT, "enc_phi": 0.0, "acc_t": 0.0, "acc_c": 0.0})
    with pytest.raises(ConfigError, match="no time channel"):
        est.update_rate({"enc_phi": 0.0, "gyro_w": 0.0, "acc_t": 0.0, "acc_c": 0.0})
    assert est.stats()["samples"] == 1  # nothing advanced
    with pytest.raises(ConfigError, match="lost sample 1 at t = 0.7 s"):
        est.skip({"t": 0.7})


def test_numpy_backend_asks_for_no_compiled_code():
    est = FusedRateEstimator(suite(), method="ml", fusion_options={"backend": "numpy"})
    assert est._nat is None  # the Python hot path, the block's numpy solve
    assert FusedRateEstimator(suite(), method="ml", fusion_options={"backend": "c"})._nat is not None
