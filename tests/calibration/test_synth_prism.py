"""synth-prism: the data follow the stated truth; the truth is written out."""

from __future__ import annotations

import json

import pytest
from scipy import stats

from ratetable.calibration import read_prism_csv
from ratetable.calibration.synth import parse_face_list
from ratetable.cli import main
from ratetable.errors import ConfigError
from ratetable.stats import PolyGaussian
from ratetable.units import rad_to_arcsec, rad_to_deg


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    d = tmp_path_factory.mktemp("synth")
    p = d / "s.csv"
    assert main(["synth-prism", "--out", str(p), "--faces", "12", "--repeats", "3000",
                 "--bimodal-faces", "0,3-4", "--harmonics-a", "0.2,0,0.05", "--harmonics-b", "-0.1",
                 "--offset", "0.5", "--sigma-ac", "0.03", "--seed", "4"]) == 0
    return p, json.loads((d / "s.truth.json").read_text())


def test_truth_json_and_header_state_the_arguments(synth):
    p, t = synth
    assert t["faces"] == 12 and t["repeats"] == 3000 and t["seed"] == 4
    assert t["bimodal_faces_deg"] == [0.0, 90.0, 120.0]
    assert t["harmonics_A_arcsec"] == pytest.approx([0.2, 0, 0.05, 0])
    assert t["harmonics_B_arcsec"] == pytest.approx([-0.1, 0, 0, 0])
    meta = read_prism_csv(p).metadata()
    assert meta["bimodal_faces_deg"] == "0,90,120"
    assert meta["offset_arcsec"] == "0.5" and meta["seed"] == "4"


def test_readings_follow_the_stated_per_face_law(synth):
    # KS of each face's readings against the law the JSON states (an independent
    # PolyGaussian built from the JSON numbers); 12 tests at level 1e-3
    p, t = synth
    data = read_prism_csv(p)
    for (a, x), f in zip(data.faces(), t["per_face"]):
        assert rad_to_deg(a) == pytest.approx(f["face_deg"])
        law = PolyGaussian(f["weights"], f["means_arcsec"], f["sigmas_arcsec"])
        assert stats.kstest(rad_to_arcsec(x), law.cdf).pvalue > 1e-3, f["face_deg"]
        assert (len(f["weights"]) == 2) == f["bimodal"]
    # systematic = dA0 + offset at 90 deg: 0.5 + A1 cos 90 + A3 cos 270 + B1 sin 90 = 0.5 - 0.1
    assert t["per_face"][3]["systematic_arcsec"] == pytest.approx(0.4, abs=1e-12)


def test_same_seed_same_file(tmp_path):
    args = ["synth-prism", "--faces", "10", "--repeats", "50", "--seed", "9", "--out"]
    assert main(args + [str(tmp_path / "a.csv")]) == 0
    assert main(args + [str(tmp_path / "b.csv")]) == 0
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()


def test_face_list_parsing():
    assert parse_face_list("0, 3-5,9", 10) == [0, 3, 4, 5, 9]
    assert parse_face_list("all", 4) == [0, 1, 2, 3]
    assert parse_face_list("none", 4) == []
    for bad, word in (("3-1", "decreasing"), ("12", "outside"), ("a", "not a face index")):
        with pytest.raises(ConfigError, match=word):
            parse_face_list(bad, 10)


@pytest.mark.parametrize(
    "extra, word",
    [
        (["--faces", "6"], "--faces must be >= 10"),
        (["--sigma-ac", "-1"], "--sigma-ac must be >= 0"),
        (["--harmonics-a", "1,2,3,4,5"], "at most 4 values"),
        (["--encoder", "nav-fog"], "not an encoder grade"),
        (["--encoder", "nope"], "unknown sensor grade 'nope'"),
        (["--bimodal-faces", "80"], "outside 0..71"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(tmp_path, capsys, extra, word):
    assert main(["synth-prism", "--out", str(tmp_path / "x.csv")] + extra) == 2
    assert word in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
