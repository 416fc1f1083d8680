"""RK4 inside the amplifier's current limit: the post-run warning (ratetable.preflight.rk4_limit_warning)
against the independent reference loop.

Scenario: PI on the true rate (default gains), steps to +0.5 and -0.3 rad/s, 0.8 s at 1 kHz: the command
sits at its clamp and the current in the fold-back (about 9.3 A of I_max 10 A), where the electrical pole
grows from -R/L to about -1e4 1/s.  The warning must be given exactly when the product's loop is
inaccurate there, and the step it suggests must make the loop accurate again.
"""

from __future__ import annotations

import numpy as np
import pytest

from _support.reference_loop import reference_closed_loop
from ratetable.config.loader import load_config
from ratetable.loop import LoopRunner, PIRateController, Segment, SegmentSchedule
from ratetable.plant import Plant
from ratetable.preflight import rk4_limit_warning
from ratetable.source.fmu_table import FmuTable

DT, N = 1e-3, 800
SCHED = SegmentSchedule([Segment("hold", 0.4, 0.5), Segment("hold", 0.4, -0.3)])


SEGMENTS = '[reference]\nsegments = [{ kind = "hold", rate_dps = 28.6, duration = 0.4 }]\n'


def _pi():
    return PIRateController(SCHED, DT, feedback="w")


@pytest.fixture(scope="module")
def params(table_fmu):
    with Plant(table_fmu) as p:
        return dict(p.parameters)


@pytest.fixture(scope="module")
def reference(params):
    c = _pi()
    return reference_closed_loop(params, SCHED, dt=DT, n=N, kp=c.kp, ki=c.ki, v_limit=c.v_limit,
                                 t_track=c.t_track, rtol=1e-10, atol=1e-14)


def _loop(table_fmu, h):
    with FmuTable(Plant(table_fmu, solver="rk4", max_step=h), noise=None) as table:
        rec = LoopRunner(table, _pi(), rate=1 / DT).run(N * DT)
        sub = table.plant.solver.substeps(DT)
    x = np.column_stack([rec["phi"], rec["w"], rec["i_motor"]])
    return x, DT / sub, float(np.max(np.abs(rec["i_motor"])))


def _rel_err(x, ref):
    return np.abs(x - ref.x[:-1]).max(axis=0) / np.abs(ref.x).max(axis=0)


def _cfg(tmp_path, h):
    p = tmp_path / "c.toml"
    p.write_text(f"[loop]\nrk4_max_step = {h!r}\n{SEGMENTS}")
    return load_config(p)


def test_warning_exactly_when_inaccurate(table_fmu, params, reference, tmp_path):
    assert np.abs(reference.x[:, 2]).max() > 0.9 * params["I_max"]  # the scenario does reach the limit
    x, h, i_peak = _loop(table_fmu, 2.5e-4)
    err = _rel_err(x, reference)
    warn = rk4_limit_warning(_cfg(tmp_path, 2.5e-4), params, i_peak, h)
    assert warn is not None and "rk4_max_step" in warn
    assert err[2] > 1e-2  # the default step: the current is off by more than 1 % of its peak

    h_ok = float(warn.split("rk4_max_step <= ")[1].split()[0])
    x2, h2, i_peak2 = _loop(table_fmu, h_ok)
    err2 = _rel_err(x2, reference)
    assert rk4_limit_warning(_cfg(tmp_path, h_ok), params, i_peak2, h2) is None
    # the suggested step: at least 30x more accurate on the current, and within 1e-3 of its peak
    assert err2[2] < err[2] / 30 and err2[2] < 1e-3, (err, err2)


def test_no_warning_outside_the_limit(params, tmp_path):
    # at half the current limit the fold-back adds < 0.1 Ohm: RK4's factor for the mode is within 1e-4
    assert rk4_limit_warning(_cfg(tmp_path, 2.5e-4), params, 0.5 * params["I_max"], 2.5e-4) is None
    # other solvers are not judged
    p = tmp_path / "cv.toml"
    p.write_text(f'[loop]\nsolver = "cvode"\n{SEGMENTS}')
    assert rk4_limit_warning(load_config(p), params, params["I_max"], 2.5e-4) is None
