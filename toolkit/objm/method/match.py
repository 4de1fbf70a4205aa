"""One matching step, the same for a benchmark problem and a robot's two images.

``match(matcher, assigner, problem)`` is the paper's pipeline after segmentation:
S = ``matcher.similarity(source, target, labels)`` (targets × sources), checked for
shape, then the assignment (:func:`objm.method.assignment.assign_problem`: a matcher
whose rule is the assignment — CLIP-Discrete — assigns itself; an argmax per source
gives each source a target; else the assigner), then the paper's score.
``objm run`` (:mod:`objm.commands.benchmark`) and ``objm rearrange`` both call it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from objm.errors import DataError
from objm.method.assignment import assign_problem
from objm.method.metrics import ProblemScore, score_problem
from objm.types import MatchingProblem

__all__ = ["Match", "match", "check_similarity"]


@dataclass(frozen=True)
class Match:
    """The outcome of one matching step.

    Attributes:
        similarity: ``(n_target, n_source)`` float matrix S.
        assignment: ``(n_target,)`` int64, each target's source index, -1 = unmatched.
        source_assignment: ``(n_source,)`` int64 each source's target when the assigner
            assigns per source (``assigner.direction=source``), else None.
        score: the paper's accuracy terms for this problem.
    """

    similarity: np.ndarray
    assignment: np.ndarray
    source_assignment: np.ndarray | None
    score: ProblemScore


def check_similarity(similarity: Any, problem: MatchingProblem, who: str = "the matcher") -> np.ndarray:
    """``similarity`` as an array of shape (targets, sources), or a one-line DataError."""
    s = np.asarray(similarity)
    expected = (len(problem.target), len(problem.source))
    if s.shape != expected:
        raise DataError(f"{who} returned a similarity of shape {s.shape} for problem {problem.id!r}; "
                        f"expected {expected} (targets × sources)")
    return s


def match(matcher: Any, assigner: Any, problem: MatchingProblem, similarity: np.ndarray | None = None,
          *, matcher_name: str | None = None) -> Match:
    """Match one problem's targets to its sources and score the result.

    Args:
        matcher: a :class:`~objm.protocols.Matcher`.
        assigner: a :class:`~objm.protocols.Assigner`.
        problem: the crops of both scenes (and the K labels).
        similarity: S already computed for this problem (a batching matcher's
            ``similarity_many``); computed here when None.
        matcher_name: how errors name the matcher.

    Returns:
        A :class:`Match`.

    Raises:
        DataError: S has the wrong shape, or an assignment is invalid (naming the problem).
    """
    who = f"matcher {matcher_name!r}" if matcher_name else "the matcher"
    if similarity is None:
        similarity = matcher.similarity(problem.source, problem.target, problem.labels)
    s = check_similarity(similarity, problem, who)
    try:
        assignment, by_source = assign_problem(matcher, assigner, s)
    except DataError as exc:
        raise DataError(f"problem {problem.id!r}: {exc}") from exc
    assignment = np.asarray(assignment, dtype=np.int64)
    return Match(s, assignment, by_source, score_problem(problem, assignment, source_assignment=by_source))
