"""Run folders: streaming writer and reader, states, truncated CSV refused; kill -9 and Ctrl-C of a real run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.loop.recorder import Recording
from ratetable.runfolder import RunFolder, RunRecorder

LONG = """
[run]
name = "long"
plots = false
[loop]
feedback = "w_est"
[fusion]
method = "lsq"
[reference]
segments = [{kind = "ramp", rate_dps = 1.0, duration = 1.0}, {rate_dps = 1.0, duration = 119.0}]
"""


def test_writer_and_reader_round_trip(tmp_path):
    rec = RunRecorder(tmp_path, {"name": "x"})
    rec.begin([("t", "s"), ("gyro_w", "rad/s")], {"source": {"kind": "test"}})
    assert RunFolder(tmp_path).state == "running"  # its writer, this process, is alive
    rng = np.random.default_rng(1)
    chunks = [rng.normal(size=(2, n)) for n in (5, 7, 1)]
    for c in chunks:
        rec.append(list(c))
    rec.event("limit", t=0.5, what="current")
    rec.close("complete", rows=13, planned=13, run={"n_steps": 13})
    f = RunFolder(tmp_path)
    assert f.state == "complete" and f.rows == 13 and f.units == {"t": "s", "gyro_w": "rad/s"}
    got = f.recording()
    np.testing.assert_array_equal(got["gyro_w"], np.concatenate([c[1] for c in chunks]))
    assert f.events()[0]["kind"] == "limit" and f.meta["name"] == "x"
    f.check_complete()
    with pytest.raises(ConfigError, match="already holds a run"):
        RunRecorder(tmp_path)


def test_truncated_csv_is_not_read_as_complete(tmp_path):
    r = Recording({"t": np.arange(5.0), "w": np.ones(5)}, meta={"n_steps": 5})
    p = r.to_csv(tmp_path / "r.csv")
    assert len(Recording.from_csv(p)) == 5
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:-2]) + "\n" + lines[-2][:3] + "\n")  # last row cut, one row lost
    with pytest.raises(ConfigError, match="r\\.csv: .*(not a complete recording|truncated)"):
        Recording.from_csv(p)
    p.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(ConfigError, match="4 rows but its metadata says n_steps: 5; the file is truncated"):
        Recording.from_csv(p)


def _start(tmp_path, table_fmu):
    cfg = tmp_path / "long.toml"
    cfg.write_text(LONG + f'\n[source]\nfmu = "{table_fmu}"\n')
    out = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "ratetable.cli", "run", str(cfg), "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, out


def _wait_rows(out: Path, rows: int, proc, timeout: float = 240.0) -> tuple[Path, int]:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        dirs = [d for d in out.glob("*_long") if (d / "status.json").is_file()] if out.is_dir() else []
        if dirs:
            try:
                st = json.loads((dirs[0] / "status.json").read_text())
            except (json.JSONDecodeError, OSError):
                st = {}
            if st.get("rows", 0) >= rows:
                return dirs[0], st["rows"]
        time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"the run did not reach {rows} rows in {timeout} s")


def test_kill_9_keeps_the_frames_up_to_about_a_second_before(tmp_path, table_fmu):
    proc, out = _start(tmp_path, table_fmu)
    try:
        run_dir, seen = _wait_rows(out, 3000, proc)
        time.sleep(1.0)  # the rows seen here were reported by the writer >= 1 s before the kill
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    f = RunFolder(run_dir)
    assert f.state == "incomplete"
    n = f.rows
    assert n >= seen, (n, seen)
    rec = f.recording()
    assert np.all(np.diff(rec.t) > 0) and rec.t[0] == 0.0 and len(rec) == n
    # the replay reproduces the live estimates of that part, bit for bit
    res = subprocess.run([sys.executable, "-m", "ratetable.cli", "replay", str(run_dir), "--out",
                          str(tmp_path / "replay"), "--no-progress"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"w_est: {n} samples, bit-identical to the live run" in res.stdout


def test_ctrl_c_stops_cleanly_marks_interrupted_and_exits_130(tmp_path, table_fmu):
    proc, out = _start(tmp_path, table_fmu)
    run_dir, _ = _wait_rows(out, 2000, proc)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr and "interrupt" in stderr
    assert "interrupted:" in stdout and "periods recorded" in stdout
    f = RunFolder(run_dir)
    assert f.state == "interrupted"
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["state"] == "interrupted" and 2000 <= s["n_steps"] < s["planned_steps"] == 120000
    assert s["n_steps"] == f.rows == len(Recording.from_csv(run_dir / "recording.csv"))
    assert s["segments"][1]["n"] > 0  # the summary covers the part run (segment 0 is all transient)


def test_limit_hits_are_recorded_as_events(table_fmu, tmp_path):
    """A 100 deg/s step saturates the PI's command (v_limit) and drives the current into the fold-back."""
    from ratetable.source.fmu_table import CURRENT_LIMIT_FRACTION
    from ratetable.compose import build_run
    from ratetable.config.loader import loads

    cfg = loads("[sensors]\nenabled = false\n[reference]\nsegments = [{rate_dps = 100.0, duration = 0.5}]\n", "s.toml")
    with build_run(cfg, fmu_path=table_fmu) as run:
        f = run.runner.run(run.duration, RunRecorder(tmp_path / "r"), chunk=100)
        i_max = run.source.properties["I_max"]
    rec = f.recording()
    kinds = {e["kind"] for e in f.events()}
    assert {"command_limit", "current_limit"} <= kinds
    first = min(e["t"] for e in f.events() if e["kind"] == "current_limit")
    assert first == rec.t[np.argmax(np.abs(rec["i_motor"]) >= CURRENT_LIMIT_FRACTION * i_max)]
    n_cmd = sum(e["samples"] for e in f.events() if e["kind"] == "command_limit")
    assert n_cmd == int(np.sum(np.abs(rec["v_cmd"]) >= run.controller.v_limit * (1 - 1e-12)))


def test_an_error_in_a_period_keeps_the_frames_before_it_and_marks_the_folder_failed(table_fmu, tmp_path):
    from ratetable.errors import SimulationError
    from ratetable.loop import LoopRunner
    from ratetable.plant import Plant
    from ratetable.source.fmu_table import FmuTable

    class Breaks:
        dt = 1e-3

        def reset(self):
            pass

        def update(self, t, frame):
            if t >= 0.35:
                raise SimulationError(f"controller gave up at t = {t}")
            return 1.0

    with FmuTable(Plant(table_fmu)) as table:
        with pytest.raises(SimulationError, match="gave up"):
            LoopRunner(table, Breaks()).run(1.0, RunRecorder(tmp_path / "r"), chunk=100)
    f = RunFolder(tmp_path / "r")
    assert f.state == "failed" and f.rows == 350
    assert f.status["run"]["error"].startswith("SimulationError") and f.events()[-1]["kind"] == "failed"
    np.testing.assert_array_equal(f.recording()["v_cmd"], np.ones(350))
