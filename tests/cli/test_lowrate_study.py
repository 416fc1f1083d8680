"""``ratetable lowrate-study`` end to end (one run per rate, one gyro grade; one study shared by the tests).

* study.csv has a row for every grade, rate, averaging angle and estimator, the bound beside each; the
  encoder's two-point difference, whose error law is known (``sqrt(2) sigma_e / L``, sigma_e the encoder
  law's s.d. over the circle), has its RMS within 0.5-1.6 x of it in the 10 ms windows of the runs pooled
  (1 deg/s over 0.01 deg and 0.1 deg/s over 0.001 deg: all 400 non-overlapping windows of the 2 s spans, the
  RMS's own s.d. ~4 %; the tolerance is the one set for 8 windows, not tightened); the three
  feedbacks' stability rows have the same windows (four: gyro, encoder position, windowed-ML rate and
  windowed-ML position); the plot is written;
* allan.csv: the gyro's and the encoder difference's error follow their white laws (``N / sqrt(tau)``,
  ``sqrt(3) sigma_e / tau``) within 20 % at tau <= 16 ms;
* bias.csv: the windowed ML's bias error within ``2 d`` plus the wander; the wander (the switch-on draw's
  error) above 0 and below the flicker term's stationary s.d.
"""

from __future__ import annotations

import csv
import math

import pytest

from ratetable.cli import main
from ratetable.cli.lowrate_study import SPAN_DEFAULT
from ratetable.sensors import ENCODER_03


@pytest.fixture(scope="module")
def study(table_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("lowrate") / "study"
    assert main(["lowrate-study", "--grades", "nav-fog", "--runs", "1", "--out", str(out), "--fmu", str(table_fmu),
                 "--no-progress"]) == 0
    return out


def test_lowrate_study_writes_the_table_and_the_two_point_error_follows_its_law(study):
    out = study
    rows = list(csv.DictReader(open(out / "study.csv")))
    assert len(rows) == 1 * 4 * 4 * 14
    assert {r["estimator"] for r in rows} == {"enc_ls", "enc_2pt", "gyro", "pm", "kf", "ks", "window", "ks_run",
                                              "stab_gyro", "stab_position", "stab_window", "stab_window_position",
                                              "window_run", "window_stream"}
    assert all(float(r["bound_pct"]) > 0 for r in rows)
    assert (out / "study.png").stat().st_size > 0
    se = math.sqrt(ENCODER_03.error_law().var())
    sq, count = 0.0, 0
    for r in rows:
        if r["estimator"] == "enc_2pt" and abs(float(r["window_s"]) - 0.01) < 1e-9 and int(r["windows"]):
            w = float(r["rate_dps"]) * math.pi / 180
            sq += (float(r["rms_pct"]) / 100 * w) ** 2 * int(r["windows"])
            count += int(r["windows"])
    # all the non-overlapping 10 ms windows of the span, in both cells
    assert count == 2 * round(SPAN_DEFAULT / 0.01)
    pooled = math.sqrt(sq / count)
    law = math.sqrt(2) * se / 0.01
    assert 0.5 < pooled / law < 1.6, (pooled, law)
    # every stability cell that has windows under gyro feedback has them under the other three feedbacks
    for r in rows:
        if r["estimator"] == "stab_gyro" and int(r["windows"]):
            for fb in ("stab_position", "stab_window", "stab_window_position"):
                (o,) = [x for x in rows if x["estimator"] == fb and x["rate_dps"] == r["rate_dps"]
                        and x["angle_deg"] == r["angle_deg"]]
                assert int(o["windows"]) == int(r["windows"]) and float(o["rms_pct"]) > 0


def _allan(out):
    table: dict = {}
    for r in csv.DictReader(open(out / "allan.csv")):
        table.setdefault((r["rate_dps"], r["estimator"]), []).append((float(r["tau_s"]), float(r["adev_dph"])))
    return table


def test_allan_deviation_of_the_gyro_and_encoder_errors_follow_their_white_laws(study):
    """Independent references: the gyro's error is white (angle random walk N) plus slow terms, so its
    Allan deviation is ``N / sqrt(tau)`` at short tau; the encoder's first difference ``(e_k - e_{k-1}) /
    T0`` of a white reading error of s.d. sigma_e has ``sqrt(3) sigma_e / tau`` (half the variance of
    ``(e_{i+2m} - 2 e_{i+m} + e_i) / tau``).  Each of the 4 runs has 2000 samples; at tau <= 16 ms the
    overlapping estimate's relative s.d. is under ~7 %, tolerance 20 %."""
    from ratetable.sensors import get_grade

    table = _allan(study)
    arw = get_grade("nav-fog").arw
    se = math.sqrt(ENCODER_03.error_law().var())
    dph = math.pi / 180 / 3600
    checked = 0
    for (rate, name), pts in table.items():
        for tau, adev in pts:
            if tau > 0.016 + 1e-12:
                continue
            if name == "gyro":
                ref = arw / math.sqrt(tau) / dph
            elif name == "enc_diff":
                ref = math.sqrt(3) * se / tau / dph
            else:
                continue
            assert 0.8 < adev / ref < 1.2, (rate, name, tau, adev, ref)
            checked += 1
    assert checked == 4 * 2 * 5
    assert (study / "allan.png").stat().st_size > 0
    # every series at every rate, the same tau grid
    assert {n for _, n in table} == {"enc_diff", "gyro", "pm", "kf", "ks_run", "window_run", "window_stream",
                                     "bias_true"}


def test_bias_estimates_within_their_bounds(study):
    """bias.csv: per cell and estimator the RMS error of the gyro-bias estimate [deg/h] against the true bias
    (the draw plus its wander).  The windowed ML's bias lies in the uniform prior's ``[-d, d]`` and so does
    the true draw, so its error is at most ``2 d`` plus the wander (the "drawn" row).  The wander starts at 0
    at switch-on (ratetable.sensors.long_time), so its s.d. stays below the flicker sum's stationary s.d.,
    ~2.3 B (B = 0.003 deg/h for the nav FOG; the rate random walk adds K sqrt(2.7 s), negligible): every
    "drawn" RMS is below 2.3 B and above 0 (the wander is there)."""
    from ratetable.sensors import get_grade

    grade = get_grade("nav-fog")
    dph = math.pi / 180 / 3600
    d, B = grade.bias_bound / dph, grade.bias_instability / dph
    rows = list(csv.DictReader(open(study / "bias.csv")))
    assert {r["estimator"] for r in rows} == {"kf", "ks", "window", "ks_run", "window_run", "window_stream", "drawn"}
    drawn = {(r["rate_dps"], r["angle_deg"]): float(r["rms_dph"]) for r in rows if r["estimator"] == "drawn"
             and int(r["windows"])}
    assert len(drawn) == 10 and max(drawn.values()) < 2.3 * B and min(drawn.values()) > 0
    for r in rows:
        if r["estimator"] in ("window", "window_run") and int(r["windows"]):
            assert float(r["rms_dph"]) <= 2 * d * 1.0001 + drawn[(r["rate_dps"], r["angle_deg"])], r
        if int(r["windows"]):
            assert math.isclose(float(r["prior_dph"]), d / math.sqrt(3), rel_tol=1e-9)
            assert 0 < float(r["bound_dph"]) <= float(r["prior_dph"])


def test_rates_and_span_choose_the_runs_and_the_windows(table_fmu, tmp_path):
    """``--rates`` holds only the given rates and ``--span`` sets the analysed span: at 0.01 deg/s over a
    0.5 s span the 0.001 deg (0.1 s) windows are the span's 5 non-overlapping ones, the 0.01 deg (1 s)
    windows longer than the span are not run (0 windows, NaN), and only that rate is in the tables."""
    out = tmp_path / "short"
    assert main(["lowrate-study", "--grades", "tactical-fog", "--rates", "0.01", "--span", "0.5", "--runs", "1",
                 "--out", str(out), "--fmu", str(table_fmu), "--no-progress"]) == 0
    rows = list(csv.DictReader(open(out / "study.csv")))
    assert {float(r["rate_dps"]) for r in rows} == {0.01}
    assert len(rows) == 4 * 14
    by = {(float(r["angle_deg"]), r["estimator"]): r for r in rows}
    assert int(by[(0.001, "enc_2pt")]["windows"]) == 5
    assert int(by[(0.001, "window_run")]["windows"]) == 5
    assert int(by[(0.01, "enc_2pt")]["windows"]) == 0 and math.isnan(float(by[(0.01, "enc_2pt")]["rms_pct"]))
    assert {float(r["rate_dps"]) for r in csv.DictReader(open(out / "allan.csv"))} == {0.01}
    assert (out / "study.png").stat().st_size > 0


def test_an_earlier_study_is_not_replaced_without_force(tmp_path, capsys):
    """An --out folder holding an earlier study's files is refused before any run, naming them, and the
    files are left as they were."""
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "study.csv").write_text("an earlier study\n")
    assert main(["lowrate-study", "--rates", "0.01", "--span", "0.5", "--runs", "1", "--out", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "already holds study.csv" in err and "--force" in err, err
    assert (out / "study.csv").read_text() == "an earlier study\n"
    assert sorted(f.name for f in out.iterdir()) == ["study.csv"]


@pytest.mark.parametrize("argv, text", [(["--span", "0"], "--span"), (["--span", "nan"], "--span"),
                                        (["--rates", "0.01", "-1"], "--rates"),
                                        (["--rates", "0.01", "0.01"], "--rates")])
def test_bad_rates_and_span_are_refused(tmp_path, capsys, argv, text):
    """Refused before any run, naming the option and the value, and nothing written."""
    assert main(["lowrate-study", "--out", str(tmp_path / "x"), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert f"error: {text} must be" in err and argv[-1] in err, err
    assert not (tmp_path / "x").exists()


def test_full_and_span_are_exclusive(tmp_path):
    with pytest.raises(SystemExit):
        main(["lowrate-study", "--out", str(tmp_path / "x"), "--full", "--span", "5"])


def test_a_missing_fmu_is_refused_before_the_folder_is_made(tmp_path, capsys):
    """A --fmu that is not there: exit 2 naming it, and the --out folder not created."""
    out = tmp_path / "new" / "study"
    assert main(["lowrate-study", "--rates", "0.01", "--span", "0.5", "--runs", "1", "--out", str(out),
                 "--fmu", str(tmp_path / "nope.fmu"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"--fmu {tmp_path / 'nope.fmu'}: FMU not found" in err, err
    assert not (tmp_path / "new").exists()


def test_ctrl_c_keeps_the_finished_runs(table_fmu, tmp_path, monkeypatch, capsys):
    """Ctrl-C during the second of two runs: exit 130, the tables of the first run written and named, the
    second rate's cells empty (0 windows), the first rate's as in a study of that rate alone."""
    import ratetable.cli.lowrate_study as study

    real = study._feedback_run
    calls = []

    def feedback_then_ctrl_c(fmu, suite, w, seed, span, feedback):
        calls.append(w)
        if len(calls) > 3:  # the first run's three feedback flights are done: Ctrl-C in the second run
            raise KeyboardInterrupt
        return real(fmu, suite, w, seed, span, feedback)

    monkeypatch.setattr(study, "_feedback_run", feedback_then_ctrl_c)
    out = tmp_path / "cut"
    rc = main(["lowrate-study", "--grades", "tactical-fog", "--rates", "0.01", "0.1", "--span", "0.5",
               "--runs", "1", "--out", str(out), "--fmu", str(table_fmu), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130, err
    assert "interrupted after 1 of 2 runs" in err and f"kept what was written: {out / 'study.csv'}" in err, err
    rows = list(csv.DictReader(open(out / "study.csv")))
    windows = {}
    for r in rows:
        windows.setdefault(float(r["rate_dps"]), []).append(int(r["windows"]))
    assert set(windows) == {0.01, 0.1}
    assert max(windows[0.01]) > 0 and max(windows[0.1]) == 0
    assert (out / "study.png").stat().st_size > 0 and (out / "allan.png").stat().st_size > 0
    # the first rate's cells equal a study of that rate alone (same seed: the same first run)
    monkeypatch.setattr(study, "_feedback_run", real)
    alone = tmp_path / "alone"
    assert main(["lowrate-study", "--grades", "tactical-fog", "--rates", "0.01", "--span", "0.5", "--runs", "1",
                 "--out", str(alone), "--fmu", str(table_fmu), "--no-progress"]) == 0
    ref = [r for r in csv.DictReader(open(alone / "study.csv"))]
    got = [r for r in rows if float(r["rate_dps"]) == 0.01]
    assert got == ref
