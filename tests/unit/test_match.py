"""objm.method.match: one step (S, assignment, score) shared by the benchmark and the robot."""

from __future__ import annotations

import numpy as np
import pytest

from objm.errors import DataError
from objm.method.match import match
from objm.types import Crop, MatchingProblem


def _crop(key: str, label: str) -> Crop:
    return Crop(image=np.zeros((2, 2, 3), np.uint8), mask=np.ones((2, 2), bool), label=label, instance=None, key=key)


class FixedMatcher:
    def __init__(self, s):
        self.s = np.asarray(s, float)

    def similarity(self, source, target, labels):
        return self.s


class Argmax:
    def assign(self, s):
        return np.asarray(s).argmax(axis=1)


def _problem() -> MatchingProblem:
    src = [_crop("s0", "mug"), _crop("s1", "bowl"), _crop("s2", "fork")]
    tgt = [_crop("t0", "bowl"), _crop("t1", "mug")]
    return MatchingProblem(id="p", source=src, target=tgt, labels=["mug", "bowl", "fork"], match_by="label")


def test_match_assigns_and_scores_by_hand():
    # target 0 (bowl) -> source 1 (bowl): right; target 1 (mug) -> source 2 (fork): wrong.
    out = match(FixedMatcher([[0.1, 0.9, 0.0], [0.2, 0.1, 0.7]]), Argmax(), _problem())
    assert out.assignment.tolist() == [1, 2]
    assert (out.score.correct, out.score.valid) == (1, 2)
    assert out.source_assignment is None


def test_a_precomputed_similarity_is_used_and_a_wrong_shape_names_the_problem():
    out = match(FixedMatcher(np.zeros((9, 9))), Argmax(), _problem(), similarity=np.array([[0, 1, 0], [1, 0, 0.]]))
    assert (out.score.correct, out.score.valid) == (2, 2)
    with pytest.raises(DataError, match=r"matcher 'fixed' returned a similarity of shape \(3, 2\) for problem 'p'"):
        match(FixedMatcher(np.zeros((3, 2))), Argmax(), _problem(), matcher_name="fixed")
