"""Every command checks its outputs before it computes, refuses silent overwrites, never writes over an input.

"Before it computes" is shown by replacing the command's computation with a
function that fails the test if it is called: a refused output must be
reported (exit 2, the path in the message) without reaching it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import ratetable.calibration
import ratetable.calibration.synth
import ratetable.cli.profile
import ratetable.control
import ratetable.fusion
import ratetable.fusion.validation
from ratetable.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "python" / "ratetable" / "data" / "sensors_example.toml"
UNWRITABLE = "/proc/ratetable-test/x"  # not creatable even by root


def _never(*a, **k):
    raise AssertionError("the computation started before the outputs were checked")


@pytest.fixture
def no_compute(monkeypatch):
    """Make every command's computation fail the test."""
    monkeypatch.setattr(ratetable.calibration.synth, "write_synth", _never)
    monkeypatch.setattr(ratetable.calibration, "analyse_prism", _never)
    monkeypatch.setattr(ratetable.cli.profile, "build", _never)
    monkeypatch.setattr(ratetable.control, "design", _never)
    monkeypatch.setattr(ratetable.fusion, "make_fusion", _never)
    monkeypatch.setattr(ratetable.fusion.validation, "run_condition", _never)


@pytest.fixture
def prism(tmp_path):
    data = tmp_path / "prism.csv"
    assert main(["synth-prism", "--out", str(data), "--faces", "12", "--repeats", "50"]) == 0
    return data


@pytest.fixture
def readings(tmp_path):
    r = tmp_path / "r.csv"
    r.write_text("t,encoder,gyro,tangential,centripetal\n0,1.745,1.74502,1.7449,1.746\n")
    return r


def _commands(tmp_path, prism, readings):
    """name -> argv builder taking the output path (the same options as a user would type)."""
    return {
        "synth-prism": lambda out: ["synth-prism", "--out", str(out), "--faces", "12", "--repeats", "50"],
        "calibrate-encoder": lambda out: ["calibrate-encoder", str(prism), "--out", str(out), "--no-plot"],
        "profile": lambda out: ["profile", "--kind", "dwell", "--rate", "1", "--from", "1", "--duration", "1",
                                "--out", str(out)],
        "design": lambda out: ["design", "--kind", "pi", "--rate", "1", "--bandwidth", "5", "--out", str(out)],
        "fuse": lambda out: ["fuse", str(readings), "--sensors", str(EXAMPLE), "--out", str(out)],
        "validate-fusion": lambda out: ["validate-fusion", "--samples", "100", "--rates", "1", "--gyros", "nav-fog",
                                        "--T0", "0.01", "--no-progress", "--out", str(out)],
    }


FILE_OUT = {"synth-prism": "d.csv", "profile": "p.csv", "fuse": "e.csv", "validate-fusion": "v.md"}
DIR_OUT = {"calibrate-encoder": "faces.csv", "design": "controller.toml"}


@pytest.mark.parametrize("cmd", sorted(FILE_OUT) + sorted(DIR_OUT))
def test_existing_output_refused_before_computing(cmd, tmp_path, prism, readings, no_compute, capsys):
    argv = _commands(tmp_path, prism, readings)[cmd]
    if cmd in FILE_OUT:
        out = tmp_path / FILE_OUT[cmd]
        out.write_text("a user's file\n")
        victim = out
    else:
        out = tmp_path / "outdir"
        out.mkdir()
        victim = out / DIR_OUT[cmd]
        victim.write_text("an earlier run\n")
    assert main(argv(out)) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--force" in err
    assert victim.read_text() == "an earlier run\n" if cmd in DIR_OUT else victim.read_text() == "a user's file\n"


@pytest.mark.parametrize("cmd", sorted(FILE_OUT) + sorted(DIR_OUT))
def test_unwritable_output_refused_before_computing(cmd, tmp_path, prism, readings, no_compute, capsys):
    argv = _commands(tmp_path, prism, readings)[cmd]
    assert main(argv(UNWRITABLE + (".md" if cmd == "validate-fusion" else ""))) == 2
    err = capsys.readouterr().err
    assert "/proc/ratetable-test" in err and "Traceback" not in err
    if cmd in FILE_OUT:  # a file in a missing folder, and a folder where a file is wanted
        ext = ".md" if cmd == "validate-fusion" else ".csv"
        assert main(argv(tmp_path / "missing" / f"x{ext}")) == 2
        assert "does not exist" in capsys.readouterr().err
        (tmp_path / f"d{ext}").mkdir()
        assert main(argv(tmp_path / f"d{ext}")) == 2
        assert "is a folder" in capsys.readouterr().err
    else:  # a folder where a file is
        f = tmp_path / "afile"
        f.write_text("x")
        assert main(argv(f)) == 2
        assert "is a file, expected a folder" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["synth-prism", "fuse"])
def test_force_overwrites(cmd, tmp_path, prism, readings, capsys):
    out = tmp_path / FILE_OUT[cmd]
    out.write_text("old\n")
    assert main(_commands(tmp_path, prism, readings)[cmd](out) + ["--force"]) == 0
    assert out.read_text() != "old\n"


def test_fuse_never_writes_over_its_input(tmp_path, readings, capsys):
    before = readings.read_text()
    for out in (readings, EXAMPLE):
        for extra in ([], ["--force"]):
            assert main(["fuse", str(readings), "--sensors", str(EXAMPLE), "--out", str(out)] + extra) == 2
            assert "is an input of this command" in capsys.readouterr().err
    assert readings.read_text() == before


def test_profile_out_and_plot_must_differ(tmp_path, no_compute, capsys):
    same = tmp_path / "same.png"
    argv = ["profile", "--kind", "dwell", "--rate", "1", "--duration", "1", "--out", str(same), "--plot", str(same)]
    assert main(argv) == 2
    assert "--plot" in capsys.readouterr().err and not same.exists()
    assert main(argv[:-1] + [UNWRITABLE + ".png"]) == 2  # --plot checked before the solve too
    assert "--plot /proc/ratetable-test" in capsys.readouterr().err


def test_calibrate_encoder_never_leaves_a_stale_figure(tmp_path, prism, capsys):
    """A re-run into the same folder is refused; with --force and --no-plot the old figure1.png goes."""
    out = tmp_path / "cal"
    assert main(["calibrate-encoder", str(prism), "--out", str(out), "--max-components", "2"]) == 0
    assert (out / "figure1.png").exists()
    other = tmp_path / "other.csv"
    assert main(["synth-prism", "--out", str(other), "--faces", "12", "--repeats", "50", "--seed", "3"]) == 0
    argv = ["calibrate-encoder", str(other), "--out", str(out), "--no-plot", "--max-components", "2"]
    assert main(argv) == 2
    assert "figure1.png" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0
    assert not (out / "figure1.png").exists() and (out / "faces.csv").exists()
    # the input inside the output folder is never overwritten, even with --force
    inside = out / "faces.csv"
    assert main(["calibrate-encoder", str(inside), "--out", str(out), "--force"]) == 2
    assert "over the input" in capsys.readouterr().err


def test_design_pipe_closed_early_still_writes_everything(tmp_path):
    """``ratetable design ... | head -3``: no BrokenPipeError, all four files written."""
    import subprocess
    import sys

    out = tmp_path / "d"
    code = "import sys; from ratetable.cli import main; sys.exit(main())"
    cmd = f"{sys.executable} -c '{code}' design --kind pi --rate 1 --bandwidth 5 --out {out} | head -1"
    p = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Error" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert len(p.stdout.splitlines()) == 1
    assert sorted(f.name for f in out.iterdir()) == ["bode.png", "controller.json", "controller.toml", "step.png"]
