"""Calibrating the "no match": threshold fitting on problems whose best threshold is known, and the file."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from objm.errors import ConfigError, DataError
from objm.method.assignment import hungarian_assignment
from objm.method.calibration import (assigner_identity, config_calibration, matcher_identity, read_calibration,
                                     verify_calibration, write_calibration)
from objm.method.metrics import OpenWorldCounts, open_world_metrics
from objm.method.threshold_fit import CalibrationProblem, candidate_thresholds, evaluate, fit_calibration, fit_setting
from objm_plugins.assigners import HungarianAssigner


def _hungarian(s: np.ndarray, threshold: float | None) -> np.ndarray:
    return hungarian_assignment(s, threshold=threshold)


def _problem(k: int) -> CalibrationProblem:
    """Targets a, b, x; sources a, b, d1, d2: x is missing from the sources, d1 and d2 are distractors.

    Right pairs score 0.80 + k/100 (a) and 0.90 + k/100 (b); x's best wrong pair 0.40 + k/100.
    """
    e = k / 100
    s = np.array([[0.80 + e, 0.10, 0.20, 0.10],
                  [0.10, 0.90 + e, 0.10, 0.20],
                  [0.20, 0.10, 0.40 + e, 0.30]])
    right = np.zeros((3, 4), dtype=bool)
    right[0, 0] = right[1, 1] = True
    return CalibrationProblem(similarity=s, right=right, key=f"p{k}")


PROBLEMS = [_problem(k) for k in range(5)]


def test_without_a_threshold_x_takes_a_distractor():
    counts = evaluate(PROBLEMS, _hungarian, None)
    assert counts == OpenWorldCounts(targets=15, partnered=10, pairs_predicted=15, pairs_correct=10, left_unmatched=0)
    assert open_world_metrics(counts)["f1"] == pytest.approx(0.8)  # 2·10 / (15 + 10)


def test_candidates_are_midpoints_between_the_scores_of_the_unthresholded_pairs():
    cands = candidate_thresholds([p.similarity for p in PROBLEMS], _hungarian, 64)
    assert cands[0] is None
    scores = sorted({round(0.4 + k / 100, 10) for k in range(5)} | {round(0.8 + k / 100, 10) for k in range(5)}
                    | {round(0.9 + k / 100, 10) for k in range(5)})
    assert cands[1:] == pytest.approx([(a + b) / 2 for a, b in zip(scores, scores[1:])])
    # Thinned to n_thresholds + 1 quantiles of those scores.
    assert len(candidate_thresholds([p.similarity for p in PROBLEMS], _hungarian, 3)) == 1 + 3


def test_the_known_best_threshold_is_found():
    # Every wrong pair scores <= 0.44, every right one >= 0.80: only the midpoint 0.62 leaves x
    # unmatched and keeps a and b; F1 is 1 there and below 1 at every other candidate.
    fit = fit_setting(PROBLEMS, _hungarian, normalise="none", n_thresholds=64)
    assert fit.best.threshold == pytest.approx(0.62)
    assert fit.best.f1 == 1.0
    assert fit.best.counts == OpenWorldCounts(targets=15, partnered=10, pairs_predicted=10, pairs_correct=10,
                                              left_unmatched=5)
    assert sum(1 for p in fit.curve if p.f1 == 1.0) == 1
    assert [p.threshold for p in fit.curve][0] is None and fit.curve[0].f1 == pytest.approx(0.8)


def test_the_grid_keeps_the_first_setting_of_the_best_f1():
    result = fit_calibration(PROBLEMS, _hungarian, normalisations=["none", "zscore", "softmax"],
                             temperatures=[1.0, 0.1], n_thresholds=64)
    assert [(f.normalise, f.temperature) for f in result.settings] == [
        ("none", 1.0), ("zscore", 1.0), ("softmax", 0.1), ("softmax", 1.0)]
    assert all(f.best.f1 == 1.0 for f in result.settings)  # separable at every normalisation
    assert (result.normalise, result.temperature) == ("none", 1.0) and result.threshold == pytest.approx(0.62)


def test_held_out_problems_score_the_fitted_threshold():
    held = [_problem(k) for k in range(10, 13)]  # right pairs >= 0.90, wrong <= 0.52: 0.62 still separates
    counts = evaluate(held, _hungarian, 0.62)
    assert open_world_metrics(counts)["f1"] == 1.0 and counts.left_unmatched == 3


def test_where_no_threshold_helps_none_is_kept():
    balanced = [CalibrationProblem(np.array([[0.9, 0.1], [0.2, 0.8]]), np.eye(2, dtype=bool), "b")]
    fit = fit_setting(balanced, _hungarian, n_thresholds=8)
    assert [p.threshold for p in fit.curve] == [None, pytest.approx(0.85)]
    assert [p.f1 for p in fit.curve] == pytest.approx([1.0, 2 / 3])  # the midpoint 0.85 loses the 0.8 pair
    assert fit.best.threshold is None and fit.best.f1 == 1.0


@pytest.mark.parametrize("kwargs, error, message", [
    ({"normalisations": []}, ConfigError, "calibrate.normalise is empty"),
    ({"normalisations": ["rank"]}, ConfigError, "assigner.normalise must be one of"),
    ({"n_thresholds": 0}, ConfigError, "calibrate.n_thresholds must be an integer >= 1"),
])
def test_bad_grids_are_refused(kwargs, error, message):
    with pytest.raises(error, match=message):
        fit_calibration(PROBLEMS, _hungarian, **kwargs)


def test_no_problem_to_fit_on_is_refused():
    with pytest.raises(DataError, match="no problem to calibrate on"):
        fit_calibration([], _hungarian)


# --------------------------------------------------------------------------- the file


def _content(**changes) -> dict:
    content = {"matcher": matcher_identity("colour_hist", {"_name_": "colour_hist", "hue_bins": 30, "device": "cpu",
                                                           "pixels": "crop"}, "none"),
               "assigner": assigner_identity("hungarian", {"_name_": "hungarian", "threshold": None}),
               "normalise": "zscore", "temperature": 1.0, "threshold": 1.25,
               "fit": {"seed": 0, "n_problems": 5, "f1": 0.9}, "held_out": {"seed": 1, "n_problems": 5, "f1": 0.85}}
    content.update(changes)
    return content


def test_a_written_calibration_reads_back_with_its_blake2b(tmp_path):
    path = tmp_path / "cal.yaml"
    data = write_calibration(path, _content())
    assert path.read_bytes() == data
    cal = read_calibration(path)
    assert cal.blake2b == hashlib.blake2b(data).hexdigest() and len(cal.blake2b) == 128
    assert (cal.normalise, cal.temperature, cal.threshold) == ("zscore", 1.0, 1.25)
    assert cal.matcher["config"] == {"hue_bins": 30, "pixels": "crop"}  # device does not change S
    assert cal.fit["f1"] == 0.9 and cal.summary()["held_out_f1"] == 0.85


def test_the_assigner_applies_the_file(tmp_path):
    path = tmp_path / "cal.yaml"
    write_calibration(path, _content())
    a = HungarianAssigner(calibration=str(path))
    assert (a.threshold, a.normalise, a.temperature) == (1.25, "zscore", 1.0)
    s = np.array([[0.9, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.3]])  # z of 0.9, 0.8 > 1.25; of 0.3 not
    assert a.assign(s).tolist() == [0, 1, -1]
    with pytest.raises(ConfigError, match=r"cannot be combined with assigner.threshold=0.5"):
        HungarianAssigner(calibration=str(path), threshold=0.5)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("threshold: 1.25", "threshold: 1.25\nthreshold: 2.0"), "duplicate key 'threshold'"),
    (lambda t: t.replace("hue_bins: 30", "hue_bins: 31"), "its matcher hash does not match"),
    (lambda t: t.replace("normalise: zscore", "normalise: rank"), "normalise must be one of none, zscore, softmax"),
    (lambda t: t.replace("temperature: 1.0", "temperature: -1"), "temperature must be a finite number > 0"),
    (lambda t: t.replace("objm-calibration/1", "objm-calibration/9"), "format is 'objm-calibration/9'"),
])
def test_a_damaged_file_is_a_one_line_error(tmp_path, edit, message):
    path = tmp_path / "cal.yaml"
    write_calibration(path, _content())
    path.write_text(edit(path.read_text()))
    with pytest.raises(DataError, match=message) as err:
        read_calibration(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_a_missing_file_names_the_command_that_writes_one(tmp_path):
    with pytest.raises(DataError, match=r"calibration file .*nope.yaml not found — write one with objm calibrate"):
        HungarianAssigner(calibration=str(tmp_path / "nope.yaml"))


def test_another_matcher_or_assigner_is_refused(tmp_path):
    path = tmp_path / "cal.yaml"
    write_calibration(path, _content())
    cal = read_calibration(path)
    same = matcher_identity("colour_hist", {"hue_bins": 30, "pixels": "crop", "device": "cuda", "cache": False}, "none")
    verify_calibration(cal, same, assigner_identity("hungarian", {"threshold": 0.3}))  # neutral keys differ only
    other = matcher_identity("colour_hist", {"hue_bins": 16, "pixels": "crop"}, "none")
    with pytest.raises(ConfigError, match=r"fitted for another matcher \(hue_bins: 30 vs 16 \(file vs this run\)\) "
                                          r"— calibrate this matcher: objm calibrate matcher=colour_hist"):
        verify_calibration(cal, other, assigner_identity("hungarian", {}))
    with pytest.raises(ConfigError, match=r"fitted with assigner hungarian, this run uses argmax \(direction=target\)"):
        verify_calibration(cal, same, assigner_identity("argmax", {"direction": "target"}))


def test_a_run_config_records_the_file_hash(tmp_path):
    path = tmp_path / "cal.yaml"
    write_calibration(path, _content())
    resolved = {"assigner": {"_name_": "hungarian", "calibration": str(path)}}
    cal = config_calibration(resolved)
    assert resolved["assigner"]["calibration_blake2b"] == cal.blake2b[:16]
    assert config_calibration({"assigner": {"_name_": "hungarian", "calibration": None}}) is None
