"""The paper's matching accuracy (DESIGN.md, "Accuracy").

accuracy = total correct matches / total possible correct matches, micro-averaged
over all problems: the counts are summed over problems before dividing, so a
problem with many valid targets weighs more than one with few (this is *not* the
mean of per-problem accuracies).

Within a problem, target ``i`` is

- *valid* if ``problem.identity(target[i])`` is not None and equals the identity
  of at least one source (its label in cross-instance problems, its instance in
  same-instance ones, see :meth:`objm.types.MatchingProblem.identity`);
- *correct* if it is valid and its assigned source (``assignment[i] != -1``) has
  the same identity.

Targets with no valid partner are not counted at all: no matcher could get them
right, so counting them would only shrink every matcher's score alike.

Source direction (an argmax read per source, ``assigner.direction=source``, the paper's
Fig. 5): the same definition with the roles swapped. Source ``j`` is *valid* if its identity
is not None and equals the identity of at least one target, and *correct* if it is valid and
the target it chose (``source_assignment[j] != -1``) has the same identity; accuracy = total
correct sources / total valid sources, micro-averaged likewise. Each source makes exactly
one choice, so "total possible correct matches" is the number of sources that have a
partner, and a many-to-one answer (several sources on one target) is credited once per
source that is right.

Open-world figures (beside the paper's accuracy, for problems where objects are missing
from one side: distractors, missing targets). Every target is either *partnered* (valid:
its identity appears among the sources) or *unpartnered* (no source can be right; its
identity is absent or unknown). A *predicted pair* is a target assigned a source
(``assignment[i] != -1``); it is *correct* if the source has the target's identity (so
its target is partnered). Summed over problems (micro-averaged, like the accuracy):

- ``correct_match_rate`` = correct pairs / partnered targets (the matched-correctly rate);
- ``no_match_rate`` = unpartnered targets left unmatched / unpartnered targets;
- ``precision`` = correct pairs / predicted pairs;
- ``recall`` = correct pairs / partnered targets (equal to ``correct_match_rate``: a target
  has at most one pair, and only a partnered one can be right);
- ``f1`` = 2 · correct pairs / (predicted pairs + partnered targets), the harmonic mean of
  precision and recall (0 when nothing is right, defined whenever either count is > 0);
- ``open_accuracy`` = (correct pairs + unpartnered targets left unmatched) / targets: every
  target's decision, "no match" included.

The paper's ``accuracy`` does not count unpartnered targets at all (whatever they were
assigned), exactly as before: on balanced problems (every target partnered) it equals
``correct_match_rate``, ``recall`` and ``open_accuracy``; and, where every target is assigned,
``precision`` and ``f1`` too. A fraction whose denominator is 0 is None (undefined, not 0).
These figures always read the per-target ``assignment``, also when the accuracy counts
sources (``assigner.direction=source``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from objm.errors import DataError
from objm.types import MatchingProblem

__all__ = ["ProblemScore", "score_problem", "accuracy", "AccuracyAccumulator", "OpenWorldCounts",
           "open_world_counts", "open_world_metrics", "OPEN_WORLD_RECORD_FIELDS", "OPEN_WORLD_COUNTS",
           "OPEN_WORLD_RATES"]

#: The per-problem counts a ``problems.jsonl`` line carries (targets = its number of target crops).
OPEN_WORLD_RECORD_FIELDS = ("partnered", "pairs_predicted", "pairs_correct", "left_unmatched")
#: The integer counts :func:`open_world_metrics` puts in ``results.json``'s ``metrics``.
OPEN_WORLD_COUNTS = ("targets", "partnered", "unpartnered", "pairs_predicted", "pairs_correct", "left_unmatched")
#: The fractions it puts there (None where undefined).
OPEN_WORLD_RATES = ("correct_match_rate", "no_match_rate", "precision", "recall", "f1", "open_accuracy")


@dataclass(frozen=True)
class OpenWorldCounts:
    """The open-world counts of one problem, or summed over many (``a + b``); see the module docstring.

    Attributes:
        targets: target crops.
        partnered: targets whose identity appears among the sources (the paper's valid targets).
        pairs_predicted: targets assigned a source.
        pairs_correct: targets assigned a source of their identity.
        left_unmatched: unpartnered targets assigned no source (-1): a correct "no match".
    """

    targets: int = 0
    partnered: int = 0
    pairs_predicted: int = 0
    pairs_correct: int = 0
    left_unmatched: int = 0

    @property
    def unpartnered(self) -> int:
        """Targets no source can be right for."""
        return self.targets - self.partnered

    def __add__(self, other: "OpenWorldCounts") -> "OpenWorldCounts":
        return OpenWorldCounts(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    def record_fields(self) -> dict[str, int]:
        """The per-problem fields of a ``problems.jsonl`` line (:data:`OPEN_WORLD_RECORD_FIELDS`)."""
        return {name: int(getattr(self, name)) for name in OPEN_WORLD_RECORD_FIELDS}


def open_world_counts(per_target: list[bool | None], assignment: list[int] | np.ndarray) -> OpenWorldCounts:
    """The open-world counts of one problem from its per-target outcomes and assignment.

    Args:
        per_target: :attr:`ProblemScore.per_target` (None = the target has no partner).
        assignment: each target's source index, -1 = unmatched.

    Returns:
        The :class:`OpenWorldCounts`.
    """
    assign = [int(a) for a in np.asarray(assignment).reshape(-1).tolist()]
    if len(assign) != len(per_target):
        raise DataError(f"{len(per_target)} target outcome(s) but an assignment of {len(assign)}")
    return OpenWorldCounts(
        targets=len(per_target),
        partnered=sum(1 for t in per_target if t is not None),
        pairs_predicted=sum(1 for a in assign if a != -1),
        pairs_correct=sum(1 for t in per_target if t is True),
        left_unmatched=sum(1 for t, a in zip(per_target, assign) if t is None and a == -1),
    )


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def open_world_metrics(counts: OpenWorldCounts) -> dict[str, int | float | None]:
    """The open-world ``metrics`` of ``results.json`` from summed counts (module docstring).

    Args:
        counts: the counts summed over every problem.

    Returns:
        :data:`OPEN_WORLD_COUNTS` (integers) then :data:`OPEN_WORLD_RATES` (fractions in [0, 1],
        None where the denominator is 0).

    Raises:
        DataError: counts that cannot come from any problem (e.g. more correct pairs than pairs).
    """
    c = counts
    if min(c.targets, c.partnered, c.pairs_predicted, c.pairs_correct, c.left_unmatched) < 0 \
            or c.partnered > c.targets or c.pairs_predicted > c.targets \
            or c.pairs_correct > min(c.pairs_predicted, c.partnered) or c.left_unmatched > c.unpartnered:
        raise DataError(f"inconsistent open-world counts {c}")
    return {
        "targets": c.targets, "partnered": c.partnered, "unpartnered": c.unpartnered,
        "pairs_predicted": c.pairs_predicted, "pairs_correct": c.pairs_correct, "left_unmatched": c.left_unmatched,
        "correct_match_rate": _ratio(c.pairs_correct, c.partnered),
        "no_match_rate": _ratio(c.left_unmatched, c.unpartnered),
        "precision": _ratio(c.pairs_correct, c.pairs_predicted),
        "recall": _ratio(c.pairs_correct, c.partnered),
        "f1": _ratio(2 * c.pairs_correct, c.pairs_predicted + c.partnered),
        "open_accuracy": _ratio(c.pairs_correct + c.left_unmatched, c.targets),
    }


@dataclass(frozen=True)
class ProblemScore:
    """The outcome of one problem.

    Attributes:
        correct: number of valid targets matched to a source of the same identity.
        valid: number of targets that have at least one valid partner among the sources.
        per_target: for each target, True (correct), False (valid but wrong or
            unmatched) or None (not valid, not counted).
        source_assignment: scored per source (the source direction): each source's target
            index or -1; None when targets are counted.
        per_source: with ``source_assignment``, for each source True / False / None as
            ``per_target``; ``correct`` and ``valid`` then count sources.
        open_world: the open-world counts of the per-target assignment (always targets; not
            compared by ``==``).
    """

    correct: int
    valid: int
    per_target: list[bool | None]
    source_assignment: list[int] | None = None
    per_source: list[bool | None] | None = None
    # Derived from per_target and the assignment, so left out of equality (two scores of the
    # paper's terms compare as before).
    open_world: OpenWorldCounts = field(default=OpenWorldCounts(), compare=False)


def _check_assignment(problem: MatchingProblem, assignment: np.ndarray, by_source: bool = False) -> np.ndarray:
    arr = np.asarray(assignment)
    n_target, n_source = len(problem.target), len(problem.source)
    what, n_rows, n_cols, row, col = ("source_assignment", n_source, n_target, "source", "target") if by_source \
        else ("assignment", n_target, n_source, "target", "source")
    if arr.ndim != 1 or arr.shape[0] != n_rows:
        raise DataError(
            f"problem {problem.id!r}: {what} has shape {arr.shape}, expected ({n_rows},) "
            f"(one {col} index or -1 per {row})"
        )
    if arr.size == 0:
        return arr.astype(np.int64)
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise DataError(f"problem {problem.id!r}: {what} must hold integers, got dtype {arr.dtype}")
    bad = (arr < -1) | (arr >= n_cols)
    if bad.any():
        raise DataError(
            f"problem {problem.id!r}: {what} value(s) {sorted(set(arr[bad].tolist()))} out of range; "
            f"expected a {col} index in 0..{n_cols - 1} or -1 (unmatched)"
        )
    return arr.astype(np.int64)


def _outcomes(chooser_ids: list[str | None], chosen_ids: list[str | None], choice: list[int]) -> list[bool | None]:
    """Per chooser: None (no partner among the chosen side), else whether its choice is right."""
    present = {i for i in chosen_ids if i is not None}
    return [None if ident is None or ident not in present else (j != -1 and chosen_ids[j] == ident)
            for ident, j in zip(chooser_ids, choice)]


def score_problem(problem: MatchingProblem, assignment: np.ndarray, *,
                  source_assignment: np.ndarray | None = None) -> ProblemScore:
    """Count the correct and the possible correct matches of one problem.

    Args:
        problem: the matching problem (its ``match_by`` decides what "same" means).
        assignment: ``(n_target,)`` int, source index per target or ``-1``.
        source_assignment: optional ``(n_source,)`` int, target index per source or ``-1``
            (an assigner read per source); if given, ``correct`` and ``valid`` count sources
            (see the module docstring) and ``per_target`` still describes ``assignment``.

    Returns:
        The :class:`ProblemScore`.

    Raises:
        DataError: if an assignment's shape, dtype or values do not fit the problem.
    """
    assign = _check_assignment(problem, assignment)
    source_ids = [problem.identity(c) for c in problem.source]
    target_ids = [problem.identity(c) for c in problem.target]
    per_target = _outcomes(target_ids, source_ids, assign.tolist())
    open_world = open_world_counts(per_target, assign)
    if source_assignment is not None:
        by_source = _check_assignment(problem, source_assignment, by_source=True).tolist()
        per_source = _outcomes(source_ids, target_ids, by_source)
        return ProblemScore(correct=sum(1 for t in per_source if t is True),
                            valid=sum(1 for t in per_source if t is not None), per_target=per_target,
                            source_assignment=[int(v) for v in by_source], per_source=per_source,
                            open_world=open_world)
    correct = sum(1 for t in per_target if t is True)
    valid = sum(1 for t in per_target if t is not None)
    return ProblemScore(correct=correct, valid=valid, per_target=per_target, open_world=open_world)


def accuracy(correct: int, valid: int) -> float:
    """The paper's accuracy from summed counts.

    Args:
        correct: total correct matches (summed over problems).
        valid: total possible correct matches (summed over problems).

    Returns:
        ``correct / valid`` in [0, 1]; ``float('nan')`` when ``valid == 0`` (no
        target had a partner, so accuracy is undefined rather than 0 or 1).

    Raises:
        DataError: if the counts are negative or ``correct > valid``.
    """
    correct, valid = int(correct), int(valid)
    if correct < 0 or valid < 0 or correct > valid:
        raise DataError(f"invalid counts correct={correct}, valid={valid}: need 0 <= correct <= valid")
    return math.nan if valid == 0 else correct / valid


@dataclass
class AccuracyAccumulator:
    """Running micro-averaged accuracy over many problems.

    Example::

        acc = AccuracyAccumulator()
        for problem in problems:
            acc.add(score_problem(problem, assigner.assign(S)))
        acc.accuracy

    Attributes:
        correct: correct matches so far.
        valid: possible correct matches so far.
        n_problems: problems added so far.
    """

    correct: int = 0
    valid: int = 0
    n_problems: int = 0

    def add(self, score: ProblemScore) -> ProblemScore:
        """Add one problem's score.

        Args:
            score: from :func:`score_problem`.

        Returns:
            ``score`` unchanged, so ``acc.add(score_problem(...))`` can be chained.
        """
        self.correct += score.correct
        self.valid += score.valid
        self.n_problems += 1
        return score

    @property
    def accuracy(self) -> float:
        """Micro-averaged accuracy so far (NaN while nothing valid was seen)."""
        return accuracy(self.correct, self.valid)

    def as_dict(self) -> dict[str, float | int]:
        """The ``results.json`` ``metrics`` fields: ``accuracy``, ``correct``, ``valid``.

        Returns:
            A JSON-ready dict (accuracy may be NaN; the writer decides how to encode it).
        """
        return {"accuracy": self.accuracy, "correct": self.correct, "valid": self.valid}
