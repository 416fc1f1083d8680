"""Compiled built-in laws: the chunk-per-call loop (plant/law.c) against the per-period Python controllers.

Each case runs the same table twice, ``compiled=True`` (the runner's default; asserted to have run
compiled) and ``compiled=False`` (the per-period path, the Python controller's ``update``), and
compares every recorded column of every period to 1e-12 relative; the controller's state after the
run too.  Clamping with anti-windup, real (noisy) sensors with the encoder's angle-dependent noise,
a disturbance torque, both modes of each law, each kind of reference, each feed-forward (none, a
profile's, the model's at the measured angle, with their leads) and step events are covered.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from _support import cfmu
from ratetable.control import LQRController, ModelPIController, PIDController, PositionPIController
from ratetable.errors import ConfigError
from ratetable.loop import LoopRunner, PIRateController, ProfileReference, Segment, SegmentSchedule
from ratetable.loop.recorder import MemorySink
from ratetable.plant import Plant
from ratetable.sensors import SensorSuite
from ratetable.source.fmu_table import FmuTable
from ratetable.source.noise import SensorNoise

DT = 1e-3
RTOL = 1e-12


class BlockNoise:
    """Motion-independent Gaussian noise of the four inputs (a block source)."""

    per_step = False

    def reset(self, n, dt):
        self.all = np.random.default_rng(7).normal(size=(n, 4)) * [2e-6, 1e-5, 1e-4, 1e-4]

    def parameters(self):
        return {"b_g": 1e-5, "M_g": 1.0002}

    def block(self, start, n):
        return self.all[start:start + n]


def steps():
    """A ramp, a large step (clamps at a few volts) and a ramp down [rad/s]."""
    return SegmentSchedule([Segment("ramp", 0.1, 0.05), Segment("hold", 0.25, 3.0), Segment("ramp", 0.25, 0.5)])


def profile(w_top=12.0, a_ref=True, T=1.0):
    """A smooth profile to ``w_top`` rad/s and back in ``T`` s (``w_top T / 2`` rad: at 12 rad/s nearly a turn,
    every encoder sector)."""
    t = np.linspace(0.0, T, 101)
    w = w_top * np.sin(np.pi * t / T) ** 2
    a = w_top * np.pi / T * np.sin(2 * np.pi * t / T)
    return ProfileReference(t, w, 0.02 * w, a_ref=a if a_ref else None)


def _state(c):
    return {k: v for k, v in vars(c).items() if isinstance(v, (float, bool, type(None))) and k != "dt"}


def _both(table_fmu, make, duration, noise=None, tau=0.0):
    """(compiled recording, per-period recording, their controllers)."""
    out = []
    for compiled in (True, False):
        n = noise() if callable(noise) else None
        ctrl = make()
        with FmuTable(Plant(table_fmu), noise=n, tau_dist=tau) as table:
            runner = LoopRunner(table, ctrl, compiled=compiled)
            rec = runner.run(duration)
        assert rec.meta["compiled_law"] is compiled, runner.compiled_reason
        out.append((rec, ctrl))
    return out


def _assert_same(runs):
    (a, ca), (b, cb) = runs
    assert a.columns == b.columns and len(a) == len(b)
    for col in a.columns:
        np.testing.assert_allclose(a[col], b[col], rtol=RTOL, atol=0, equal_nan=True, err_msg=col)
    assert a.final_state.keys() == b.final_state.keys()
    np.testing.assert_allclose(list(a.final_state.values()), list(b.final_state.values()), rtol=RTOL, atol=0)
    sa, sb = _state(ca), _state(cb)
    assert sa.keys() == sb.keys()
    for k in sa:
        if isinstance(sa[k], float):
            assert sa[k] == pytest.approx(sb[k], rel=RTOL, abs=0, nan_ok=True), k
        else:
            assert sa[k] == sb[k], k


def _clamped(rec, v_limit):
    return int(np.sum(np.abs(rec["v_cmd"]) >= v_limit * (1 - 1e-12)))


def test_pi_clamps_with_anti_windup_and_a_disturbance(table_fmu):
    runs = _both(table_fmu, lambda: PIRateController(steps(), DT, kp=80.0, ki=1600.0, v_limit=6.0, feedback="w"),
                 0.6, noise=BlockNoise, tau=lambda t: 0.02 * math.sin(7.0 * t))
    rec = runs[0][0]
    assert _clamped(rec, 6.0) > 50  # the step clamps the command for tens of periods: back-calculation active
    assert np.ptp(rec["tau_dist"]) > 0.03 and np.std(rec["n_gyro"]) > 0
    _assert_same(runs)


def test_pi_on_the_gyro_with_real_sensors_and_profile_feedforward(table_fmu):
    suite = SensorSuite(T0=DT)

    def make():
        ref = profile()
        return PIRateController(ref, DT, kp=80.0, ki=1600.0, v_limit=45.0, feedback="gyro_w",
                                feedforward=ref.feedforward)

    runs = _both(table_fmu, make, 1.05, noise=lambda: SensorNoise(suite, seed=5))
    rec = runs[0][0]
    law = suite.encoder.random_law
    # the encoder noise is quantised and angle dependent: every law index was flown through
    assert set(np.unique(law.index(rec["phi"]))) == set(range(len(law.sectors) + 1))
    assert suite.encoder.quantum > 0 and np.std(rec["gyro_w"] - rec["w"]) > 0
    _assert_same(runs)


LAWS = {
    "pi-rate": lambda ref, ff, v: ModelPIController(ref, DT, kp=40.0, ki=900.0, v_limit=v, feedback="gyro_w",
                                                    feedforward=ff),
    "pi-position": lambda ref, ff, v: PositionPIController(ref, DT, kp=40.0, ki=900.0, v_limit=v, feedback="gyro_w",
                                                           angle_feedback="enc_phi", feedforward=ff),
    "pid-rate": lambda ref, ff, v: PIDController(ref, DT, mode="rate", kp=40.0, ki=900.0, kd=0.3, t_filter=4e-4,
                                                 d_weight=0.7, v_limit=v, feedback="gyro_w", feedforward=ff),
    "pid-position": lambda ref, ff, v: PIDController(ref, DT, mode="position", kp=40.0, ki=900.0, kd=0.3,
                                                     t_filter=4e-4, d_weight=0.7, v_limit=v, feedback="w",
                                                     angle_feedback="phi", feedforward=ff),
    "lqr-rate": lambda ref, ff, v: LQRController(ref, DT, mode="rate", k_w=60.0, k_i=0.2, k_z=1500.0, v_limit=v,
                                                 feedback="gyro_w", feedforward=ff),
    "lqr-position": lambda ref, ff, v: LQRController(ref, DT, mode="position", k_phi=2000.0, k_w=50.0, k_i=0.2,
                                                     k_z=3e4, v_limit=v, feedback="w", angle_feedback="enc_phi",
                                                     feedforward=ff),
}
REFS = {"segments": steps, "callable": lambda: (lambda t: 0.4 * min(t / 0.1, 1.0) + (2.0 if t >= 0.3 else 0.0)),
        "profile": lambda: profile(3.0), "profile-rate-only": lambda: profile(3.0, a_ref=False)}


CASES = [("segments", "none", 4.0), ("callable", "none", 45.0), ("profile", "profile", 45.0),
         ("profile-rate-only", "none", 3.0), ("segments", "model", 4.0), ("profile", "model", 45.0)]


@pytest.mark.parametrize("law, ref, ff, v_limit", [(law, *c) for law in sorted(LAWS) for c in CASES])
def test_designed_laws_equal_their_python_controllers(table_fmu, law, ref, ff, v_limit):
    runs = _both(table_fmu, lambda: LAWS[law](REFS[ref](), ff, v_limit), 0.6, noise=BlockNoise)
    if v_limit < 10:
        assert _clamped(runs[0][0], v_limit) > 5, "the case is meant to clamp"
    _assert_same(runs)


@pytest.mark.parametrize("ff_lead, profile_lead", [(1.5e-3, 0.0), (0.0, 5e-4)])
@pytest.mark.parametrize("law", ["pi-rate", "pid-position", "lqr-rate"])
def test_feedforward_leads(table_fmu, law, ff_lead, profile_lead):
    def make():
        c = LAWS[law](profile(3.0), "model" if ff_lead else "profile", 45.0)
        c.ff_lead, c.profile_lead = ff_lead, profile_lead
        return c

    _assert_same(_both(table_fmu, make, 0.4, noise=BlockNoise))


class OwnPI(PIRateController):
    def update(self, t, measurements):
        return 0.5 * super().update(t, measurements)


class AngleNoise(BlockNoise):
    """A per-step noise source of its own (not SensorNoise): drawn in Python per period."""

    per_step = True

    def sample(self, k, phi):
        return (1e-3 * phi, *self.all[k, 1:])


@pytest.mark.parametrize("case, why", [
    ("own update", "has its own update()"),
    ("own per-step noise", "drawn per period in Python"),
    ("python rk4", "not the C RK4"),
    ("compiled = False", "compiled = False"),
])
def test_what_keeps_the_per_period_path(table_fmu, case, why):
    ref = steps()
    ctrl = OwnPI(ref, DT, feedback="w") if case == "own update" else PIRateController(ref, DT, feedback="w")
    backend = "python" if case == "python rk4" else "c"
    noise = AngleNoise() if case == "own per-step noise" else None
    with FmuTable(Plant(table_fmu, backend=backend), noise=noise) as table:
        runner = LoopRunner(table, ctrl, compiled=case != "compiled = False")
        rec = runner.run(0.02)
    assert rec.meta["compiled_law"] is False and why in runner.compiled_reason
    assert len(rec) == 20


def test_progress_and_stop_on_the_compiled_path(table_fmu):
    seen = []
    with FmuTable(Plant(table_fmu)) as table:
        runner = LoopRunner(table, PIRateController(steps(), DT, feedback="w"), progress=lambda k, n: seen.append(k))
        rec = runner.run(2.5)
    assert rec.meta["compiled_law"] is True and seen == [0, 1000, 2000]
    assert len(rec) == 2500 and rec.meta["state"] == "complete"

    # a stop request takes effect at the end of the current call: whole chunks, marked interrupted
    def stop_at(k, n):
        if k == 1000:
            runner.request_stop()

    with FmuTable(Plant(table_fmu)) as table:
        runner = LoopRunner(table, PIRateController(steps(), DT, feedback="w"), progress=stop_at)
        rec = runner.run(5.0)
    assert rec.meta["state"] == "interrupted" and len(rec) == 2000


def test_step_events_end_the_call_and_the_solver_finishes_them(tmp_path):
    """A table whose step events move it (tests/_support/cfmu/stepped_table.c): each event returns to Python
    at its period, the solver handles it there, and the trajectory is the per-period path's."""
    fmu = cfmu.build("stepped_table", tmp_path / "st.fmu")
    runs = []
    for compiled in (True, False):
        ctrl = PIRateController(steps(), DT, kp=2.0, ki=20.0, v_limit=1.5, feedback="w")
        with FmuTable(Plant(fmu)) as table:
            rec = LoopRunner(table, ctrl, compiled=compiled).run(0.6)
            events = table.plant.fmu.n_events
        assert rec.meta["compiled_law"] is compiled
        runs.append((rec, ctrl))
        assert events > 5 and rec["y"][-1] == events  # the events happened, and each one counted
    _assert_same(runs)


def test_a_model_feedforward_that_cannot_converge_fails_the_run_alike(table_fmu):
    """Beyond the amplifier's reach the model feed-forward raises (ModelFeedForward.__call__): the compiled loop
    stops at the same period with the same error, the periods before it recorded."""
    out = []
    for compiled in (True, False):
        ctrl = ModelPIController(lambda t: 0.5 if t < 0.05 else 500.0, DT, kp=40.0, ki=900.0, feedback="w",
                                 feedforward="model")
        sink = MemorySink()
        with FmuTable(Plant(table_fmu)) as table:
            with pytest.raises(ConfigError, match="feed-forward: the amplifier cannot hold") as exc:
                LoopRunner(table, ctrl, compiled=compiled).run(0.1, sink)
        rec = sink.result()
        assert rec.meta["compiled_law"] is compiled and rec.meta["state"] == "failed"
        out.append((str(exc.value), rec))
    assert out[0][0] == out[1][0]
    assert 40 < len(out[0][1]) == len(out[1][1]) < 100
    for col in out[0][1].columns:
        np.testing.assert_array_equal(out[0][1][col], out[1][1][col], err_msg=col)
