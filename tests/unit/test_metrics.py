"""The paper's micro-averaged accuracy on hand-made problems."""

from __future__ import annotations

import math

import numpy as np
import pytest

from objm.errors import DataError
from objm.method.metrics import AccuracyAccumulator, ProblemScore, accuracy, score_problem
from objm.types import Crop, MatchingProblem


def crop(key, label=None, instance=None):
    return Crop(
        image=np.zeros((2, 2, 3), dtype=np.uint8),
        mask=np.ones((2, 2), dtype=bool),
        label=label,
        instance=instance,
        key=key,
    )


def problem(pid, source_labels, target_labels, match_by="label", source_inst=None, target_inst=None):
    source_inst = source_inst or [None] * len(source_labels)
    target_inst = target_inst or [None] * len(target_labels)
    src = [crop(f"{pid}/s{i}", lab, ins) for i, (lab, ins) in enumerate(zip(source_labels, source_inst))]
    tgt = [crop(f"{pid}/t{i}", lab, ins) for i, (lab, ins) in enumerate(zip(target_labels, target_inst))]
    return MatchingProblem(id=pid, source=src, target=tgt, labels=sorted(set(source_labels)), match_by=match_by)


def test_micro_average_not_mean_of_problems():
    # Problem A: 3 valid targets, 2 correct (2/3). Problem B: 1 valid, 1 correct (1/1).
    a = problem("a", ["cup", "bowl", "fork"], ["cup", "bowl", "fork"])
    b = problem("b", ["pen", "mug"], ["pen"])
    sa = score_problem(a, np.array([0, 1, 0]))  # cup, bowl right; fork→cup wrong
    sb = score_problem(b, np.array([0]))
    assert (sa.correct, sa.valid, sa.per_target) == (2, 3, [True, True, False])
    assert (sb.correct, sb.valid) == (1, 1)
    acc = AccuracyAccumulator()
    acc.add(sa)
    acc.add(sb)
    assert (acc.correct, acc.valid, acc.n_problems) == (3, 4, 2)
    assert acc.accuracy == pytest.approx(3 / 4)  # not (2/3 + 1) / 2 = 5/6
    assert acc.as_dict() == {"accuracy": 0.75, "correct": 3, "valid": 4}


def test_targets_without_partner_are_not_counted():
    # "spoon" is not among the sources, a None label never counts.
    p = problem("p", ["cup", "bowl"], ["cup", "spoon", None])
    s = score_problem(p, np.array([0, 1, 1]))
    assert s == ProblemScore(correct=1, valid=1, per_target=[True, None, None])


def test_unmatched_valid_target_counts_as_wrong():
    p = problem("p", ["cup", "bowl"], ["cup", "bowl"])
    s = score_problem(p, np.array([-1, 1]))
    assert (s.correct, s.valid, s.per_target) == (1, 2, [False, True])


def test_label_matching_accepts_any_object_of_the_class():
    # Cross-instance: two cups on each side; either source cup is right for either target cup.
    p = problem("p", ["cup", "cup", "bowl"], ["cup", "cup"], source_inst=["c1", "c2", "b"], target_inst=["c3", "c4"])
    assert score_problem(p, np.array([1, 1])).correct == 2


def test_instance_matching_needs_the_same_object():
    p = problem(
        "p",
        ["cup", "cup", "bowl"],
        ["cup", "cup", "plate"],
        match_by="instance",
        source_inst=["c1", "c2", "b1"],
        target_inst=["c2", "c1", "p9"],
    )
    s = score_problem(p, np.array([1, 1, 2]))
    # t0 (c2)→s1 (c2) right; t1 (c1)→s1 (c2) wrong although both are cups; p9 has no partner.
    assert s.per_target == [True, False, None]
    assert (s.correct, s.valid) == (1, 2)


def test_accuracy_function():
    assert accuracy(3, 4) == 0.75
    assert math.isnan(accuracy(0, 0))
    with pytest.raises(DataError, match="correct=5, valid=4"):
        accuracy(5, 4)
    with pytest.raises(DataError):
        accuracy(-1, 4)
    assert math.isnan(AccuracyAccumulator().accuracy)


@pytest.mark.parametrize(
    "assignment, match",
    [
        (np.array([0]), r"assignment has shape \(1,\), expected \(2,\)"),
        (np.array([[0, 1]]), r"assignment has shape \(1, 2\)"),
        (np.array([0, 2]), r"value\(s\) \[2\] out of range; expected a source index in 0..1 or -1"),
        (np.array([-2, 0]), r"\[-2\] out of range"),
        (np.array([0.0, 1.0]), "must hold integers"),
    ],
)
def test_bad_assignment(assignment, match):
    p = problem("bad", ["cup", "bowl"], ["cup", "bowl"])
    with pytest.raises(DataError, match=match):
        score_problem(p, assignment)


def test_empty_problem():
    p = problem("e", ["cup"], [])
    assert score_problem(p, np.array([], dtype=np.int64)) == ProblemScore(0, 0, [])
