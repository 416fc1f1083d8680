"""``ratetable profile``: deg/s at the edge, CSV written, summary, errors exit 2."""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.cli import main
from ratetable.profiles import Profile
from ratetable.units import DEG


def test_dwell_csv_in_si_and_summary(tmp_path, capsys):
    out = tmp_path / "dwell.csv"
    png = tmp_path / "dwell.png"
    rc = main(["profile", "--kind", "dwell", "--rate", "0.5", "--from", "0.5", "--duration", "4",
               "--out", str(out), "--plot", str(png)])
    assert rc == 0
    prof = Profile.from_csv(out)
    np.testing.assert_allclose(prof.w_ref, 0.5 * DEG, rtol=1e-15)
    assert prof.duration == pytest.approx(4.0)
    assert prof.meta["kind"] == "dwell"
    text = capsys.readouterr().out
    assert "dwell: 4 s" in text and "peak current" in text and "limit 9 A" in text
    assert png.stat().st_size > 10_000


def test_missing_option_and_infeasible_request_exit_2(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert main(["profile", "--kind", "min-jerk", "--to", "100", "--out", str(out)]) == 2
    assert "--kind min-jerk needs --time" in capsys.readouterr().err
    # 2000 deg/s = 34.9 rad/s: back-EMF alone exceeds the 43.2 V command limit
    assert main(["profile", "--kind", "dwell", "--rate", "2000", "--from", "2000", "--duration", "1",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "voltage" in err and "binds" in err
    assert not out.exists()
    assert main(["profile", "--kind", "dwell", "--rate", "1", "--duration", "1", "--param", "Jx=1",
                 "--out", str(out)]) == 2
    assert "unknown model parameter 'Jx'" in capsys.readouterr().err


def test_method_chooses_the_closed_form_or_the_ocp(tmp_path, capsys):
    """0 -> 100 deg/s in 0.5 s meets every limit as the quintic: closed form by default, the OCP with
    --method ocp; the two profiles' rates agree within the OCP's discretisation (0.1 % of the change)."""
    closed, ocp = tmp_path / "closed.csv", tmp_path / "ocp.csv"
    argv = ["profile", "--kind", "min-jerk", "--to", "100", "--time", "0.5", "--no-progress"]
    assert main(argv + ["--out", str(closed)]) == 0
    text = capsys.readouterr().out
    assert "closed form: the quintic" in text and "no OCP solved" in text and "IPOPT" not in text
    assert main(argv + ["--out", str(ocp), "--method", "ocp"]) == 0
    text = capsys.readouterr().out
    assert "IPOPT" in text and "iterations" in text
    a, b = Profile.from_csv(closed), Profile.from_csv(ocp)
    assert a.meta["method"].startswith("closed form") and b.meta["method"] == "OCP"
    t = np.linspace(0.0, 0.5, 101)
    assert np.max(np.abs(a(t).w_ref - b(t).w_ref)) < 1e-3 * 100 * DEG
