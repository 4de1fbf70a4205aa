"""Integrity of resume state: every reused line is tied to its run and checked before it is believed.

A resumed run reuses the lines of its append-only logs (``problems.jsonl``,
``predictions.jsonl``, ``episodes.jsonl``). Each line is *sealed* when it is written:

- ``config_hash``: a hash of the resolved config's parts that decide results (the
  presentation knobs, and ``shard`` for ``objm run``, left out);
- ``config_knobs``: each top-level config key's value (scalars) or a short hash of it
  (groups such as ``dataset``), so that a refusal can name the keys that differ;
- ``check``: a hash over the whole line (its problem id, crop keys, labels, assignment,
  counts, and the two fields above).

:func:`read_sealed_records` reads such a file back: a torn line (a killed run) is
dropped; a line of another config refuses the whole file in one line naming both
configs; a line whose ``check`` fails, that lacks the seal (written by an older objm), or
that the caller's ``verify`` rejects (e.g. counts that do not follow from its
assignment) is not reused — it is counted, reported once, dropped from the file, and its
work is done again. Nothing here is cryptographic: it catches copied, damaged and
hand-edited files, not an adversary.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Hashable, Iterable

import numpy as np

from objm.errors import ConfigError, DataError, OutputError
from objm.io.atomic import atomic_write_text

__all__ = ["config_hash", "config_knobs", "seal", "seal_ok", "read_sealed_records", "describe_difference",
           "verify_problem_record", "record_score", "summed_open_world", "PROBLEM_FIELDS"]

log = logging.getLogger("objm.run")

#: Bumped when what is hashed changes (older seals then read as "another config").
_SEAL_VERSION = 1
_SCALARS = (str, int, float, bool, type(None))
#: Fields every problems.jsonl line has (DESIGN.md, "Configuration and CLI").
PROBLEM_FIELDS = ("id", "source", "target", "source_labels", "target_labels", "assignment", "correct", "valid")


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str)


def _digest(text: str, n: int = 16) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:n]


def _kept(config: dict[str, Any], ignore: Iterable[str]) -> dict[str, Any]:
    drop = set(ignore)
    return {k: v for k, v in config.items() if k not in drop and k != "hydra"}


def config_hash(config: dict[str, Any], ignore: Iterable[str] = ()) -> str:
    """A 16-hex-digit hash of the resolved ``config`` without its top-level ``ignore`` keys."""
    return _digest(f"objm-config/{_SEAL_VERSION}:" + _canonical(_kept(config, ignore)))


def config_knobs(config: dict[str, Any], ignore: Iterable[str] = ()) -> dict[str, Any]:
    """Each top-level key's value (short scalars) or an 8-digit hash of it (groups, long values)."""
    out: dict[str, Any] = {}
    for key, value in _kept(config, ignore).items():
        if isinstance(value, _SCALARS) and len(repr(value)) <= 40:
            out[str(key)] = value
        else:
            out[str(key)] = "#" + _digest(_canonical(value), 8)
    return out


def describe_difference(file_knobs: Any, run_knobs: dict[str, Any]) -> str:
    """``seed: 7 (file) vs 0 (this run); matcher: differs`` — the keys whose values differ."""
    if not isinstance(file_knobs, dict):
        return "the file does not say which config wrote it"
    parts = []
    for key in sorted(set(file_knobs) | set(run_knobs)):
        a, b = file_knobs.get(key, "<absent>"), run_knobs.get(key, "<absent>")
        if a == b:
            continue
        if (isinstance(a, str) and a.startswith("#")) or (isinstance(b, str) and b.startswith("#")):
            parts.append(f"{key}: differs")
        else:
            parts.append(f"{key}: {a!r} (file) vs {b!r} (this run)".replace("'", ""))
    if not parts:
        return "same knobs, another config hash (written by another objm version?)"
    return "; ".join(parts[:4]) + (f"; … {len(parts) - 4} more" if len(parts) > 4 else "")


def _check(record: dict[str, Any]) -> str:
    return _digest(f"objm-line/{_SEAL_VERSION}:" + _canonical({k: v for k, v in record.items() if k != "check"}))


def seal(record: dict[str, Any], chash: str, knobs: dict[str, Any]) -> dict[str, Any]:
    """``record`` with ``config_hash``, ``config_knobs`` and its ``check`` added (a new dict)."""
    out = {k: v for k, v in record.items() if k not in ("config_hash", "config_knobs", "check")}
    out["config_hash"] = chash
    out["config_knobs"] = knobs
    # Hash the JSON form, as a reader will see it (tuples become lists and so on).
    out["check"] = _check(json.loads(json.dumps(out)))
    return out


def seal_ok(record: dict[str, Any]) -> bool:
    """Whether ``record``'s ``check`` matches its content."""
    return isinstance(record.get("check"), str) and record["check"] == _check(record)


def read_sealed_records(path: str | os.PathLike, *, key: Callable[[dict[str, Any]], Hashable],
                        chash: str, knobs: dict[str, Any],
                        verify: Callable[[dict[str, Any]], str | None] | None = None,
                        what: str = "record") -> dict[Hashable, dict[str, Any]]:
    """The trusted records of a sealed JSON-lines log, by ``key``.

    Args:
        path: the file (absent = no records).
        key: a record's key (its problem id, crop key, episode index).
        chash: this run's :func:`config_hash`.
        knobs: this run's :func:`config_knobs` (to name differences in a refusal).
        verify: returns why a sealed record of this config cannot be reused, or None.
        what: what a record is, for messages ("problem", "prediction", "episode").

    Returns:
        key → record. Records that failed a check are left out (and the file rewritten
        without them, so they are redone and appended cleanly); a warning says how many.

    Raises:
        ConfigError: a line was written by another config (the file is left untouched).
        OutputError: the file cannot be read or rewritten.
    """
    path = Path(path)
    if not path.exists():
        return {}
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise OutputError(f"cannot read {path}: {exc.strerror or exc}") from exc
    good: dict[Hashable, dict[str, Any]] = {}
    reasons: Counter[str] = Counter()
    torn = 0
    for line in lines:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            torn += 1
            continue
        if not isinstance(record, dict):
            torn += 1
            continue
        if "config_hash" not in record or "check" not in record:
            reasons["no checksum (written by an older objm)"] += 1
            continue
        if record["config_hash"] != chash:
            raise ConfigError(
                f"{path} holds {what}s of another config ({describe_difference(record.get('config_knobs'), knobs)}; "
                f"file config {str(record['config_hash'])[:16]}, this run's {chash}): not reusing it",
                hint=f"move {path.name} away or choose a new hydra.run.dir=DIR")
        if not seal_ok(record):
            reasons["checksum mismatch (edited or damaged)"] += 1
            continue
        try:
            why = verify(record) if verify is not None else None
            k = key(record)
        except (KeyError, TypeError, ValueError) as exc:
            why, k = f"malformed ({type(exc).__name__})", None
        if why is not None:
            reasons[why] += 1
            continue
        good.pop(k, None)  # a repeated key: the last line wins
        good[k] = record
    bad = sum(reasons.values())
    if bad:
        shown = "; ".join(f"{n} {why}" for why, n in reasons.most_common(3))
        log.warning("%d %s line(s) of %s failed verification and are redone (%s)", bad, what, path, shown)
    if bad or torn or len(good) != len(lines):
        try:
            atomic_write_text(path, "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in good.values()))
        except OSError as exc:
            raise OutputError(f"cannot rewrite {path}: {exc.strerror or exc}",
                              hint="free space or fix permissions, then rerun the same command") from exc
    return good


_PIXEL = np.zeros((1, 1, 3), dtype=np.uint8)
_MASK = np.zeros((1, 1), dtype=bool)


def _str_list(value: Any, n: int | None = None, *, nullable: bool = False) -> bool:
    return isinstance(value, list) and (n is None or len(value) == n) \
        and all(isinstance(v, str) or (nullable and v is None) for v in value)


def verify_problem_record(record: dict[str, Any], ids: set[str] | None = None) -> str | None:
    """Why a (sealed) ``problems.jsonl`` line cannot be reused, or None if it can.

    Checks that the id is one of ``ids`` (where known), that the crop keys, labels and
    instances line up, that ``assignment`` fits the problem, and that ``correct``,
    ``valid``, ``target_correct`` and the open-world counts (``partnered``, ``pairs_predicted``,
    ``pairs_correct``, ``left_unmatched``, where the line has them) are what the metrics
    (:func:`objm.method.metrics.score_problem`) give for that assignment, with
    ``0 <= correct <= valid <= targets``.
    """
    try:
        score = _score(record, ids)
    except _Unusable as exc:
        return str(exc)
    correct, valid = record["correct"], record["valid"]
    recorded_open = {k: record[k] for k in _open_fields() if k in record}
    if (score.correct, score.valid) != (correct, valid) \
            or ("target_correct" in record and record["target_correct"] != score.per_target) \
            or ("source_correct" in record and record["source_correct"] != getattr(score, "per_source", None)) \
            or any(score.open_world.record_fields()[k] != v for k, v in recorded_open.items()):
        return "counts do not follow from the assignment"
    return None


def record_score(record: dict[str, Any]) -> Any:
    """The :class:`~objm.method.metrics.ProblemScore` a ``problems.jsonl`` line's assignment gets, re-derived.

    What a run's metrics are summed from: never the counts the line states (which
    :func:`verify_problem_record` has checked against this), so a line written before a count
    existed (no open-world fields) still gives every figure.

    Raises:
        DataError: the line does not describe a problem and an assignment that fits it.
    """
    try:
        return _score(record, None)
    except _Unusable as exc:
        raise DataError(f"problem {record.get('id')!r}: {exc}") from None


def summed_open_world(records: Iterable[dict[str, Any]]) -> Any:
    """The open-world counts (:class:`~objm.method.metrics.OpenWorldCounts`) summed over verified lines.

    A line's stated counts are used where it has them all (:func:`verify_problem_record` has
    re-derived and compared them before the line was reused); a line without them (written
    before they existed) is scored again from its assignment (:func:`record_score`).
    """
    from objm.method.metrics import OpenWorldCounts

    fields = _open_fields()
    total = OpenWorldCounts()
    for record in records:
        if all(k in record for k in fields):
            total = total + OpenWorldCounts(targets=len(record["target"]), **{k: int(record[k]) for k in fields})
        else:
            total = total + record_score(record).open_world
    return total


def _open_fields() -> tuple[str, ...]:
    from objm.method.metrics import OPEN_WORLD_RECORD_FIELDS

    return OPEN_WORLD_RECORD_FIELDS


class _Unusable(Exception):
    """Why a line cannot be scored (internal)."""


def _score(record: dict[str, Any], ids: set[str] | None) -> Any:
    """The line's problem scored from its assignment; raises :class:`_Unusable` naming what does not fit."""
    from objm.method.metrics import score_problem
    from objm.types import MATCH_BY, Crop, MatchingProblem

    if any(f not in record for f in PROBLEM_FIELDS):
        raise _Unusable("missing fields")
    pid = record["id"]
    if not isinstance(pid, str) or (ids is not None and pid not in ids):
        raise _Unusable("problem id not generated by this config")
    src, tgt = record["source"], record["target"]
    if not _str_list(src) or not _str_list(tgt) or len(set(src)) != len(src) or len(set(tgt)) != len(tgt):
        raise _Unusable("bad crop keys")
    ns, nt = len(src), len(tgt)
    s_inst, t_inst = record.get("source_instances", [None] * ns), record.get("target_instances", [None] * nt)
    if not (_str_list(record["source_labels"], ns, nullable=True) and _str_list(record["target_labels"], nt, nullable=True)
            and _str_list(s_inst, ns, nullable=True) and _str_list(t_inst, nt, nullable=True)):
        raise _Unusable("labels do not line up with the crop keys")
    match_by = record.get("match_by", "label")
    assignment, correct, valid = record["assignment"], record["correct"], record["valid"]
    if match_by not in MATCH_BY or not isinstance(assignment, list) or len(assignment) != nt \
            or any(isinstance(a, bool) or not isinstance(a, int) or not -1 <= a < ns for a in assignment):
        raise _Unusable("assignment does not fit the problem")
    by_source = record.get("source_assignment")  # scored per source (assigner.direction=source)
    if by_source is not None and (not isinstance(by_source, list) or len(by_source) != ns or any(
            isinstance(a, bool) or not isinstance(a, int) or not -1 <= a < nt for a in by_source)):
        raise _Unusable("assignment does not fit the problem")
    if any(isinstance(v, bool) or not isinstance(v, int) for v in (correct, valid)) \
            or not 0 <= correct <= valid <= (nt if by_source is None else ns):
        raise _Unusable("counts out of range")
    if any(isinstance(record[k], bool) or not isinstance(record[k], int) or not 0 <= record[k] <= nt
           for k in _open_fields() if k in record):
        raise _Unusable("counts out of range")

    def crops(keys: list[str], labels: list[Any], instances: list[Any]) -> list[Crop]:
        return [Crop(image=_PIXEL, mask=_MASK, label=lab, instance=inst, key=k)
                for k, lab, inst in zip(keys, labels, instances)]

    problem = MatchingProblem(id=pid, source=crops(src, record["source_labels"], s_inst),
                              target=crops(tgt, record["target_labels"], t_inst), labels=[], match_by=match_by)
    extra = {} if by_source is None else {"source_assignment": np.asarray(by_source, dtype=np.int64).reshape(ns)}
    try:
        return score_problem(problem, np.asarray(assignment, dtype=np.int64).reshape(nt), **extra)
    except DataError:
        raise _Unusable("assignment does not fit the problem") from None
