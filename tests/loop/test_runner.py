"""Loop runner: ordering within a period, noise feed, recording, fast path = generic path."""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.loop import LoopRunner, PIRateController, Recording
from ratetable.sensors import NOISE_INPUTS
from ratetable.loop.recorder import UNITS
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable

DT = 1e-3
SCALES = np.array([2e-6, 1e-5, 1e-4, 1e-4])  # n_enc [rad], n_gyro [rad/s], n_at, n_ac [g]


class BlockNoise:
    """Motion-independent Gaussian noise, one block per run."""

    per_step = False

    def __init__(self, seed):
        self.seed = seed

    def reset(self, n, dt):
        self.rng = np.random.default_rng(self.seed)
        self.all = self.rng.normal(size=(n, 4)) * SCALES  # a function of the sample index, as the protocol asks

    def parameters(self):
        return {"b_g": 1e-5, "M_g": 1.0002}

    def block(self, start, n):
        return self.all[start:start + n]


class AngleNoise(BlockNoise):
    """Per-step noise that depends on the true angle (like encoder quantisation)."""

    per_step = True

    def reset(self, n, dt):
        super().reset(n, dt)
        self.phis = []

    def sample(self, k, phi):
        self.phis.append(phi)
        return (1e-3 * phi + 1e-7 * k, *(self.rng.normal(size=3) * SCALES[1:]))


class Spy:
    """Records what it is given; constant command."""

    def __init__(self, dt):
        self.dt = dt

    def reset(self):
        self.seen = []

    def update(self, t, m):
        self.seen.append((t, dict(m)))
        return 0.5 + 0.1 * np.sin(40 * t)


def _pi():
    return PIRateController(lambda t: 0.02 * min(t / 0.05, 1.0), DT)


def test_noise_is_fed_and_read_in_the_same_sample(table_fmu):
    with Plant(table_fmu) as p:
        rec = LoopRunner(FmuTable(p, noise=BlockNoise(1)), _pi()).run(0.2)
    params = rec.meta["parameters"]
    # encoder: enc_phi = phi + n_enc (no systematic error by default), same sample
    np.testing.assert_allclose(rec["enc_phi"] - rec["phi"], rec["n_enc"], rtol=0, atol=1e-15)
    # gyro: gyro_w = M_g w + b_g + n_gyro with the per-run draws applied
    np.testing.assert_allclose(rec["gyro_w"], params["M_g"] * rec["w"] + params["b_g"] + rec["n_gyro"],
                               rtol=0, atol=1e-15)
    assert np.std(rec["n_gyro"]) == pytest.approx(SCALES[1], rel=0.1)


def test_controller_sees_exactly_the_recorded_sample(table_fmu):
    spy = Spy(DT)
    with Plant(table_fmu) as p:
        rec = LoopRunner(FmuTable(p, noise=BlockNoise(2)), spy).run(0.05)
    assert len(spy.seen) == len(rec) == 50
    for k, (t, m) in enumerate(spy.seen):
        assert t == k * DT == rec.t[k]
        for name in p.output_names:
            assert m[name] == rec[name][k]
        assert rec["v_cmd"][k] == 0.5 + 0.1 * np.sin(40 * t)


def test_per_step_noise_gets_the_true_angle(table_fmu):
    noise = AngleNoise(3)
    with Plant(table_fmu) as p:
        rec = LoopRunner(FmuTable(p, noise=noise), _pi()).run(0.1)
    np.testing.assert_array_equal(noise.phis, rec["phi"])
    np.testing.assert_allclose(rec["n_enc"], 1e-3 * rec["phi"] + 1e-7 * np.arange(100), rtol=1e-15)


def test_fast_path_equals_generic_path(table_fmu):
    recs = []
    for backend in ("c", "python"):
        with Plant(table_fmu, backend=backend) as p:
            rec = LoopRunner(FmuTable(p, noise=BlockNoise(4), tau_dist=lambda t: 0.01 * np.sin(10 * t)), _pi()).run(0.15)
        assert rec.meta["fast_path"] == (backend == "c")
        recs.append(rec)
    for name in ("phi", "w", "i_motor", "gyro_w", "v_cmd", "tau_dist", *NOISE_INPUTS):
        np.testing.assert_allclose(recs[0][name], recs[1][name], rtol=1e-12, atol=1e-18, err_msg=name)


def test_recording_csv_round_trips_exactly(table_fmu, tmp_path):
    with Plant(table_fmu) as p:
        rec = LoopRunner(FmuTable(p, noise=BlockNoise(5)), _pi()).run(0.05)
    path = rec.to_csv(tmp_path / "signals.csv")
    back = Recording.from_csv(path)
    assert back.columns == rec.columns and set(rec.columns) <= set(UNITS)
    for c in rec.columns:
        np.testing.assert_array_equal(back[c], rec[c])
    assert back.final_state == rec.final_state
    assert back.meta["n_steps"] == 50
    units_line = [ln for ln in path.read_text().splitlines() if ln.startswith("# units:")][0]
    assert units_line.split(": ")[1].split(",")[:3] == ["s", "rad/s", "V"]


def test_mismatched_controller_period_is_rejected(table_fmu):
    with Plant(table_fmu) as p:
        with pytest.raises(ConfigError, match="does not match the loop rate"):
            LoopRunner(FmuTable(p), PIRateController(lambda t: 0.0, 2e-3), rate=1000.0)
