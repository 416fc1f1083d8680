"""Prism CSV format: round trip, metadata, and errors naming file, line, column, value."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.calibration import PrismData, analyse_prism, read_prism_csv, write_prism_csv
from ratetable.cli import main
from ratetable.errors import ConfigError
from ratetable.units import ARCSEC, DEG


def test_round_trip_in_si_and_metadata(tmp_path):
    face = np.repeat(np.arange(4) * 90 * DEG, 3)
    err = np.linspace(-1, 1, 12) * 0.3 * ARCSEC
    p = write_prism_csv(PrismData(face, err, comments=("prism = 12-face", "free text")), tmp_path / "a.csv")
    back = read_prism_csv(p)
    np.testing.assert_allclose(back.face, face, atol=1e-6 * DEG)
    np.testing.assert_allclose(back.error, err, atol=0.5e-4 * ARCSEC)  # 4 decimals of arcsec
    assert back.metadata() == {"prism": "12-face"}
    assert [a for a, _ in back.faces()] == pytest.approx(list(np.arange(4) * math.pi / 2))
    assert all(x.size == 3 for _, x in back.faces())


def test_extra_columns_comments_and_blank_lines_are_allowed(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("# instrument = Elcomat\n\nrepeat, face_deg ,error_arcsec\n1,0,0.1\n\n2,0,-0.1\n1,30,0.2\n")
    d = read_prism_csv(p)
    assert d.face.size == 3 and d.error[2] == pytest.approx(0.2 * ARCSEC)


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("face_deg,error_arcsec\n0,0.1\n5,abc\n", r"bad\.csv:3: column 2 \(error_arcsec\): 'abc' is not a number"),
        ("# c\nface_deg,error_arcsec\n0,0.1\nx5,0.2\n", r"bad\.csv:4: column 1 \(face_deg\): 'x5'"),
        ("face_deg,error_arcsec\n0,nan\n", r"bad\.csv:2: column 2 \(error_arcsec\): 'nan' is not finite"),
        ("face_deg,error_arcsec\n360,0.1\n", r"bad\.csv:2: column 1 \(face_deg\): 360.0 outside"),
        ("face_deg,error_arcsec\n0,0.1,7\n", r"bad\.csv:2: 3 fields, header has 2"),
        ("face,error_arcsec\n0,0.1\n", r"bad\.csv:1: header .* lacks column\(s\) face_deg"),
        ("# only comments\n", r"bad\.csv: no header line"),
        ("face_deg,error_arcsec\n", r"bad\.csv: no data rows"),
        ("face_deg,error_arcsec,face_deg\n0,1,2\n", r"bad\.csv:1: column\(s\) face_deg appear more than once"),
    ],
)
def test_bad_csv_errors_name_file_line_column_value(tmp_path, text, pattern):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        read_prism_csv(p)


def test_not_a_text_file_and_missing_file(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ConfigError, match="bin.csv: not UTF-8"):
        read_prism_csv(p)
    with pytest.raises(ConfigError, match="nope.csv: cannot read"):
        read_prism_csv(tmp_path / "nope.csv")


def test_cli_reports_bad_input_and_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    p.write_text("face_deg,error_arcsec\n0,0.1\n5,abc\n")
    assert main(["calibrate-encoder", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv:3: column 2 (error_arcsec): 'abc'" in err
    assert not (tmp_path / "o").exists()


def test_analysis_rejects_too_few_readings_or_faces_naming_them():
    rng = np.random.default_rng(0)
    face = np.repeat(np.arange(12) * 30 * DEG, 60)
    ok = PrismData(face, rng.normal(0, ARCSEC, face.size), source="x.csv")
    few = PrismData(np.concatenate([face, [15 * DEG] * 10]), rng.normal(0, ARCSEC, face.size + 10), source="x.csv")
    with pytest.raises(ConfigError, match=r"x.csv: face 15 deg: 10 readings, need at least 50"):
        analyse_prism(few)
    with pytest.raises(ConfigError, match=r"x.csv: 12 faces cannot determine 6 harmonics"):
        analyse_prism(ok, n_harmonics=6)
    const = PrismData(face, np.zeros(face.size), source="x.csv")
    with pytest.raises(ConfigError, match="all 60 readings are equal"):
        analyse_prism(const)
    with pytest.raises(ConfigError, match="resolution"):
        analyse_prism(ok, resolution=-1.0)


def test_unwritable_outputs_are_reported(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["synth-prism", "--out", str(blocker / "d.csv"), "--faces", "10", "--repeats", "50"]) == 2
    assert f"folder {blocker} does not exist" in capsys.readouterr().err
    data = tmp_path / "d.csv"
    assert main(["synth-prism", "--out", str(data), "--faces", "10", "--repeats", "60", "--seed", "1"]) == 0
    assert main(["calibrate-encoder", str(data), "--out", str(blocker / "o"), "--no-plot",
                 "--max-components", "2"]) == 2
    assert f"--out {blocker / 'o'}: cannot create the folder ({blocker} is a file)" in capsys.readouterr().err
