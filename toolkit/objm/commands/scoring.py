"""Scoring a benchmark's problems chunk by chunk: the inner loop of ``objm run``.

For each chunk of problems the dataset yields, :class:`ChunkScorer` logs the problems
that could not be built, lets a :class:`~objm.protocols.PreparingMatcher` embed the
chunk's unique crops at once, asks a :class:`~objm.protocols.BatchingMatcher` for every
similarity of the chunk in one call, then matches and scores each problem
(:func:`objm.method.match.match`) and appends its ``problems.jsonl`` line.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from objm.method.match import Match, match
from objm.method.metrics import OpenWorldCounts, open_world_counts
from objm.protocols import BatchingMatcher, PreparingMatcher
from objm.runs.timer import StageTimer
from objm.types import Crop, MatchingProblem, ProblemFailure

__all__ = ["ChunkScorer", "problem_record", "chunks", "unique_crops"]

log = logging.getLogger("objm.run")


def problem_record(problem: MatchingProblem, assignment: np.ndarray, correct: int, valid: int,
                   per_target: list[bool | None], source_assignment: list[int] | None = None,
                   per_source: list[bool | None] | None = None,
                   open_world: OpenWorldCounts | None = None) -> dict[str, Any]:
    """One ``problems.jsonl`` line (with ``source_assignment``/``source_correct`` when scored per source).

    It carries the open-world counts of the per-target assignment (``partnered``,
    ``pairs_predicted``, ``pairs_correct``, ``left_unmatched``: :mod:`objm.method.metrics`),
    computed from ``per_target`` and ``assignment`` when ``open_world`` is not given.
    """
    counts = open_world if open_world is not None else open_world_counts(per_target, assignment)
    return {
        "id": problem.id,
        "source": [c.key for c in problem.source],
        "target": [c.key for c in problem.target],
        "source_labels": [c.label for c in problem.source],
        "target_labels": [c.label for c in problem.target],
        "source_instances": [c.instance for c in problem.source],
        "target_instances": [c.instance for c in problem.target],
        "match_by": problem.match_by,
        "assignment": [int(a) for a in assignment],
        "target_correct": per_target,
        "correct": int(correct),
        "valid": int(valid),
        **counts.record_fields(),
        **({"source_assignment": source_assignment, "source_correct": per_source}
           if source_assignment is not None else {}),
        **({"meta": problem.meta} if problem.meta else {}),
    }


def chunks(items: Iterator[Any], size: int, max_seconds: float = 1.0) -> Iterator[list[Any]]:
    """Consecutive lists of up to ``size`` items, cut early after ``max_seconds``.

    The time bound keeps progress (and resumable output) flowing when problems are
    slow to build, e.g. rendered scenes.
    """
    chunk: list[Any] = []
    started = time.monotonic()
    for item in items:
        chunk.append(item)
        if len(chunk) >= size or time.monotonic() - started >= max_seconds:
            yield chunk
            chunk = []
            started = time.monotonic()
    if chunk:
        yield chunk


def unique_crops(problems: list[MatchingProblem]) -> list[Crop]:
    """Every distinct crop (by key) of the problems, in first-seen order."""
    seen: dict[str, Crop] = {}
    for problem in problems:
        for crop in (*problem.source, *problem.target):
            seen.setdefault(crop.key, crop)
    return list(seen.values())


@dataclass
class ChunkScorer:
    """Matches and scores problems, timing each stage, and keeps every record by problem id.

    Attributes:
        matcher, assigner: the plugins.
        matcher_name: how errors name the matcher.
        plots: the run's :class:`~objm.reports.plots.RunPlots` (offered every scored problem).
        timer: stage timer (``prepare``, ``similarity``, ``assignment``, ``scoring`` laps).
        records: problem id → ``problems.jsonl`` record, the earlier runs' ones included.
        advance: called with 1 for each problem done (a progress bar).
        new: problems scored by this run.
        failures: problems that could not be built.
    """

    matcher: Any
    assigner: Any
    matcher_name: str
    plots: Any
    timer: StageTimer
    records: dict[str, dict[str, Any]]
    advance: Callable[[int], None] = lambda n: None
    new: int = 0
    failures: int = 0

    def prepare(self, problems: list[MatchingProblem]) -> None:
        """Batched work over the problems' unique crops (e.g. embedding with a cache), so that the
        per-problem similarity only looks features up."""
        if isinstance(self.matcher, PreparingMatcher) and problems:
            self.matcher.prepare(unique_crops(problems))
            self.timer.lap("prepare")

    def similarities(self, problems: list[MatchingProblem]) -> list[np.ndarray] | None:
        """Every problem's S in one call where the matcher batches (stacked matrix products), else None."""
        if not isinstance(self.matcher, BatchingMatcher) or not problems:
            return None
        batch = [np.asarray(s) for s in self.matcher.similarity_many(problems)]
        self.timer.lap("similarity")
        return batch

    def match(self, problem: MatchingProblem, similarity: np.ndarray | None = None) -> Match:
        """S (unless given), the assignment and the score of one problem."""
        if similarity is None:
            similarity = np.asarray(self.matcher.similarity(problem.source, problem.target, problem.labels))
            self.timer.lap("similarity")
        result = match(self.matcher, self.assigner, problem, similarity, matcher_name=self.matcher_name)
        self.timer.lap("assignment")
        return result

    def score_chunk(self, chunk: list[MatchingProblem | ProblemFailure], plog: Any, flog: Any) -> None:
        """Log the chunk's failures, score its problems not yet scored, append their records to ``plog``."""
        todo: list[MatchingProblem] = []
        for problem in chunk:
            if isinstance(problem, ProblemFailure):
                self.failures += 1
                flog.add({"id": problem.id, "reason": problem.reason, "path": problem.path})
                log.warning("problem %s skipped: %s", problem.id, problem.reason)
                self.advance(1)
            elif problem.id not in self.records:
                todo.append(problem)
        self.prepare(todo)
        batch = self.similarities(todo)
        for k, problem in enumerate(todo):
            m = self.match(problem, batch[k] if batch is not None else None)
            score = m.score
            self.plots.offer(problem, m.similarity, m.assignment, score.per_target)
            record = problem_record(problem, m.assignment, score.correct, score.valid, score.per_target,
                                    score.source_assignment, score.per_source, score.open_world)
            plog.add(record)
            self.records[problem.id] = record
            self.new += 1
            self.advance(1)
            self.timer.lap("scoring")
