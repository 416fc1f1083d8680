"""``ratetable run`` with the fused estimate fed back (``[loop] feedback = "w_est"``, ``[fusion]``).

Checks, each of which a wrong wiring would fail:

* the controller really fed back ``w_est``: a fresh PI controller run on the
  recorded measurements reproduces the recorded ``v_cmd`` exactly;
* the estimate is the fusion block's on the recorded readings: a
  :class:`FusedRateEstimator` built from the run's resolved ``config.toml``
  and replayed on ``recording.csv`` gives the recorded ``w_est`` bit for bit
  (the hardware path: same block, logged readings);
* the fused error ``w_est - w`` is not worse than the gyro's ``gyro_w - w``
  beyond 3 Monte Carlo standard errors of the paired RMS ratio;
* a bad ``[fusion]`` value is refused with exit 2, naming file, section and key.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from ratetable.compose import build_reference
from ratetable.cli import main
from ratetable.config.loader import load_config
from ratetable.fusion.online import FusedRateEstimator
from ratetable.fusion.validation import rmse_ratio
from ratetable.loop import PIRateController
from ratetable.source.noise import make_suite
from ratetable.loop.recorder import Recording

CONFIG = """
[run]
name = "fused"
plots = false

[loop]
feedback = "w_est"

[fusion]
method = "{method}"

[sensors]
seed = 11
gyro = "tactical-fog"

[reference]
settle = 0.3
segments = [
  {{kind = "ramp", rate_dps = 1.0, duration = 0.3, label = "spin-up"}},
  {{rate_dps = 1.0, duration = 0.9, label = "hold"}},
]
"""


def only_run_dir(out):
    dirs = [d for d in out.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


@pytest.mark.parametrize("method", ["pm", "ml"])
def test_run_with_fused_feedback(tmp_path, method):
    cfg_file = tmp_path / "fused.toml"
    cfg_file.write_text(CONFIG.format(method=method))
    out = tmp_path / "runs"
    assert main(["run", str(cfg_file), "--out", str(out), "--no-progress"]) == 0
    d = only_run_dir(out)
    s = json.loads((d / "summary.json").read_text())
    rec = Recording.from_csv(d / "recording.csv")
    assert "w_est" in rec.columns and len(rec) == 1200
    fu = s["fusion"]
    assert fu["method"] == method and fu["samples"] == 1200 and fu["held"] == 0
    assert fu["used"]["gyro"] == 1200 and fu["used"]["encoder"] > 1000

    cfg = load_config(d / "config.toml")
    assert cfg.loop["feedback"] == "w_est" and cfg.fusion["method"] == method
    # the controller fed back w_est: the same PI on the recorded measurements gives the recorded command
    ct = cfg.controller
    pi = PIRateController(build_reference(cfg), 1e-3, kp=ct["kp"], ki=ct["ki"], v_limit=ct["v_limit"],
                          t_track=ct["t_track"], feedback="w_est")
    pi.reset()
    v = [pi.update(t, {"w_est": w}) for t, w in zip(rec.t.tolist(), rec["w_est"].tolist())]
    np.testing.assert_array_equal(np.array(v), rec["v_cmd"])
    # replay of the logged readings through a block built from the resolved config
    sn = cfg.sensors
    est = FusedRateEstimator(make_suite(1e-3, sn["gyro"], sn["acc_t"], sn["acc_c"], sn["encoder"]),
                             method=cfg.fusion["method"], r=s["plant_parameters"]["r"], gate=cfg.fusion["gate"],
                             drop_ratio=cfg.fusion["drop_ratio"], clk_bound=cfg.fusion["clk_bound"])
    np.testing.assert_array_equal(est.replay(rec.signals), rec["w_est"])
    # not worse than the gyro alone (paired RMS ratio, from sample 1)
    e, eg = (rec["w_est"] - rec["w"])[1:], (rec["gyro_w"] - rec["w"])[1:]
    ratio, se = rmse_ratio(e, eg)
    assert ratio < 1.0 + 3.0 * se, (ratio, se)
    assert fu["est_err_rms_rad_s"] == pytest.approx(float(np.sqrt(np.mean(e**2))), rel=1e-12)


@pytest.mark.parametrize("body, pattern", [
    ('[fusion]\nmethod = "kalman"\n', r"bad\.toml: \[fusion\] method: must be one of 'lsq', 'ml', 'pm'"),
    ("[fusion]\ndrop_ratio = 0.5\n", r"bad\.toml: \[fusion\] drop_ratio: must be > 1"),
    ("[fusion]\nsensors = 3\n", r"bad\.toml: \[fusion\]: unknown key 'sensors'"),
    ('[loop]\nfeedback = "w_hat"\n', r"bad\.toml: \[loop\] feedback: must be one of 'gyro_w', 'w', 'w_est'"),
])
def test_bad_fusion_config_exits_2(tmp_path, capsys, body, pattern):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(body + "[reference]\nsegments = [{rate_dps = 1.0, duration = 0.1}]\n")
    out = tmp_path / "runs"
    assert main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert re.search(pattern, err), err
    assert not out.exists() or not any(out.iterdir())


def test_summary_reports_the_fused_error_per_segment(tmp_path, capsys):
    """Per-segment statistics of w_est - w_ref, in summary.json and in the printed table, from the recording."""
    from ratetable.units import rads_to_dph

    cfg_file = tmp_path / "fused.toml"
    cfg_file.write_text(CONFIG.format(method="lsq"))
    out = tmp_path / "runs"
    assert main(["run", str(cfg_file), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    d = only_run_dir(out)
    s = json.loads((d / "summary.json").read_text())
    rec = Recording.from_csv(d / "recording.csv")
    hold = s["segments"][1]
    m = (rec.t >= hold["settled_from"]) & (rec.t < hold["t_end"])
    e = (rec["w_est"] - rec["w_ref"])[m]
    assert hold["n"] == int(m.sum()) > 0
    assert hold["est_err_mean_rad_s"] == pytest.approx(float(np.mean(e)), rel=1e-12)
    assert hold["est_err_std_rad_s"] == pytest.approx(float(np.std(e, ddof=1)), rel=1e-12)
    assert hold["est_err_std_dph"] == pytest.approx(rads_to_dph(hold["est_err_std_rad_s"]), rel=1e-12)
    assert "est mean" in printed and f"{hold['est_err_std_dph']:9.4f}" in printed


@pytest.mark.parametrize("estimator", ["kalman", "window", "window-position"])
def test_run_with_an_estimator_over_time_replays(tmp_path, capsys, estimator):
    """``ratetable run`` with ``[fusion] estimator = "kalman" | "window"`` (and the window's angle fed back by
    a position PI, ``angle_feedback = "phi_est"``): the run completes, summary.json names the estimator and its
    statistics, and ``ratetable replay`` reproduces ``w_est`` (and ``phi_est``) bit for bit."""
    cfg_file = tmp_path / "c.toml"
    body = CONFIG.format(method="pm").replace('method = "pm"', f'estimator = "{estimator.split("-")[0]}"')
    if estimator == "window-position":
        body = body.replace("[fusion]", '[controller]\nkind = "pi"\nmode = "position"\nkp = 80.0\nki = 1600.0\n'
                            'angle_feedback = "phi_est"\nfeedforward = false\n\n[fusion]')
    cfg_file.write_text(body)
    out = tmp_path / "runs"
    assert main(["run", str(cfg_file), "--out", str(out), "--no-progress"]) == 0
    run_dir = only_run_dir(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["fusion"]["estimator"] == estimator.split("-")[0]
    assert summary["fusion"]["samples"] == summary["n_steps"]
    if estimator.startswith("window"):
        assert summary["fusion"]["solves"] == summary["n_steps"] // 100
    capsys.readouterr()
    assert main(["replay", str(run_dir), "--out", str(tmp_path / "replay"), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "w_est:" in printed and "bit-identical" in printed
    assert ("phi_est:" in printed) == estimator.startswith("window")  # recorded whenever the estimator has an angle
