"""The FMU closed loop against the independent reference (hand-written ODE + PI, scipy at rtol 1e-10).

Scenario: PI on the true rate, ramp 0 -> 1 deg/s in 0.1 s, hold, step down to
0.01 deg/s; 300 periods at 1 kHz (a short horizon keeps the test fast; the
10 s figure is in bench/closed_loop.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.loop import LoopRunner, PIRateController, Segment, SegmentSchedule
from _support.reference_loop import reference_closed_loop
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable
from ratetable.units import DEG_PER_S

DT, N = 1e-3, 300
SCHED = SegmentSchedule([Segment("ramp", 0.1, 1 * DEG_PER_S), Segment("hold", 0.1, 1 * DEG_PER_S),
                         Segment("hold", 0.1, 0.01 * DEG_PER_S)])


def _pi():
    return PIRateController(SCHED, DT, feedback="w")


@pytest.fixture(scope="module")
def reference(table_fmu):
    with Plant(table_fmu) as p:
        params = p.parameters
    c = _pi()
    return reference_closed_loop(params, SCHED, dt=DT, n=N, kp=c.kp, ki=c.ki, v_limit=c.v_limit,
                                 t_track=c.t_track, rtol=1e-10, atol=1e-14)


def _states(rec):
    x = np.column_stack([rec["phi"], rec["w"], rec["i_motor"]])
    final = [rec.final_state[n] for n in ("platform.phi", "platform.w", "motor.i")]
    return np.vstack([x, final])


def _rel_err(rec, ref):
    """max over samples of |x - x_ref| per state, relative to max |x_ref| of that state."""
    return np.abs(_states(rec) - ref.x).max(axis=0) / np.abs(ref.x).max(axis=0)


def test_reference_is_converged(table_fmu, reference):
    with Plant(table_fmu) as p:
        params = p.parameters
    c = _pi()
    finer = reference_closed_loop(params, SCHED, dt=DT, n=N, kp=c.kp, ki=c.ki, v_limit=c.v_limit,
                                  t_track=c.t_track, rtol=1e-12, atol=1e-16)
    assert (np.abs(finer.x - reference.x).max(axis=0) / np.abs(finer.x).max(axis=0)).max() < 1e-9


def test_cvode_loop_agrees_with_reference_to_1e_6(table_fmu, reference):
    with Plant(table_fmu, solver="cvode", rtol=1e-10, atol=1e-14) as p:
        rec = LoopRunner(FmuTable(p), _pi()).run(N * DT)
    err = _rel_err(rec, reference)
    assert err.max() < 1e-6, err
    np.testing.assert_allclose(rec["v_cmd"], reference.v_cmd, rtol=0, atol=1e-6 * np.abs(reference.v_cmd).max())
    np.testing.assert_array_equal(rec["w_ref"], reference.w_ref)


def test_rk4_shows_fourth_order_convergence(table_fmu, reference):
    steps = [2.5e-4, 1.25e-4, 6.25e-5, 3.125e-5]
    errs = []
    for h in steps:
        with Plant(table_fmu, solver="rk4", max_step=h) as p:
            rec = LoopRunner(FmuTable(p), _pi()).run(N * DT)
        errs.append(_rel_err(rec, reference).max())
    orders = [math.log2(a / b) for a, b in zip(errs[:-1], errs[1:])]
    # the smallest error must stay far above the reference's own error (~1e-12)
    assert errs[-1] > 1e-10
    for q in orders:
        assert 3.75 < q < 4.25, (errs, orders)
