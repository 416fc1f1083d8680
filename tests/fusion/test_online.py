"""The fusion block in the closed loop (FusedRateEstimator) against the real FMU.

Tolerances, derived not fitted:

* **Fused error vs its law.**  Each sample's error ``w_est - w`` has the
  fused law of that sample; its predicted variance is the inverse-variance
  combination of the used sensors' laws (``sd_pred``).  With the gyro
  dominating (tactical FOG: noise 1.1e-4 rad/s per sample, bias bound 4.8e-6:
  the run-constant part is < 0.2 % of the variance) the errors are close to
  independent, and the RMS over ``N`` samples has a relative Monte Carlo
  standard error ``~1/sqrt(2N)`` (1.3 % at N = 3000).  Laws are built at
  condition-bin centres (<= 2.2 % off in spread) and carry the
  UniformNormal folding of uniform terms: stated tolerance 10 % (over 4
  standard errors plus the bin error).
* **Not worse than the gyro alone.**  The paired RMS ratio fused/gyro (same
  samples) must be below ``1 + 3 SE`` (delta-method SE of
  :func:`ratetable.fusion.validation.rmse_ratio`).
* **Stable loop.**  After the ramp the tracking error must stay below 5 of
  the fused per-sample standard deviations (the PI loop low-passes the
  estimate's noise: a diverging or limit-cycling loop exceeds that), and the
  command must stay off its clamp.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.fusion.online import FusedRateEstimator
from ratetable.fusion.validation import rmse_ratio
from ratetable.loop import LoopRunner, PIRateController
from ratetable.source.noise import SensorNoise, make_suite
from ratetable.loop.recorder import Recording
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable
from ratetable.units import DEG

DT = 1e-3
W_HOLD = 1.0 * DEG  # rad/s
T_RAMP = 0.2  # s
T_SETTLED = 0.6  # s


def suite():
    return make_suite(DT, "tactical-fog", "servo-qa2000", "servo-qa2000", "encoder-0.3as")


def reference(t):
    return W_HOLD * min(t / T_RAMP, 1.0)


def run_fused(fmu, method, seed, duration):
    s = suite()
    est = FusedRateEstimator(s, method=method)
    with Plant(fmu) as p:
        ctrl = PIRateController(reference, DT, feedback="w_est")
        rec = LoopRunner(FmuTable(p, noise=SensorNoise(s, seed=seed)), ctrl, estimator=est).run(duration)
    return rec, est


def check_stable(rec, sd):
    settled = rec.t >= T_SETTLED
    track = np.abs(rec["w"][settled] - rec["w_ref"][settled])
    assert track.max() < 5 * sd, (track.max(), sd)
    assert np.abs(rec["v_cmd"]).max() < 45.0
    assert np.all(np.isfinite(rec["w_est"]))


@pytest.fixture(scope="module")
def pm_runs(table_fmu):
    return [run_fused(table_fmu, "pm", seed, 1.0) for seed in (3, 4, 5)]


def test_pm_in_the_loop_error_matches_its_law_and_beats_the_gyro(pm_runs):
    e, eg, sd = [], [], []
    for rec, est in pm_runs:
        h = est.history()
        assert est.stats()["held"] == 0
        np.testing.assert_array_equal(h["w_est"], rec["w_est"])
        check_stable(rec, math.sqrt(np.mean(h["sd_pred"] ** 2)))
        k = slice(1, None)  # sample 0: the gyro alone (no encoder difference, no integration yet)
        e.append((rec["w_est"] - rec["w"])[k])
        eg.append((rec["gyro_w"] - rec["w"])[k])
        sd.append(h["sd_pred"][k])
    e, eg, sd = map(np.concatenate, (e, eg, sd))
    rms, pred = math.sqrt(np.mean(e**2)), math.sqrt(np.mean(sd**2))
    assert rms == pytest.approx(pred, rel=0.10), (rms, pred)
    ratio, se = rmse_ratio(e, eg)
    assert ratio < 1.0 + 3.0 * se, (ratio, se)
    # the other sensors were fused, not just the gyro passed through
    used = pm_runs[0][1].stats()["used"]
    assert used["encoder"] > 0.9 * len(pm_runs[0][0]) and used["acc_t"] > 0.9 * len(pm_runs[0][0])


def test_replay_of_a_recorded_run_gives_the_loop_estimate(pm_runs, tmp_path):
    rec, est = pm_runs[0]
    # in memory, and through the CSV file a hardware log would be (same block on recorded readings)
    fresh = FusedRateEstimator(suite(), method="pm")
    np.testing.assert_array_equal(fresh.replay(rec.signals), rec["w_est"])
    back = Recording.from_csv(rec.to_csv(tmp_path / "rec.csv"))
    np.testing.assert_array_equal(est.replay(back.signals), rec["w_est"])


@pytest.mark.parametrize("method", ["lsq", "ml"])
def test_other_methods_in_the_loop_are_stable_and_replay(table_fmu, method):
    rec, est = run_fused(table_fmu, method, 6, 0.8)
    h = est.history()
    check_stable(rec, math.sqrt(np.mean(h["sd_pred"] ** 2)))
    fresh = FusedRateEstimator(suite(), method=method)
    np.testing.assert_array_equal(fresh.replay(rec.signals), rec["w_est"])


def test_bad_input_is_named():
    est = FusedRateEstimator(suite())
    m = {"enc_phi": 0.0, "gyro_w": 0.0, "acc_t": 0.0, "acc_c": 0.0}
    est(0.0, m)
    with pytest.raises(ConfigError, match="not one period"):
        est(0.002, m)
    est.reset()
    with pytest.raises(ConfigError, match="'acc_c' missing"):
        est(0.0, {k: v for k, v in m.items() if k != "acc_c"})
    with pytest.raises(ConfigError, match="fusion method"):
        FusedRateEstimator(suite(), method="kalman")
    with pytest.raises(ConfigError, match="subset"):
        FusedRateEstimator(suite(), sensors=["gyro", "lidar"])



def test_runner_resets_the_estimator_between_runs(table_fmu):
    """Two runs with one runner and one estimator give the same w_est (the runner calls reset())."""
    s = suite()
    est = FusedRateEstimator(s, method="lsq")
    with Plant(table_fmu) as p:
        runner = LoopRunner(FmuTable(p, noise=SensorNoise(s, seed=5)), PIRateController(reference, DT, feedback="w_est"),
                            estimator=est)
        a = runner.run(0.3)["w_est"]
        b = runner.run(0.3)["w_est"]
    assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(a, b)
