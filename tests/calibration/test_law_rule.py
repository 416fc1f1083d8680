"""The face-law rule: polygaussian only where Pearson rejects the normal law and BIC picks K >= 2.

Synthetic prisms (``synth_prism``: 72 faces x 200 readings, encoder-0.3as
laws, the analysis at the CLI's defaults: alpha 0.05, BIC over K = 1..3):
3 all-normal prisms (216 normal faces) and 2 default ones (92 bimodal, 52
normal faces).  Bounds from the rates measured over 10 + 10 prisms by
``bench/calibration_labels.py`` (docs/calibration.md), each with a stated
chance of failing by bad luck:

* Pearson alone rejects a normal face at its size, 4.6 % measured on 720
  faces of all-normal prisms: over 216 faces at least 3
  (P[Binom(216, 0.046) <= 2] = 2.5e-3): the multiple-testing problem the
  rule addresses is there;
* the rule labelled 0 of 980 normal faces non-normal (95 % upper bound
  0.31 %): at most 5 of 268 (P[Binom(268, 0.0031) >= 6] = 2e-4);
* and keeps the power: bimodal faces labelled polygaussian or neither at
  96.1 % measured (460 faces; Pearson alone 96.3 %), at least 81 of 92
  (P[Binom(92, 0.039) >= 12] = 2.5e-4);
* a face labelled polygaussian or neither is always :attr:`multimodal`, and
  its law for the virtual sensors is the mixture.
"""

from __future__ import annotations

import numpy as np
import pytest

from ratetable.calibration import PrismTruth, analyse_prism, synth_prism, with_bimodal_faces
from ratetable.sensors.grades import ENCODER_03


@pytest.fixture(scope="module")
def faces():
    normal = PrismTruth(encoder=with_bimodal_faces(ENCODER_03, 72, []))
    out = {"normal": [], "bimodal": []}
    for truth, seeds in ((normal, (31, 32, 33)), (PrismTruth(), (41, 42))):
        for seed in seeds:
            res = analyse_prism(synth_prism(truth, rng=seed))
            for i, (f, bi) in enumerate(zip(res.faces, truth.bimodal())):
                out["bimodal" if bi else "normal"].append((f, res.face_law(i), truth is normal))
    return out


@pytest.mark.slow
def test_pearson_alone_flags_normal_faces_at_its_size(faces):
    rejected = sum(f.normal_test.reject for f, _, all_normal in faces["normal"] if all_normal)
    assert rejected >= 3, rejected


@pytest.mark.slow
def test_rule_rarely_labels_a_normal_face_non_normal(faces):
    n = len(faces["normal"])
    wrong = sum(f.law != "normal" for f, _, _ in faces["normal"])
    assert n == 216 + 52
    assert wrong <= 5, (wrong, n)


@pytest.mark.slow
def test_rule_keeps_the_power_on_bimodal_faces(faces):
    found = sum(f.law != "normal" for f, _, _ in faces["bimodal"])
    assert len(faces["bimodal"]) == 92
    assert found >= 81, found


@pytest.mark.slow
def test_label_and_identified_law_follow_both_tests(faces):
    for f, law, _ in faces["normal"] + faces["bimodal"]:
        both = f.normal_test.reject and f.bic_components >= 2
        assert f.multimodal == both
        assert (f.law != "normal") == both
        if f.law == "polygaussian":
            assert not f.poly_test.reject
        assert law.n_components == (2 if both and f.poly is not None else 1)
