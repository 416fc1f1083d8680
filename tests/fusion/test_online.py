"""The per-sample fusion in the closed loop (FusedRateEstimator, the streaming protocol) against the real FMU.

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
    assert used["encoder"] > 0.9 * len(pm_runs[0][0]) and used["tangential"] > 0.9 * len(pm_runs[0][0])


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
    m = {"t": 0.0, "enc_phi": 0.0, "gyro_w": 0.0, "acc_t": 0.0, "acc_c": 0.0}
    est.update(m)
    with pytest.raises(ConfigError, match="not one period"):
        est.update({**m, "t": 0.002})
    est.reset()
    with pytest.raises(ConfigError, match="'acc_c' missing"):
        est.update({k: v for k, v in m.items() if k != "acc_c"})
    est.reset()
    with pytest.raises(ConfigError, match="no time channel"):
        est.update({k: v for k, v in m.items() if k != "t"})
    with pytest.raises(ConfigError, match="fusion method"):
        FusedRateEstimator(suite(), method="kalman")
    with pytest.raises(ConfigError, match="subset"):
        FusedRateEstimator(suite(), sensors=["gyro", "lidar"])


def test_every_sensor_has_a_status_and_a_reason():
    """Sample 0 has no encoder difference and no integral: 'unavailable', with the reason; later ones used."""
    est = FusedRateEstimator(suite(), method="lsq")
    m = {"t": 0.0, "enc_phi": 0.0, "gyro_w": 0.0, "acc_t": 0.0, "acc_c": 0.0}
    e0 = est.update(m)
    assert e0.status == {"encoder": "unavailable", "gyro": "used", "tangential": "unavailable",
                         "centripetal": "unavailable"}
    assert set(e0.notes) == {"encoder", "tangential", "centripetal"}
    e1 = est.update({**m, "t": DT})
    # one period into the integration the tangential estimate is so sharp that a coarser sensor carries less
    # than 1/drop_ratio^2 of the information: dropped, with the reason
    assert e1.status["tangential"] == "used" and "dropped" in e1.status.values()
    assert all("drop_ratio" in e1.notes[n] for n, v in e1.status.items() if v == "dropped")
    # at rest the centripetal law does not hold (|w| below its minimum rate): unavailable, never fused
    assert e1.status["centripetal"] == "unavailable"
    frames = [{**m, "t": k * DT} for k in range(5)]
    assert [e.w for e in est.batch(frames)] == [e.w for e in FusedRateEstimator(suite(), method="lsq").batch(frames)]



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


TWO_GYROS = """
[run]
name = "two-gyros"
duration = {duration}
[loop]
feedback = "w_est"
[sensors]
seed = {seed}
gyro = "tactical-fog"
[sensors.gyro2]
kind = "gyro"
grade = "nav-fog"
[fusion]
method = "pm"
acc_t = false
acc_c = false
[reference]
segments = [{{kind = "ramp", rate_dps = 1.0, duration = 0.2}}, {{rate_dps = 1.0, duration = {hold}}}]
"""


def test_two_gyros_and_an_encoder_from_config_only(table_fmu):
    """A suite the FMU does not have (a second gyro of another grade; no accelerometers), set up by the config
    alone: the second gyro's readings come from the Python sensor model on the FMU's truth, and the fused error
    matches its law as the four-sensor suite's does (tolerance as above: the nav-grade gyro dominates; its
    noise 1.8e-5 rad/s per sample against a bias bound 2.4e-8: errors close to independent)."""
    from ratetable.compose import build_run
    from ratetable.config.loader import loads

    e, eg2, sd = [], [], []
    for seed in (3, 4, 5):
        cfg = loads(TWO_GYROS.format(seed=seed, duration=1.0, hold=0.8), "two_gyros.toml")
        with build_run(cfg, fmu_path=table_fmu) as run:
            run.estimator.record = True  # the composed estimator keeps no history (memory flat); this test wants it
            rec = run.execute()
            est = run.estimator
            assert est.sensors == ("encoder", "gyro", "gyro2")
            st, h = est.stats(), est.history()
        assert "gyro2_w" in rec.columns and "acc_t" in rec.columns  # the FMU's accelerometers: recorded, not fused
        assert st["used"]["gyro2"] == len(rec) and st["used"]["encoder"] > 0.9 * len(rec) and st["held"] == 0
        assert set(st["used"]) == {"encoder", "gyro", "gyro2"}
        check_stable(rec, math.sqrt(np.mean(h["sd_pred"] ** 2)))
        k = slice(1, None)
        e.append((rec["w_est"] - rec["w"])[k])
        eg2.append((rec["gyro2_w"] - rec["w"])[k])
        sd.append(h["sd_pred"][k])
    e, eg2, sd = map(np.concatenate, (e, eg2, sd))
    rms, pred = math.sqrt(np.mean(e**2)), math.sqrt(np.mean(sd**2))
    assert rms == pytest.approx(pred, rel=0.10), (rms, pred)
    ratio, se = rmse_ratio(e, eg2)
    assert ratio < 1.0 + 3.0 * se, (ratio, se)
    # the second gyro is the nav grade: its own error has its grade's per-sample noise (bias bound negligible)
    from ratetable.sensors import get_grade

    assert math.sqrt(np.mean(eg2**2)) == pytest.approx(get_grade("nav-fog").noise_sigma(DT), rel=0.05)
