"""RemoteTable in host loop against the real emulator (subprocess, loopback): the same run config, with one
``[source]`` change, gives the same trajectory as on the in-process simulated table.

Lockstep: every period waits for its command frame, so the emulator's FmuTable sees exactly the commands the
in-process run computes; the frames carry float64 values unchanged; the trajectory must agree to 1e-9
relative (in practice bit for bit).

Free-running at ``--speed``: a command is applied in its period when it reaches the table within the period's
wall time ``dt / speed`` (2 ms here) of its frame going out; otherwise the table holds the previous command for
one period and flags the next frame ``cmd_late``.  Whether that happens is a matter of the round trip (frame
out, the host's estimator and controller, command back: p50 ~0.2 ms on loopback, but the OS runs a process
several ms late now and then when other jobs share the 2 cores), so the test does not assume it never does: up
to the first late command the run must equal the in-process one to 1e-9; after it, the deviation of the rate
reading must stay within the late commands' torque impulses (:func:`_late_bound`).  Fewer than half the
commands may be late: the host's own time per period is ~0.2 ms of the 2 ms, so a host late in half its
periods is not keeping up at all (docs/protocol.md, "Timing: one period", measured: 13-37 late of 800 at load
average 2.3-4.2 from other jobs, 19-86 with a one-core spin beside them).  The count and the measured host
times are printed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.emulator.process import running_emulator
from ratetable.compose import build_run
from ratetable.config.loader import loads as loads_config
from ratetable.hardware import protocol as P
from ratetable.profiles import Profile
from ratetable.source.remote import HOST_BIN_S

COLUMNS = ("t", "i_motor", "enc_phi", "gyro_w", "acc_t", "acc_c", "w_ref", "v_cmd")
DURATION = 0.8   # s of table time


@pytest.fixture(scope="module")
def profile_csv(tmp_path_factory):
    # w = A/2 (1 - cos om t): from rest, 5 deg/s peak; v_ff = 0 (the PI alone flies it)
    A, F, H, T = math.radians(5.0), 1.0, 2.5e-3, 1.0
    om = 2 * math.pi * F
    t = np.arange(0.0, T + H / 2, H)
    w = 0.5 * A * (1 - np.cos(om * t))
    phi = 0.5 * A * (t - np.sin(om * t) / om)
    a = 0.5 * A * om * np.sin(om * t)
    path = tmp_path_factory.mktemp("prof") / "sine.csv"
    Profile(t, phi, w, a, np.zeros_like(t)).to_csv(path)
    return path


def _config(profile_csv, source: str, feedback: str = "w_est") -> str:
    return f'''
[run]
name = "remote"
duration = {DURATION}
[source]
{source}
[loop]
rate = 1000.0
feedback = "{feedback}"
[sensors]
seed = 7
[fusion]
method = "pm"
[reference]
profile = "{profile_csv.as_posix()}"
'''


def _run(text: str, where: str, fmu=None):
    cfg = loads_config(text, where)
    with build_run(cfg, fmu_path=fmu) as run:
        rec = run.execute()
        run.params = dict(run.source.properties)
        return rec, run


def _assert_same(a, b, cols, upto=None, rtol=1e-9):
    for c in cols:
        x, y = a[c][:upto], b[c][:upto]
        assert x.shape == y.shape, c
        scale = max(float(np.max(np.abs(y))), 1e-300)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * scale, err_msg=c)


@pytest.fixture(scope="module")
def fmu_config(tmp_path_factory, profile_csv):
    path = tmp_path_factory.mktemp("cfg") / "table.toml"
    path.write_text(_config(profile_csv, 'kind = "fmu"'))
    return path


@pytest.fixture(scope="module")
def in_process(fmu_config, profile_csv, table_fmu):
    rec, _ = _run(fmu_config.read_text(), str(fmu_config), table_fmu)
    return rec


@pytest.fixture(scope="module")
def lockstep(fmu_config, table_fmu):
    with running_emulator("--lockstep", config=fmu_config, fmu=table_fmu) as address:
        yield address


def test_host_loop_in_lockstep_flies_the_in_process_trajectory(lockstep, profile_csv, in_process):
    address = lockstep
    rec, run = _run(_config(profile_csv, f'kind = "remote"\naddress = "{address}"'), "remote.toml")
    assert rec.meta["source"] == "remote"
    src = rec.meta
    assert src["address"] == address and src["idn"].startswith(f"{P.IDN_MANUFACTURER},{P.IDN_MODEL}")
    assert not rec.has("w")  # a table streams no truth
    n = int(round(DURATION * 1000))
    assert len(rec["t"]) == n
    _assert_same(rec, in_process, COLUMNS + ("w_est",))
    assert run.source.late == 0 and run.source.frames == n
    # the profile was flown: 5 deg/s peak reached around t = 0.5 s
    assert abs(math.degrees(float(np.max(in_process["w"]))) - 5.0) < 0.1


def _late_bound(params, v, late, dt):
    """Bound of |gyro_w - gyro_w_lockstep| after late commands: a late command holds v_{k-1} instead of v_k
    over one period; the current error it drives has integral at most |dv| dt / R (the L/R lag and the
    back-EMF only reduce it), so the rate error is at most kt |dv| dt / (R J) per late period; the PI loop is
    linear around the trajectory and returns a disturbance impulse to 0 with a peak below twice the impulse
    (margin for its overshoot); the bound is the sum over late periods."""
    dv = np.abs(np.diff(v, prepend=0.0))
    return 2.0 * params["kt"] * float(np.sum(dv[late])) * dt / (params["R"] * params["J"])


def test_free_running_host_loop_matches_within_the_late_commands(fmu_config, profile_csv, table_fmu):
    text_f = _config(profile_csv, 'kind = "fmu"', feedback="gyro_w")
    cfg_path = fmu_config.parent / "table_gyro.toml"
    cfg_path.write_text(text_f)
    ref, run_f = _run(text_f, str(cfg_path), table_fmu)
    speed = 0.5
    with running_emulator("--speed", str(speed), config=cfg_path, fmu=table_fmu) as address:
        rec, run = _run(_config(profile_csv, f'kind = "remote"\naddress = "{address}"', feedback="gyro_w"),
                        "remote.toml")
    src = rec.meta
    assert src["lockstep"] is False and src["speed"] == speed
    late = run.source.late
    n = len(rec["t"])
    print(f"free-running at --speed {speed}: {late} late commands of {n}: {run.source.late_periods[:60]}; "
          f"host time per period {src['host_period_s']}")
    assert late < n // 2, f"{late} of {n} commands late at dt/speed = {1e3 / 1000 / speed:g} ms"
    # a period whose host time alone exceeded dt / speed cannot have had its command on time: the table must
    # have flagged at least those (but the last period's flag would be in frame n, which the run never reads)
    slow = run.source.periods_over(1e-3 / speed)
    slow -= int(run.source.last_host_s / HOST_BIN_S) >= math.ceil(1e-3 / speed / HOST_BIN_S)  # periods_over's bins
    assert late >= slow, f"{slow} periods took the host longer than dt/speed, the table flagged only {late} late"
    if late == 0:
        _assert_same(rec, ref, COLUMNS)
        return
    periods = run.source.late_periods
    flags = np.zeros(n, bool)
    flags[periods] = True
    first = int(periods[0]) + 1  # frames up to that period's end are the lockstep ones
    _assert_same(rec, ref, COLUMNS, upto=first)
    bound = _late_bound(run_f.params, rec["v_cmd"], flags, 1e-3)
    dev = float(np.max(np.abs(rec["gyro_w"] - ref["gyro_w"])))
    print(f"max |gyro_w - lockstep| = {dev:.3g} rad/s, bound {bound:.3g} rad/s")
    assert dev <= bound


def test_ratetable_run_records_the_tables_identity_and_address(lockstep, profile_csv, tmp_path, in_process):
    import json

    from ratetable.compose import run_job

    text = _config(profile_csv, f'kind = "remote"\naddress = "{lockstep}"').replace(
        '[run]\n', '[run]\nplots = false\ncsv = false\n')
    res = run_job(loads_config(text, "remote.toml"), tmp_path, progress=False)
    meta = json.loads((res.run_dir / "meta.json").read_text())
    assert meta["table"]["address"] == lockstep and meta["table"]["idn"].startswith(P.IDN_MANUFACTURER)
    assert meta["source"]["kind"] == "remote" and meta["source"]["idn"] == meta["table"]["idn"]
    assert res.summary["state"] == "complete"
    # the recorded frames are the in-process run's (a second run on the same table: *RST makes it repeat)
    got = res.recording.recording(["t", "gyro_w", "w_est", "v_cmd"])
    _assert_same(got, in_process, ("t", "gyro_w", "w_est", "v_cmd"))


def test_rate_mismatch_is_refused_by_name(lockstep, profile_csv):
    from ratetable.errors import ConfigError

    text = _config(profile_csv, f'kind = "remote"\naddress = "{lockstep}"').replace("rate = 1000.0", "rate = 500.0")
    with pytest.raises(ConfigError, match=r"differs from the table's loop rate 1000 Hz.*\[loop\] rate = 1000"):
        _run(text, "remote.toml")


def test_table_loop_flies_the_profile_and_the_fused_estimate_keeps_its_law(fmu_config, profile_csv, table_fmu,
                                                                           in_process):
    """``loop = "table"``: the profile uploaded, the table's own PI flies it, the host only reads and fuses.
    With ``--truth`` the emulator streams its true rate: the fused estimate's error against it must have the
    spread the same estimator has on the in-process run of the same sensors (same seed, same laws; the
    trajectories differ only by the controller), within a factor 1.5, and its mean within 3 of that spread
    divided by sqrt(n / 50) (errors correlated over ~50 samples) of the in-process mean."""
    with running_emulator("--lockstep", "--truth", config=fmu_config, fmu=table_fmu) as address:
        rec, run = _run(_config(profile_csv, f'kind = "remote"\naddress = "{address}"\nloop = "table"'),
                        "remote.toml")
    assert rec.meta["loop"] == "table" and run.source.frames == len(rec["t"])
    assert np.all(np.isnan(rec["v_cmd"]))  # the host sent no voltage
    w, w_est = rec["w"], rec["w_est"]
    # the table flew the profile: 5 deg/s peak near t = 0.5 s, as the in-process host-loop run did
    assert abs(math.degrees(float(np.max(w))) - 5.0) < 0.2
    e_tab = w_est - w
    e_sim = in_process["w_est"] - in_process["w"]
    s_tab, s_sim = float(np.std(e_tab[50:])), float(np.std(e_sim[50:]))
    m_tab, m_sim = float(np.mean(e_tab[50:])), float(np.mean(e_sim[50:]))
    n = len(e_tab) - 50
    print(f"fused error: table loop mean {m_tab:.3g} std {s_tab:.3g} rad/s; in-process mean {m_sim:.3g} std "
          f"{s_sim:.3g} rad/s")
    assert s_sim / 1.5 < s_tab < 1.5 * s_sim
    assert abs(m_tab - m_sim) < 3 * s_sim / math.sqrt(n / 50)


def test_unreachable_table_is_a_clear_error(profile_csv):
    import socket

    from ratetable.errors import DriverError

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    where = r"remote.toml: \[source\] address: "
    with pytest.raises(DriverError, match=rf"{where}127.0.0.1:{port}: cannot connect to the table"):
        _run(_config(profile_csv, f'kind = "remote"\naddress = "127.0.0.1:{port}"'), "remote.toml")

