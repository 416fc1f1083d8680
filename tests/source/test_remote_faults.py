"""Link faults against the real emulator (subprocess, loopback): every fault the emulator injects into the data
stream is detected by RemoteTable, counted, recorded as a ``link`` event in the run folder's events.jsonl and
never handed to the estimator (fusion); a stream the table closes ends the run cleanly with a clear error and
the frames before it kept.

The reference is the emulator's own log of what it injected (``SIM:FAULT:LOG?``: kind, stream seq, table
sample), read after the run: it is produced by the emulator's sender, independently of the driver's detection.
The loop feeds back the fused estimate (LSQ: no log-density tables to build at the start); 10 ms of wall time
per period leave the host time to keep up on a loaded machine.
Free-running (1 kHz at ``--speed 0.1``; in lockstep a lost frame would leave the table waiting for its answer).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from ratetable.config.loader import loads as loads_config
from ratetable.emulator.process import running_emulator
from ratetable.errors import ConfigError, DriverError
from ratetable.hardware import TableDriver

DURATION = 0.5   # s of table time
RATE = 1000.0    # Hz
SPEED = 0.1


def _config(source: str, name: str = "faults") -> str:
    return f'''
[run]
name = "{name}"
duration = {DURATION}
plots = false
csv = false
[source]
{source}
[loop]
rate = {RATE}
feedback = "w_est"
[sensors]
seed = 7
[fusion]
method = "lsq"
[reference]
segments = [{{rate_dps = 2.0, duration = {DURATION}, settle = 0.3}}]
'''


@pytest.fixture(scope="module")
def table_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "table.toml"
    path.write_text(_config('kind = "fmu"'))
    return path


def _run_job(address, out, name="faults"):
    from ratetable.compose import run_job

    return run_job(loads_config(_config(f'kind = "remote"\naddress = "{address}"', name), "remote.toml"), out,
                   progress=False)


def test_every_injected_fault_is_detected_recorded_and_never_fused(table_config, table_fmu, tmp_path):
    n = int(round(DURATION * RATE))
    until = n - 10  # the last frames of the run unfaulted: every fault injected is one the host must have seen
    faults = ["drop=0.02", "corrupt=0.02", "duplicate=0.02", "reorder=0.02", "seed=5", f"until={until}"]
    args = ["--speed", str(SPEED)] + [a for f in faults for a in ("--fault", f)]
    with running_emulator(*args, config=table_config, fmu=table_fmu) as address:
        res = _run_job(address, tmp_path)
        with TableDriver(address, timeout=5.0) as drv:
            log = json.loads(drv.query("SIM:FAULT:LOG?"))
    assert res.summary["state"] == "complete"
    folder = res.recording
    link = folder.status["run"]["link"]
    events = [e for e in folder.events() if e["kind"] == "link"]
    rec = folder.recording(["t", "gyro_w", "enc_phi", "w_est", "v_cmd"])
    assert len(rec["t"]) == n
    seen = log
    assert all(0 < k < until for _, _, k in seen)
    by = {kind: [(seq, k) for kk, seq, k in seen if kk == kind] for kind in ("drop", "corrupt", "duplicate",
                                                                             "reorder")}
    print({k: len(v) for k, v in by.items()}, link)
    assert all(by.values()), f"the seed injected no fault of some kind: {by}"
    assert link["crc"] == len(by["corrupt"])
    assert link["duplicate"] == len(by["duplicate"])
    assert link["reordered"] == len(by["reorder"])
    # dropped, corrupted and held-back frames are skipped in seq; a held-back one arrives after, and is late
    assert link["skipped"] == len(by["drop"]) + len(by["corrupt"]) + len(by["reorder"])
    lost = sorted(k for kind in ("drop", "corrupt", "reorder") for _, k in by[kind])
    assert link["missing_periods"] == len(lost)
    # every fault is an event with its kind, and a CRC failure carries the raw frame
    counts = {f: sum(e["fault"] == f for e in events) for f in ("crc", "duplicate", "reordered", "gap")}
    assert counts["crc"] == link["crc"] and counts["duplicate"] == link["duplicate"]
    assert counts["reordered"] == link["reordered"] and counts["gap"] == link["gap"]
    for e in events:
        if e["fault"] == "crc":
            assert len(bytes.fromhex(e["raw"])) == 34 + 8 * 5 + 4
    # never fused: the rows of the lost samples hold no reading, and the estimate there is the one held from
    # the sample before (the estimator was not updated); every other row is a real, finite reading
    miss = np.isnan(rec["gyro_w"])
    assert sorted(np.flatnonzero(miss).tolist()) == lost
    assert np.all(np.isnan(rec["enc_phi"][miss]))
    assert np.all(np.isfinite(rec["gyro_w"][~miss])) and np.all(np.isfinite(rec["w_est"]))
    for k in lost:
        assert rec["w_est"][k] == rec["w_est"][k - 1]
    np.testing.assert_allclose(rec["t"], np.arange(n) / RATE, rtol=0, atol=1e-12)
    # how well the loop flew is test_remote.py's matter (late commands on a loaded machine); reported here
    late = folder.status["run"]["late_commands"]
    print(f"{late} late commands of {n}; host time per period {folder.status['run'].get('host_period_s')}")


def test_a_closed_stream_stops_the_run_cleanly_with_what_was_saved(table_config, table_fmu, tmp_path):
    close_after = 200
    with running_emulator("--speed", str(SPEED), "--fault", f"close_after={close_after}", config=table_config,
                          fmu=table_fmu) as address:
        with pytest.raises(DriverError) as info:
            _run_job(address, tmp_path, name="closed")
    msg = str(info.value)
    print(msg)
    assert "the table closed the connection" in msg and "[data stream: last frame seq" in msg
    # the stream carried frames 0 .. close_after - 1; the host had read some of them (it may lag behind the
    # table; what was still in flight is lost with the connection): those periods are kept
    m = re.search(r"failed after (\d+) periods; they are kept in (\S+), marked failed", msg)
    assert m, msg
    rows = int(m.group(1))
    assert 0 < rows <= close_after
    from ratetable.runfolder import RunFolder

    run_dir = next(p for p in tmp_path.iterdir() if p.is_dir() and p.name.endswith("closed"))
    folder = RunFolder(run_dir)
    assert folder.state == "failed"
    rec = folder.recording(["t", "gyro_w"])
    assert str(run_dir) == m.group(2).rstrip(",")
    assert len(rec["t"]) == rows and np.all(np.isfinite(rec["gyro_w"]))
    failed = [e for e in folder.events() if e["kind"] == "failed"]
    assert failed and "closed the connection" in failed[0]["error"]


def _pi_run(address, seconds, timeout=5.0):
    from ratetable.loop.controllers import PIRateController
    from ratetable.loop.runner import LoopRunner
    from ratetable.source.remote import RemoteTable

    with RemoteTable(address, timeout=timeout) as src:
        rec = LoopRunner(src, PIRateController(lambda t: 0.01745, 1e-3)).run(seconds)
        return rec, src


def test_delayed_frames_are_late_commands_and_a_stall_beyond_the_timeout_ends_the_run(table_config, table_fmu):
    # delay: every frame intact and in order; the host's answer to a held frame misses its period
    with running_emulator("--speed", "0.2", "--fault", "delay=0.01", "--fault", "delay_s=0.05", "--fault",
                          "seed=2", "--fault", "until=450", config=table_config, fmu=table_fmu) as address:
        rec, src = _pi_run(address, 0.5)
        with TableDriver(address, timeout=5.0) as drv:
            log = json.loads(drv.query("SIM:FAULT:LOG?"))
    delayed = sorted(k for kind, _, k in log if kind == "delay")
    assert delayed and sum(src.link.values()) == 0 and np.all(np.isfinite(rec["gyro_w"]))
    late = set(src.late_periods)
    # the table flags the frame after the period whose command came late: a frame held 50 ms (10 periods at
    # --speed 0.2) leaves its period without the answer.  Only for a hold that starts with the stream caught
    # up: a frame held while the frames before it still wait behind an earlier hold (less than 20 periods
    # after it) may be released with them, and whether its own answer misses depends on the machine's load
    isolated = [k for i, k in enumerate(delayed) if i == 0 or k - delayed[i - 1] > 20]
    missed = [k for k in isolated if k in late or k - 1 in late]
    print(f"{len(delayed)} frames delayed ({len(isolated)} isolated), {src.late} late commands; isolated "
          f"delayed frames whose command was late: {len(missed)}")
    assert isolated and missed == isolated
    # the 9 periods a hold leaves the table owing run as soon as the host answers each, not back to back with
    # no time for it (which made every one of them late whatever the host did: docs/protocol.md, "Timing: one
    # period"); the host answers in ~0.2 ms of the 5 ms it has, so most of them must be on time
    owed = [k + j for k in isolated for j in range(1, 10)]
    late_owed = sum(p in late for p in owed)
    print(f"periods owed after the isolated holds: {len(owed)}, late {late_owed}")
    assert late_owed < len(owed) / 2
    # stall: the controller hangs 2 s at sample 100; the driver's timeout (1 s) ends the run, naming it
    with running_emulator("--speed", "1", "--fault", "stall_s=2", "--fault", "stall_at=100", config=table_config,
                          fmu=table_fmu) as address:
        with pytest.raises(DriverError, match=r"no data frame within the timeout.*last frame seq 100, sample 100"):
            _pi_run(address, 0.5, timeout=1.0)


def test_late_commands_are_all_reported_per_chunk_while_the_kept_list_stays_bounded(table_config, table_fmu,
                                                                                     tmp_path, monkeypatch):
    """Delayed frames make late commands; with the run's list of late periods capped at 3, the chunks'
    late_command events still count every one (their samples sum to the exact count) and the list stops at 3."""
    import ratetable.source.remote as remote
    from ratetable.loop.controllers import PIRateController
    from ratetable.loop.runner import LoopRunner
    from ratetable.runfolder import RunRecorder

    monkeypatch.setattr(remote, "MAX_LATE_KEPT", 3)
    with running_emulator("--speed", "0.2", "--fault", "delay=0.02", "--fault", "delay_s=0.05", "--fault",
                          "seed=3", "--fault", "until=1900", config=table_config, fmu=table_fmu) as address:
        with remote.RemoteTable(address) as src:
            folder = LoopRunner(src, PIRateController(lambda t: 0.01745, 1e-3)).run(
                2.0, RunRecorder(tmp_path / "late"))
    ev = [e for e in folder.events() if e["kind"] == "late_command"]
    print(f"{src.late} late commands in {len(ev)} chunk events; kept {list(src.late_periods)}")
    assert src.late > 3 and len(src.late_periods) == 3
    assert sum(e["samples"] for e in ev) == src.late == folder.status["run"]["late_commands"]
    assert all(1 <= len(e["periods"]) <= min(100, e["samples"]) for e in ev)
    assert list(src.late_periods) == [p for e in ev for p in e["periods"]][:3]


def test_a_host_fallen_behind_the_table_stops_the_run_and_the_table(table_config, table_fmu, tmp_path):
    """A frame held 0.4 s of wall time at --speed 0.2 puts the host 80 ms of table time behind (it answers ever
    older frames until it has caught up): with max_lag_s = 0.02 the run stops with an error saying so, keeps
    its folder and the table is stopped (its own controller brings it to rest); with max_lag_s = None the same
    link flies on, and its largest lag is in the metadata, about the hold's 80 ms."""
    import ratetable.source.remote as remote
    from ratetable.loop.controllers import PIRateController
    from ratetable.loop.runner import LoopRunner
    from ratetable.runfolder import RunFolder, RunRecorder

    faults = ["--fault", "delay=0.004", "--fault", "delay_s=0.4", "--fault", "seed=5", "--fault", "until=300"]
    for bad in (0, -1.0, float("nan"), "1"):
        with pytest.raises(ConfigError, match="max_lag_s"):
            remote.RemoteTable("127.0.0.1:1", max_lag_s=bad)
    with running_emulator("--speed", "0.2", *faults, config=table_config, fmu=table_fmu) as address:
        with remote.RemoteTable(address, max_lag_s=0.02) as src:
            with pytest.raises(DriverError, match=r"fell behind the table by .* s of table time"):
                LoopRunner(src, PIRateController(lambda t: 0.01745, 1e-3)).run(1.0, RunRecorder(tmp_path / "f"))
        with TableDriver(address, timeout=5.0) as drv:
            mode = drv.query(":MODE?")
    folder = RunFolder(tmp_path / "f")
    assert folder.state == "failed" and 0 < folder.rows < 1000
    assert mode != "HOST", mode  # the host's stop reached the table
    with running_emulator("--speed", "0.2", *faults, config=table_config, fmu=table_fmu) as address:
        with remote.RemoteTable(address, max_lag_s=None) as src:
            rec = LoopRunner(src, PIRateController(lambda t: 0.01745, 1e-3)).run(1.0)
        with TableDriver(address, timeout=5.0) as drv:
            held = sum(1 for kind, _, k in json.loads(drv.query("SIM:FAULT:LOG?")) if kind == "delay" and k < 1000)
    lag = rec.meta["host_lag_max_s"]
    print(f"largest host lag {lag * 1e3:.1f} ms of table time; {held} frames held; {src.late} late commands")
    # one hold puts the host 0.4 s * 0.2 = 80 ms behind; holds while behind add up; 50 ms for the load
    assert len(rec["t"]) == 1000 and held >= 1 and 0.8 * 0.08 <= lag <= held * 0.08 + 0.05


def test_max_lag_s_in_the_config():
    """[source] max_lag_s reaches RemoteTable (0: never); it is refused on another source kind, and a
    negative value is refused naming the key."""
    base = ('[reference]\nsegments = [{kind = "hold", rate_dps = 1.0, duration = 0.1}]\n'
            '[source]\nkind = "remote"\naddress = "127.0.0.1:1"\n')
    assert loads_config(base, "r.toml").source["max_lag_s"] == 0.5
    assert loads_config(base + "max_lag_s = 0\n", "r.toml").source["max_lag_s"] == 0.0
    with pytest.raises(ConfigError, match=r"r.toml.*max_lag_s.*>= 0"):
        loads_config(base + "max_lag_s = -1\n", "r.toml")
    with pytest.raises(ConfigError, match=r"f.toml: \[source\] max_lag_s: used only by kind = 'remote'"):
        loads_config(base.split("[source]")[0] + "[source]\nmax_lag_s = 1.0\n", "f.toml")
    from ratetable.compose import build_run

    with running_emulator("--lockstep") as address:
        for text, want in (("max_lag_s = 2.5\n", 2.5), ("max_lag_s = 0\n", None), ("", 0.5)):
            cfg = loads_config('[reference]\nsegments = [{kind = "hold", rate_dps = 1.0, duration = 0.1}]\n'
                               f'[source]\nkind = "remote"\naddress = "{address}"\n' + text, "r.toml")
            with build_run(cfg) as run:
                assert run.source.max_lag_s == want
