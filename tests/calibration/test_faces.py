"""Prism readings are grouped by the prism's nominal faces.

Before: faces were runs of sorted angles closer than 1e-6 deg, so readings
logged at 15.0 and 15.00001 deg became two faces (rc 0, 25 faces) and 0 and
359.99999 deg were never one face.  Checks:

* jittered logged angles (random +-1e-5 deg on half the readings of every
  face) and a face logged across 0/360 give the analysis of the clean file,
  value for value (same readings per face, same order, same EM seed);
* the face count comes from ``# faces = N`` or is inferred (also with
  missing faces), and the grouping says what it merged; ``calibrate-encoder``
  prints it;
* a reading too far from every nominal face, or a bad ``faces`` value, is
  refused with a message naming the file and the angle or value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ratetable.calibration import PrismData, PrismTruth, analyse_prism, synth_prism, write_prism_csv
from ratetable.calibration.faces import group_faces
from ratetable.cli import main
from ratetable.errors import ConfigError

DEG = math.pi / 180.0
FACES = 24


@pytest.fixture(scope="module")
def clean():
    return synth_prism(PrismTruth(faces=FACES, repeats=120), rng=5)


def _analyse(data):
    return analyse_prism(data, max_components=2, n_starts=2)


def _without_count(data, face):
    comments = tuple(c for c in data.comments if not c.startswith("faces ="))
    return PrismData(face, data.error, source=data.source, comments=comments)


@pytest.mark.parametrize("metadata", [True, False])
def test_jittered_and_wrapped_face_angles_give_the_clean_analysis(clean, metadata):
    rng = np.random.default_rng(3)
    face = clean.face.copy()
    jit = rng.random(face.size) < 0.5
    face[jit] += rng.uniform(-1e-5, 1e-5, jit.sum()) * DEG
    face = np.mod(face, 2 * math.pi)  # face 0's negative jitter lands just below 360 deg
    assert np.any(face > 359.9999 * DEG) and np.unique(face).size > 10 * FACES
    data = PrismData(face, clean.error, source="jittered", comments=clean.comments) if metadata \
        else _without_count(clean, face)
    ref, got = _analyse(clean), _analyse(data)
    assert len(got.faces) == FACES
    assert got.grouping.count == FACES
    assert ("metadata" in got.grouping.how) == metadata
    assert len(got.grouping.merged) == FACES  # every face was logged at several angles
    for a, b in zip(ref.faces, got.faces):
        assert b.n == a.n and b.mean == a.mean and b.law == a.law
        assert b.normal_test.statistic == a.normal_test.statistic and b.bic_components == a.bic_components
        assert abs(b.face - a.face) <= 1e-5 * DEG
    np.testing.assert_allclose(got.harmonics.A, ref.harmonics.A, rtol=0, atol=1e-6 * np.max(np.abs(ref.harmonics.A)))


def test_face_across_zero_is_one_face_via_the_cli(tmp_path, capsys, clean):
    face = clean.face.copy()
    at0 = np.flatnonzero(face == 0.0)
    face[at0[::2]] = 359.99999 * DEG           # half of face 0's readings logged just below 360
    face[np.flatnonzero(np.isclose(face, 15 * DEG))[::2]] = 15.00001 * DEG
    path = write_prism_csv(_without_count(clean, face), tmp_path / "wrapped.csv")
    assert main(["calibrate-encoder", str(path), "--out", str(tmp_path / "out"), "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert f"{FACES} faces" in out
    assert f"faces: {FACES} with readings of {FACES} nominal (pitch 15 deg, inferred" in out
    assert "merged into face 0 deg: readings logged at 0, 359.99999 deg" in out
    assert "merged into face 15 deg: readings logged at 15, 15.00001 deg" in out


def test_count_inferred_with_missing_faces_and_from_metadata():
    a = np.array([0.0, 15.0, 15.0, 45.0, 60.0, 60.00001, 330.0]) * DEG   # 24-face prism, most faces missing
    g = group_faces(a, np.arange(a.size, dtype=float))
    assert g.count == 24 and [round(x / DEG, 6) for x, _ in g.groups] == [0.0, 15.0, 45.0, 60.0, 330.0]
    assert [e.tolist() for _, e in g.groups][3] == [4.0, 5.0]
    # the metadata count wins: 8 faces of 45 deg would merge 0 and 15 only if they were that close
    g8 = group_faces(np.array([0.0, 44.99, 90.0, 135.0, 180.01]) * DEG, np.zeros(5), metadata={"faces": "8"})
    assert g8.count == 8 and len(g8.groups) == 5 and g8.merged == ()
    assert group_faces(np.zeros(3), np.zeros(3)).count == 1


def test_readings_between_faces_and_bad_counts_are_refused():
    a = np.array([0.0, 15.0, 30.0, 37.5, 45.0]) * DEG
    with pytest.raises(ConfigError, match=r"p\.csv: a reading logged at 37\.5 deg is 7\.5 deg from the nearest "
                                          r"face of a 24-face prism"):
        group_faces(a, np.zeros(5), metadata={"faces": "24"}, source="p.csv")
    with pytest.raises(ConfigError, match=r"p\.csv: metadata faces = '24\.5' is not a whole number"):
        group_faces(a, np.zeros(5), metadata={"faces": "24.5"}, source="p.csv")
    with pytest.raises(ConfigError, match=r"p\.csv: metadata faces = '0' must be >= 1"):
        group_faces(a, np.zeros(5), metadata={"faces": "0"}, source="p.csv")
