"""PI rate controller: the difference equation, anti-windup, validation."""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.errors import ConfigError
from ratetable.loop import Controller, LoopRunner, PIRateController
from ratetable.plant import Plant
from ratetable.source.fmu_table import FmuTable


def test_pi_follows_its_difference_equation_including_the_clamp():
    rng = np.random.default_rng(5)
    dt, kp, ki, vl, tt = 1e-3, 50.0, 900.0, 1.0, 0.02
    ref = lambda t: 0.02 * np.sin(7 * t)  # noqa: E731
    ff = lambda t: 0.1 * t  # noqa: E731
    c = PIRateController(ref, dt, kp=kp, ki=ki, v_limit=vl, t_track=tt, feedback="gyro_w", feedforward=ff)
    assert isinstance(c, Controller)
    integ, n_sat = 0.0, 0
    for k in range(400):
        t = k * dt
        y = rng.normal(scale=0.03)
        v = c.update(t, {"gyro_w": y})
        e = ref(t) - y
        vs = ff(t) + kp * e + integ
        v_exp = min(max(vs, -vl), vl)
        integ += dt * (ki * e + (v_exp - vs) / tt)
        n_sat += v_exp != vs
        assert v == pytest.approx(v_exp, rel=1e-14, abs=1e-15)
        assert c.integral == pytest.approx(integ, rel=1e-12, abs=1e-15)
    assert 50 < n_sat < 350  # both regimes were exercised
    c.reset()
    assert c.integral == 0.0


def test_anti_windup_reduces_overshoot_after_saturation(table_fmu):
    """Step to 0.5 rad/s with the command clamped at 1.2 V (steady state needs ~0.8 V)."""
    dt = 1e-3
    overshoot = {}
    for name, t_track in (("anti-windup", 0.02), ("none", 1e9)):
        c = PIRateController(lambda t: 0.5, dt, kp=80.0, ki=1600.0, v_limit=1.2, t_track=t_track, feedback="w")
        with Plant(table_fmu) as p:
            rec = LoopRunner(FmuTable(p), c).run(4.0)
        assert np.mean(rec["v_cmd"] == 1.2) > 0.05  # it did saturate
        overshoot[name] = rec["w"].max() - 0.5
    assert overshoot["anti-windup"] < 0.3 * overshoot["none"], overshoot


@pytest.mark.parametrize("kw,msg", [({"kp": -1.0}, "kp"), ({"v_limit": 0.0}, "v_limit"),
                                    ({"t_track": 1e-4}, "t_track")])
def test_pi_rejects_bad_settings(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        PIRateController(lambda t: 0.0, 1e-3, **kw)
