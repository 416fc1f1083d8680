"""``ratetable run`` with a law from ``ratetable design`` (PID, LQR, position modes).

Checks, each of which a wrong wiring would fail:

* the gains file ``ratetable design`` writes, plus a ``[reference]``, is a valid
  run config and runs;
* the run used that law with those gains: :func:`ratetable.control.make_controller`
  built from the run's resolved ``config.toml`` and fed the recorded
  measurements reproduces the recorded ``v_cmd`` bit for bit;
* the loop tracks: over the settled hold, the true-rate error stays within
  5 times the gyro's per-reading noise (the loop only smooths it);
* a gain the law does not use, or a missing required gain, is refused,
  naming file, section and key.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from ratetable.compose import build_reference
from ratetable.cli import main
from ratetable.config.loader import load_config
from ratetable.control import make_controller
from ratetable.loop.recorder import Recording

RUN = """
[run]
name = "designed"
plots = false
[sensors]
seed = 4
[reference]
settle = 0.4
segments = [
  {kind = "ramp", rate_dps = 5.0, duration = 0.4, label = "ramp"},
  {rate_dps = 5.0, duration = 0.8, label = "hold"},
]
"""


@pytest.mark.parametrize("kind, mode", [("pi", "position"), ("pid", "rate"), ("lqr", "rate"), ("lqr", "position")])
def test_run_with_a_designed_law(tmp_path, kind, mode):
    gains = tmp_path / "design"
    assert main(["design", "--kind", kind, "--mode", mode, "--rate", "5", "--bandwidth", "20",
                 "--out", str(gains)]) == 0
    cfg_file = tmp_path / "run.toml"
    cfg_file.write_text((gains / "controller.toml").read_text() + RUN)
    out = tmp_path / "runs"
    assert main(["run", str(cfg_file), "--out", str(out), "--no-progress"]) == 0
    (d,) = [p for p in out.iterdir() if p.is_dir()]
    rec = Recording.from_csv(d / "recording.csv")
    cfg = load_config(d / "config.toml")
    assert (cfg.controller["kind"], cfg.controller["mode"]) == (kind, mode)

    law = {k: v for k, v in cfg.controller.items() if v is not None}
    ctl = make_controller(law, build_reference(cfg), rate=cfg.loop["rate"], feedback=cfg.loop["feedback"])
    ctl.reset()
    names = [c for c in rec.columns if c not in ("t", "v_cmd", "w_ref", "segment")]
    cols = {c: rec[c].tolist() for c in names}
    v = [ctl.update(t, {c: cols[c][k] for c in names}) for k, t in enumerate(rec.t.tolist())]
    np.testing.assert_array_equal(np.array(v), rec["v_cmd"])

    hold = rec.t >= 0.8
    err = (rec["w"] - rec["w_ref"])[hold]
    gyro_sd = np.std((rec["gyro_w"] - rec["w"])[hold])
    assert np.max(np.abs(err)) < 5.0 * gyro_sd, (np.max(np.abs(err)), gyro_sd)


@pytest.mark.parametrize("body, pattern", [
    ('kind = "pi"\nk_w = 1.0\n', r"bad\.toml: \[controller\] k_w: not used by kind = 'pi', mode = 'rate'"),
    ('kind = "pid"\nkd = 0.1\n', r"bad\.toml: \[controller\] t_filter: required by kind = 'pid'"),
    ('kind = "lqr"\nmode = "position"\nk_w = 1.0\nk_i = 0.1\nk_z = 10.0\n',
     r"bad\.toml: \[controller\] k_phi: required by kind = 'lqr', mode = 'position'"),
    ('kind = "pid"\nmode = "rate"\nkd = 0.1\nt_filter = 1e-3\nangle_feedback = "phi"\n',
     r"bad\.toml: \[controller\] angle_feedback: not used by kind = 'pid', mode = 'rate'"),
    ('kind = "mpc"\n', r"bad\.toml: \[controller\] kind: must be one of 'pi', 'pid', 'lqr'"),
])
def test_bad_designed_law_exits_2(tmp_path, capsys, body, pattern):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[controller]\n" + body + "[reference]\nsegments = [{rate_dps = 1.0, duration = 0.1}]\n")
    out = tmp_path / "runs"
    assert main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert re.search(pattern, err), err
    assert not out.exists() or not any(out.iterdir())
