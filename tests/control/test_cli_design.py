"""``ratetable design``: files written, gains = the library design, config-loadable, clear errors."""

from __future__ import annotations

import json
import tomllib

import pytest

from ratetable.cli import main
from ratetable.control import design, make_controller
from ratetable.control.report import read_gains
from ratetable.units import dps_to_rads


def test_design_cli_wiring_gains_plots_and_a_loadable_config(tmp_path, capsys):
    """Wiring: the written gains equal the library design's; the claimed figures (60 deg phase margin,
    20 Hz bandwidth) are the specification, checked against python-control in tests/control/test_design.py."""
    out = tmp_path / "pi"
    assert main(["design", "--kind", "pi", "--rate", "10", "--bandwidth", "20", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "phase margin 60.00 deg" in text and "bandwidth 20 Hz" in text
    for name in ("controller.toml", "controller.json", "bode.png", "step.png"):
        assert (out / name).stat().st_size > 0
    ref = design("pi", rate=dps_to_rads(10.0), bandwidth_hz=20.0)
    toml = tomllib.loads((out / "controller.toml").read_text())
    assert toml["controller"]["kp"] == pytest.approx(ref.gains["kp"], rel=1e-9)
    assert toml["controller"]["ki"] == pytest.approx(ref.gains["ki"], rel=1e-9)
    assert toml["loop"] == {"rate": 1000.0, "feedback": "gyro_w"}
    js = json.loads((out / "controller.json").read_text())
    assert js["design"]["phase_margin_deg"] == pytest.approx(60.0, abs=1e-6)
    # a PI/rate design is a valid [loop] + [controller] of a run config as the schema stands
    from ratetable.config.loader import loads

    cfg = loads((out / "controller.toml").read_text() + "\n[reference]\nsegments = [{rate_dps = 10.0, duration = 1.0}]\n")
    assert cfg.controller["kp"] == pytest.approx(ref.gains["kp"], rel=1e-12)


def test_lqr_gains_file_builds_the_controller(tmp_path):
    out = tmp_path / "lqr"
    assert main(["design", "--kind", "lqr", "--mode", "position", "--feedback", "w", "--rate", "5",
                 "--bandwidth", "15", "--out", str(out)]) == 0
    g = read_gains(out / "controller.toml")
    c = make_controller(g["controller"], lambda t: 0.1, rate=g["loop"]["rate"], feedback=g["loop"]["feedback"])
    assert type(c).__name__ == "LQRController" and c.mode == "position" and c.k_phi > 0


def test_unreachable_bandwidth_is_a_clear_error(tmp_path, capsys):
    assert main(["design", "--kind", "pi", "--rate", "10", "--bandwidth", "400", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "400" in err and "not reachable" in err and "achievable" in err
