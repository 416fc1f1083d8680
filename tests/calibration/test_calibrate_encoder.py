"""End to end: ``synth-prism`` -> ``calibrate-encoder`` recovers the stated truth.

Truth: the 0.3-arcsec encoder grade (bimodal 0.5/0.5 mixture, means +-0.12",
sigmas 0.07", outside 60-115 and 270-345 deg; normal sigma 0.12" there),
72 faces x 200 readings, autocollimator noise 0.02", 4 harmonics.

Tolerances (the data are seeded, the bounds say why they hold for most seeds):

- Detection.  Pearson's power against the normal law on this mixture at
  n = 200 is ~98.6 % (tests/stats/test_api.py), its size ~5.7 %
  (tests/stats/test_pearson.py).  With 46 bimodal and 26 normal faces we
  require >= 40/46 detected (P[Binom(46, 0.014) >= 7] = 3e-6) and <= 6/26
  false flags (P[Binom(26, 0.057) >= 7] = 5e-4).  The polygaussian law may be
  rejected at <= 10/72 faces (size 5.8 %; P[Binom(72, 0.058) >= 11] = 3e-3).
- Harmonics.  The per-face systematic estimate is a sample mean of n = 200
  readings (se s_j / sqrt(n)); for M equally spaced faces the LSQ amplitude
  error is se(A_k) = se(B_k) = sqrt(2/M) * rms_j(s_j / sqrt(n)) = 0.0016".
  We compute that from the *truth's* per-face laws, check the fit's own se
  against it (within 15 %), and require every coefficient within 4 se of
  the truth (P[some |z| > 4 among 9] = 6e-4).
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import stats

from ratetable.calibration.report import FACE_COLUMNS
from ratetable.cli import main

FACES, REPEATS, SEED = 72, 200, 11


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    data = d / "prism.csv"
    assert main(["synth-prism", "--out", str(data), "--faces", str(FACES), "--repeats", str(REPEATS),
                 "--seed", str(SEED)]) == 0
    out = d / "out"
    assert main(["calibrate-encoder", str(data), "--out", str(out)]) == 0
    truth = json.loads((d / "prism.truth.json").read_text())
    with (out / "faces.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    summary = json.loads((out / "summary.json").read_text())
    return {"truth": truth, "rows": rows, "summary": summary, "out": out}


def test_tables_have_one_row_per_face_and_consistent_tests(run):
    rows = run["rows"]
    assert len(rows) == FACES
    assert tuple(rows[0]) == FACE_COLUMNS
    for r in rows:
        assert int(r["n"]) == REPEATS
        # critical value from scipy, independently of the package
        for law in ("normal", "poly"):
            dof = int(r[f"{law}_dof"])
            assert float(r[f"{law}_critical"]) == pytest.approx(stats.chi2.ppf(0.95, dof), rel=1e-5)
            verdict = "reject" if float(r[f"{law}_chi2"]) > float(r[f"{law}_critical"]) else "accept"
            assert r[f"{law}_verdict"] == verdict
        assert int(r["normal_dof"]) - int(r["poly_dof"]) == 3  # 2 vs 5 fitted parameters


def test_bimodal_faces_are_recovered(run):
    truth = np.array([f["bimodal"] for f in run["truth"]["per_face"]])
    flagged = np.array([r["normal_verdict"] == "reject" for r in run["rows"]])
    assert truth.sum() == 46
    hits, false = int(np.sum(flagged & truth)), int(np.sum(flagged & ~truth))
    assert hits >= 40, (hits, int(truth.sum()))
    assert false <= 6, (false, int((~truth).sum()))
    poly_rejected = sum(r["poly_verdict"] == "reject" for r in run["rows"])
    assert poly_rejected <= 10
    assert run["summary"]["non_normal_faces"] == int(flagged.sum())


def test_bic_agrees_with_the_truth_at_most_faces(run):
    """BIC's choice of K against the truth, at most 6 of 72 faces wrong (was: agreement >= 0.85, no bound).

    Measured per-face error rate of the BIC choice (select_components, K <= 3, n = 200, this law):
    1 of 400 simulated bimodal faces and 0 of 150 normal faces chose wrongly; the one-sided 95 %
    upper bounds are 1.2 % and 2.0 %.  With p = 0.02 per face, P[Binom(72, 0.02) >= 7] = 6e-4.
    (This seed: 72/72.)
    """
    truth = np.array([f["bimodal"] for f in run["truth"]["per_face"]])
    multi = np.array([int(r["bic_components"]) > 1 for r in run["rows"]])
    assert int(np.sum(multi != truth)) <= 6


def test_mixture_parameters_at_bimodal_faces(run):
    # at a detected bimodal face the 2-component fit sees components near -0.12" and +0.12"
    # about the systematic error.  Not loose: simulated fits of this law at n = 200 (400 faces)
    # give a component-mean s.d. of 0.013" (sigma / sqrt(n w) = 0.0073", inflated by the
    # overlap) and a largest error of 0.083"; 0.06" is 4.6 s.d., kept, not tightened.
    for f, r in zip(run["truth"]["per_face"], run["rows"]):
        if f["bimodal"] and r["bic_components"] == "2":
            m1, m2 = float(r["poly_m1_arcsec"]), float(r["poly_m2_arcsec"])
            assert m1 == pytest.approx(f["means_arcsec"][0], abs=0.06)
            assert m2 == pytest.approx(f["means_arcsec"][1], abs=0.06)


def test_harmonic_amplitudes_within_noise_derived_tolerance(run):
    t, h = run["truth"], run["summary"]["harmonics"]
    # per-face std of one reading from the truth's laws: var = sum w (s^2 + m^2) - mean^2
    s_face = []
    for f in t["per_face"]:
        w, m, s = (np.array(f[k]) for k in ("weights", "means_arcsec", "sigmas_arcsec"))
        mu = np.dot(w, m)
        s_face.append(math.sqrt(np.dot(w, s**2 + (m - mu) ** 2)))
    se_theory = math.sqrt(2.0 / FACES) * math.sqrt(np.mean(np.square(s_face)) / REPEATS)
    assert 0.0014 < se_theory < 0.0018
    for key, se_key, true in (("A_arcsec", "A_se_arcsec", t["harmonics_A_arcsec"]),
                              ("B_arcsec", "B_se_arcsec", t["harmonics_B_arcsec"])):
        np.testing.assert_allclose(h[se_key], se_theory, rtol=0.15)
        err = np.abs(np.array(h[key]) - np.array(true))
        assert np.all(err <= 4 * se_theory), (key, err / se_theory)
    assert abs(h["c0_arcsec"] - t["offset_arcsec"]) <= 4 * se_theory / math.sqrt(2)
    # the 4-harmonic series explains the face means to their stated errors
    assert h["dof"] == FACES - 9
    assert h["p_value"] > 1e-3
    fmu = run["summary"]["fmu_params_rad"]
    assert set(fmu) == {f"enc_{c}[{k}]" for c in "AB" for k in range(1, 5)}
    assert fmu["enc_A[1]"] == pytest.approx(h["A_arcsec"][0] * math.pi / 180 / 3600, rel=1e-5)


def test_systematic_estimates_have_their_stated_errors(run):
    # z_j = (estimate - truth) / se_j over 72 faces: mean z^2 ~ chi2(72)/72, sd 0.17
    z = np.array([(float(r["systematic_arcsec"]) - f["systematic_arcsec"]) / float(r["systematic_se_arcsec"])
                  for r, f in zip(run["rows"], run["truth"]["per_face"])])
    assert 0.5 < np.mean(z**2) < 1.5


def test_png_is_written(run):
    import matplotlib.image as mpimg

    png = run["out"] / "figure1.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(png)
    assert img.shape[0] > 400 and img.shape[1] > 800
    # not blank: the plot has many distinct colours (readings, two chi-square lines, critical values)
    assert len(np.unique(img.reshape(-1, img.shape[-1])[::50], axis=0)) > 20


def test_quantised_readings_use_the_header_resolution(tmp_path):
    # all faces normal, readings on a 0.05" grid (0.4 sigma): with level-aligned
    # bins (resolution from the file's header) the normal law passes at about
    # 95 % of faces (<= 5/24 rejected: P[Binom(24, 0.06) >= 6] = 2.5e-3);
    # equiprobable bins that split levels reject far more often
    data = tmp_path / "q.csv"
    assert main(["synth-prism", "--out", str(data), "--faces", "24", "--repeats", "200",
                 "--bimodal-faces", "none", "--resolution", "0.05", "--seed", "5"]) == 0
    assert "# resolution_arcsec = 0.05" in data.read_text()
    for flag, out in (([], "aligned"), (["--resolution", "0"], "naive")):
        assert main(["calibrate-encoder", str(data), "--out", str(tmp_path / out), "--no-plot",
                     "--max-components", "2"] + flag) == 0
    aligned = json.loads((tmp_path / "aligned" / "summary.json").read_text())
    naive = json.loads((tmp_path / "naive" / "summary.json").read_text())
    assert aligned["resolution_arcsec"] == pytest.approx(0.05)
    assert aligned["non_normal_faces"] <= 5
    assert naive["non_normal_faces"] >= 12
    assert not (tmp_path / "aligned" / "figure1.png").exists()
