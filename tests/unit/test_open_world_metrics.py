"""The open-world figures beside the paper's accuracy, and the assigner's score normalisation, by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from objm.errors import ConfigError, DataError
from objm.method.assignment import (dual_softmax, hungarian_assignment, normalise_similarity,
                                    zscore_similarity)
from objm.method.metrics import OpenWorldCounts, open_world_counts, open_world_metrics, score_problem
from objm.types import Crop, MatchingProblem
from objm_plugins.assigners import ArgmaxAssigner, HungarianAssigner

_PIXEL = np.zeros((1, 1, 3), dtype=np.uint8)
_MASK = np.zeros((1, 1), dtype=bool)


def _problem(sources: list[str | None], targets: list[str | None], match_by: str = "label") -> MatchingProblem:
    def crops(side: str, labels: list[str | None]) -> list[Crop]:
        return [Crop(image=_PIXEL, mask=_MASK, label=lab, instance=lab, key=f"{side}{k}")
                for k, lab in enumerate(labels)]

    return MatchingProblem(id="p", source=crops("s", sources), target=crops("t", targets), labels=[], match_by=match_by)


# The README's worked example: targets mug, bowl, banana; sources mug, bowl, drill.
# drill is a distractor (no target has it), banana is missing (no source has it).
README = _problem(["mug", "bowl", "drill"], ["mug", "bowl", "banana"])


def _figures(assignment: list[int]) -> dict:
    score = score_problem(README, np.array(assignment))
    return {"accuracy": score.correct / score.valid, **open_world_metrics(score.open_world)}


def test_readme_example_without_a_threshold_every_target_takes_a_source():
    # mug→mug, bowl→bowl, banana→drill (the assigner without a threshold pairs every target).
    m = _figures([0, 1, 2])
    assert m["accuracy"] == 1.0  # the paper's: banana has no partner, it is not counted
    assert (m["targets"], m["partnered"], m["unpartnered"]) == (3, 2, 1)
    assert (m["pairs_predicted"], m["pairs_correct"], m["left_unmatched"]) == (3, 2, 0)
    assert m["correct_match_rate"] == 1.0  # 2 / 2
    assert m["no_match_rate"] == 0.0  # 0 / 1: banana was paired
    assert m["precision"] == pytest.approx(2 / 3)  # 2 right of 3 pairs
    assert m["recall"] == 1.0  # 2 / 2
    assert m["f1"] == pytest.approx(0.8)  # 2·2 / (3 + 2)
    assert m["open_accuracy"] == pytest.approx(2 / 3)  # (2 + 0) / 3


def test_readme_example_with_a_good_threshold_banana_is_left_unmatched():
    m = _figures([0, 1, -1])
    assert m["accuracy"] == 1.0
    assert (m["pairs_predicted"], m["pairs_correct"], m["left_unmatched"]) == (2, 2, 1)
    assert (m["no_match_rate"], m["precision"], m["recall"], m["f1"], m["open_accuracy"]) == (1.0, 1.0, 1.0, 1.0, 1.0)


def test_readme_example_with_a_threshold_too_high_bowl_is_lost_too():
    m = _figures([0, -1, -1])
    assert m["accuracy"] == 0.5  # bowl, partnered, left unmatched: wrong
    assert (m["pairs_predicted"], m["pairs_correct"], m["left_unmatched"]) == (1, 1, 1)
    assert (m["no_match_rate"], m["precision"], m["recall"]) == (1.0, 1.0, 0.5)
    assert m["f1"] == pytest.approx(2 / 3)  # 2·1 / (1 + 2)
    assert m["open_accuracy"] == pytest.approx(2 / 3)  # (1 + 1) / 3


def test_wrong_pair_of_a_partnered_target_counts_against_precision_and_recall():
    # mug→bowl (wrong), bowl→mug (wrong), banana→-1 (right): nothing correct.
    m = _figures([1, 0, -1])
    assert (m["pairs_predicted"], m["pairs_correct"]) == (2, 0)
    assert (m["precision"], m["recall"], m["f1"], m["no_match_rate"]) == (0.0, 0.0, 0.0, 1.0)
    assert m["open_accuracy"] == pytest.approx(1 / 3)


def test_counts_are_summed_over_problems_before_dividing():
    a = score_problem(README, np.array([0, 1, 2])).open_world  # P 2/3, no-match 0/1
    b = score_problem(_problem(["cup"], ["cup", "fork"]), np.array([0, -1])).open_world  # P 1/1, no-match 1/1
    total = a + b
    assert total == OpenWorldCounts(targets=5, partnered=3, pairs_predicted=4, pairs_correct=3, left_unmatched=1)
    m = open_world_metrics(total)
    assert m["precision"] == 0.75  # 3/4, not the mean (2/3 + 1) / 2
    assert m["no_match_rate"] == 0.5  # 1/2
    assert m["f1"] == pytest.approx(6 / 7)  # 2·3 / (4 + 3)


def test_balanced_fully_matched_problems_agree_with_the_paper_accuracy():
    p = _problem(["a", "b", "c", "d"], ["d", "c", "b", "a"])
    score = score_problem(p, np.array([3, 1, 2, 0]))  # two right, two swapped
    m = open_world_metrics(score.open_world)
    acc = score.correct / score.valid
    assert acc == 0.5
    assert m["correct_match_rate"] == m["recall"] == m["precision"] == m["f1"] == m["open_accuracy"] == acc
    assert m["no_match_rate"] is None and m["unpartnered"] == 0  # undefined, not 0 or 1


def test_unknown_identity_is_a_target_without_a_partner():
    p = _problem(["cup", "bowl"], ["cup", None])
    left = open_world_metrics(score_problem(p, np.array([0, -1])).open_world)
    assert (left["unpartnered"], left["left_unmatched"], left["no_match_rate"]) == (1, 1, 1.0)
    paired = open_world_metrics(score_problem(p, np.array([0, 1])).open_world)
    assert (paired["pairs_predicted"], paired["pairs_correct"], paired["precision"]) == (2, 1, 0.5)


def test_same_instance_problems_need_the_same_instance():
    p = MatchingProblem(id="p", labels=[], match_by="instance",
                        source=[Crop(_PIXEL, _MASK, "mug", "mug/red", "s0")],
                        target=[Crop(_PIXEL, _MASK, "mug", "mug/blue", "t0")])
    m = open_world_metrics(score_problem(p, np.array([0])).open_world)
    assert (m["partnered"], m["pairs_correct"], m["precision"], m["no_match_rate"]) == (0, 0, 0.0, 0.0)
    assert m["recall"] is None and m["f1"] == 0.0  # 2·0 / (1 + 0)


def test_undefined_rates_are_none_and_f1_is_defined_where_either_count_is_positive():
    nothing = open_world_metrics(OpenWorldCounts())
    assert all(nothing[k] is None for k in ("correct_match_rate", "no_match_rate", "precision", "recall", "f1",
                                           "open_accuracy"))
    unmatched = open_world_metrics(OpenWorldCounts(targets=2, partnered=2))  # nothing predicted
    assert unmatched["precision"] is None and unmatched["recall"] == 0.0 and unmatched["f1"] == 0.0


def test_source_direction_scores_sources_but_open_world_reads_targets():
    p = _problem(["mug", "bowl", "drill"], ["mug", "bowl", "banana"])
    score = score_problem(p, np.array([0, 1, -1]), source_assignment=np.array([0, 1, 2]))
    assert (score.correct, score.valid) == (2, 2)  # sources mug, bowl valid and right; drill has no partner
    assert score.open_world == OpenWorldCounts(targets=3, partnered=2, pairs_predicted=2, pairs_correct=2,
                                               left_unmatched=1)


@pytest.mark.parametrize("counts", [OpenWorldCounts(targets=1, partnered=2),
                                    OpenWorldCounts(targets=2, partnered=1, pairs_predicted=1, pairs_correct=2),
                                    OpenWorldCounts(targets=2, partnered=2, left_unmatched=1)])
def test_impossible_counts_are_refused(counts):
    with pytest.raises(DataError, match="inconsistent open-world counts"):
        open_world_metrics(counts)


def test_outcomes_and_assignment_must_line_up():
    with pytest.raises(DataError, match="2 target outcome"):
        open_world_counts([True, None], [0])


# --------------------------------------------------------------------------- normalisation


HAND = np.array([[1.0, 2.0], [3.0, 4.0]])  # mean 2.5, population std sqrt(1.25)


def test_zscore_by_hand():
    z = 1 / math.sqrt(1.25)
    assert zscore_similarity(HAND) == pytest.approx(np.array([[-1.5 * z, -0.5 * z], [0.5 * z, 1.5 * z]]))


def test_dual_softmax_by_hand():
    # Z = [[-1.3416, -0.4472], [0.4472, 1.3416]]; both rows differ by 0.8944, both columns by 1.7889:
    # row softmax [0.29020, 0.70980] (each row), column softmax [0.14321, 0.85679] (each column).
    row, col = 1 / (1 + math.exp(2 / math.sqrt(5))), 1 / (1 + math.exp(4 / math.sqrt(5)))
    want = np.array([[row * col, (1 - row) * col], [row * (1 - col), (1 - row) * (1 - col)]])
    assert want == pytest.approx(np.array([[0.041560, 0.101653], [0.248637, 0.608150]]), abs=1e-6)
    assert dual_softmax(HAND, 1.0) == pytest.approx(want)
    assert normalise_similarity(HAND, "softmax", 1.0) == pytest.approx(want)


def test_softmax_is_sharper_at_a_lower_temperature_and_scale_free():
    assert dual_softmax(HAND, 0.5)[1, 1] == pytest.approx(0.833499, abs=1e-6)
    assert dual_softmax(HAND, 0.5)[1, 1] > dual_softmax(HAND, 1.0)[1, 1]
    # CLIP-SemFeat-sized scores (×0.001, shifted) give the same P.
    assert dual_softmax(0.001 * HAND + 0.004, 1.0) == pytest.approx(dual_softmax(HAND, 1.0))


def test_constant_and_empty_matrices():
    flat = np.full((2, 3), 0.007)
    assert (zscore_similarity(flat) == 0).all()
    assert dual_softmax(flat, 0.1) == pytest.approx(np.full((2, 3), 1 / 3 * 1 / 2))
    assert dual_softmax(np.zeros((0, 3)), 1.0).shape == (0, 3)
    assert (normalise_similarity(HAND, "none") == HAND).all()


def test_threshold_applies_to_the_normalised_scores():
    # Raw scores of two problems on different scales; one zscore threshold of 0.5 standard deviations
    # above the problem's mean keeps exactly the diagonal in both.
    s = np.array([[0.9, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.3]])
    for scale in (1.0, 0.01):
        a = HungarianAssigner(threshold=0.5, normalise="zscore").assign(scale * s)
        assert a.tolist() == [0, 1, -1]
        assert hungarian_assignment(scale * s, threshold=0.5).tolist() == ([0, 1, -1] if scale == 1 else [-1, -1, -1])
    assert ArgmaxAssigner(threshold=0.5, normalise="zscore").assign(0.01 * s).tolist() == [0, 1, -1]


@pytest.mark.parametrize("kwargs, message", [
    ({"normalise": "minmax"}, "assigner.normalise must be one of none, zscore, softmax, got 'minmax'"),
    ({"normalise": "softmax", "temperature": 0}, "assigner.temperature must be a finite number > 0, got 0"),
    ({"temperature": float("nan")}, "assigner.temperature must be a finite number > 0"),
])
def test_bad_normalisation_options_are_one_line_errors(kwargs, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        HungarianAssigner(**kwargs)
