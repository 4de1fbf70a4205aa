"""What one goal/current match returns: :class:`MatchResult`, and its JSON record.

Indices always refer to the masks as given: goal object ``i`` is ``goal_masks[i]``, current
object ``j`` is ``current_masks[j]``. ``similarity[i, j]`` is the matcher's score of goal ``i``
against current ``j`` (the paper's ``S``, goal = target rows, current = source columns); a
skipped object's row or column is NaN (``null`` in JSON).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Sequence

import numpy as np

from objm.types import Crop

__all__ = ["Pair", "MatchResult"]


class Pair(NamedTuple):
    """One match: goal object ``goal`` goes where current object ``current`` is, with ``score`` (S)."""

    goal: int
    current: int
    score: float


def _floats(row: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(v) else float(v) for v in row.tolist()]


@dataclass(frozen=True)
class MatchResult:
    """The outcome of :meth:`objm.deploy.api.Matcher.match` (see the module docstring).

    Attributes:
        pairs: the matches, by goal index: ``(goal, current, score)``.
        unmatched_goal: goal objects no current object was matched to (skipped ones included).
        unmatched_current: current objects matched to no goal object (skipped ones included).
        similarity: ``(n_goal, n_current)`` float32 S; NaN rows/columns for skipped objects.
        goal_crops: each goal object's crop (None: skipped).
        current_crops: each current object's crop (None: skipped).
        skipped_goal: goal objects with fewer mask pixels than ``min_area`` (not matched).
        skipped_current: the same for the current image.
        labels: the label vocabulary the matcher was given (empty: label-free).
        areas_goal: mask pixels of each goal object.
        areas_current: mask pixels of each current object.
        seconds: time per stage (``check``, ``crops``, ``match``, ``total``); not part of equality.
    """

    pairs: tuple[Pair, ...]
    unmatched_goal: tuple[int, ...]
    unmatched_current: tuple[int, ...]
    similarity: np.ndarray
    goal_crops: tuple[Crop | None, ...]
    current_crops: tuple[Crop | None, ...]
    skipped_goal: tuple[int, ...] = ()
    skipped_current: tuple[int, ...] = ()
    labels: tuple[str, ...] = ()
    areas_goal: tuple[int, ...] = ()
    areas_current: tuple[int, ...] = ()
    seconds: dict[str, float] = field(default_factory=dict, compare=False)

    def __eq__(self, other: object) -> bool:  # the similarity is an array: compare it as one (NaN = NaN)
        if not isinstance(other, MatchResult):
            return NotImplemented
        return (self.pairs == other.pairs and self.unmatched_goal == other.unmatched_goal
                and self.unmatched_current == other.unmatched_current
                and self.skipped_goal == other.skipped_goal and self.skipped_current == other.skipped_current
                and self.labels == other.labels
                and np.array_equal(self.similarity, other.similarity, equal_nan=True))

    __hash__ = None  # type: ignore[assignment]  # holds arrays

    @property
    def assignment(self) -> dict[int, int]:
        """Goal index → current index of every pair."""
        return {p.goal: p.current for p in self.pairs}

    def to_record(self, goal_names: Sequence[str] | None = None, current_names: Sequence[str] | None = None,
                  similarity: bool = True) -> dict[str, Any]:
        """The JSON record (``matches.json``, the service's answer).

        Args:
            goal_names: a name per goal object (mask file names), added to pairs and objects.
            current_names: the same for the current image.
            similarity: include the matrix.
        """
        def named(side: str, index: int, names: Sequence[str] | None) -> dict[str, Any]:
            return {f"{side}_name": names[index]} if names is not None else {}

        pairs = [{"goal": p.goal, "current": p.current, "score": float(p.score),
                  **named("goal", p.goal, goal_names), **named("current", p.current, current_names)}
                 for p in self.pairs]
        record: dict[str, Any] = {
            "pairs": pairs,
            "unmatched_goal": list(self.unmatched_goal),
            "unmatched_current": list(self.unmatched_current),
            "skipped_goal": list(self.skipped_goal),
            "skipped_current": list(self.skipped_current),
            "labels": list(self.labels),
            "objects": {"goal": _objects(self.goal_crops, self.areas_goal, goal_names),
                        "current": _objects(self.current_crops, self.areas_current, current_names)},
        }
        if similarity:
            record["similarity"] = [_floats(row) for row in np.asarray(self.similarity, dtype=np.float64)]
        if self.seconds:
            record["seconds"] = {k: round(float(v), 6) for k, v in self.seconds.items()}
        return record


def _objects(crops: Sequence[Crop | None], areas: Sequence[int], names: Sequence[str] | None) -> list[dict[str, Any]]:
    out = []
    for i, crop in enumerate(crops):
        entry: dict[str, Any] = {"index": i}
        if names is not None:
            entry["name"] = names[i]
        entry.update(area=int(areas[i]) if i < len(areas) else None,
                     box=list(crop.box) if crop is not None and crop.box is not None else None,
                     skipped=crop is None)
        out.append(entry)
    return out
