"""RecordedTable: a run folder played back gives the live run's frames and estimates bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ratetable.compose import build_run
from ratetable.config.loader import loads
from ratetable.errors import ConfigError
from ratetable.runfolder import RunFolder, RunRecorder

FUSED = """
[run]
name = "rec"
[loop]
feedback = "w_est"
[fusion]
method = "{method}"
[sensors]
seed = 4
[reference]
segments = [{{kind = "ramp", rate_dps = 2.0, duration = 0.6}}, {{rate_dps = 2.0, duration = 0.9}}]
"""


def _record(cfg, fmu, folder):
    with build_run(cfg, fmu_path=fmu) as run:
        return run.runner.run(run.duration, RunRecorder(folder, {"test": True}), chunk=400)


@pytest.mark.parametrize("method", ["lsq", "pm"])
def test_fmu_table_and_its_recording_give_identical_estimates(table_fmu, tmp_path, method):
    cfg = loads(FUSED.format(method=method), "rec.toml")
    live = _record(cfg, table_fmu, tmp_path / "live")
    assert live.state == "complete"
    rcfg = dataclasses.replace(cfg, source=dict(cfg.source, kind="recorded", recording=str(live.path)))
    with build_run(rcfg) as run:
        assert run.source.kind == "recorded" and run.source.has_truth
        back = run.runner.run(run.duration)  # in memory
    a = live.recording()
    assert len(back) == len(a) == 1500
    for c in ("t", "enc_phi", "gyro_w", "acc_t", "acc_c", "w", "w_est"):
        np.testing.assert_array_equal(back[c], a[c], err_msg=c)
    # the commands are recomputed from the same frames by the same controller: equal too
    np.testing.assert_array_equal(back["v_cmd"], a["v_cmd"])


def test_recorded_table_refuses_what_it_cannot_play(table_fmu, tmp_path):
    cfg = loads(FUSED.format(method="lsq"), "rec.toml")
    live = _record(cfg, table_fmu, tmp_path / "live")
    from ratetable.source.recorded import RecordedTable

    t = RecordedTable(live.path)
    with pytest.raises(ConfigError, match="recorded at 1000 Hz; the loop asks for 500 Hz"):
        t.open(2e-3, 10)
    with pytest.raises(ConfigError, match="1500 frames recorded .* the run asks for 2000"):
        t.open(1e-3, 2000)
    with pytest.raises(ConfigError, match=r"\[source\] recording: .* is not a run folder"):
        loads(FUSED.format(method="lsq") + f'\n[source]\nkind = "recorded"\nrecording = "{tmp_path}"\n', "r.toml")
    with pytest.raises(ConfigError, match=r"\[source\] recording: required by kind = 'recorded'"):
        loads(FUSED.format(method="lsq") + '\n[source]\nkind = "recorded"\n', "r.toml")


def test_a_folder_cut_short_reads_up_to_its_last_complete_chunk(table_fmu, tmp_path):
    cfg = loads(FUSED.format(method="lsq"), "rec.toml")
    live = _record(cfg, table_fmu, tmp_path / "live")
    full = live.recording()
    frames = live.path / "frames.arrows"
    data = frames.read_bytes()
    frames.write_bytes(data[: int(len(data) * 0.6)])  # a crash in the middle of the third chunk
    (live.path / "status.json").write_text('{"state": "running", "pid": 999999999, "rows": 800}')
    cut = RunFolder(live.path)
    assert cut.state == "incomplete"
    rec = cut.recording()
    assert len(rec) == 800  # two chunks of 400 complete
    np.testing.assert_array_equal(rec["w_est"], full["w_est"][:800])
    with pytest.raises(Exception, match="the run is incomplete"):
        cut.check_complete()
