"""Counting an open-world episode: distractors left in place, moved wrongly or cleared; missing goals reported.

Pure functions on ``episodes.jsonl`` records (no simulator). Every count is re-derived from
what a record states about each object and from its matching (``assignment``,
``target_truth``, ``source_truth``, in the truth space of :mod:`objm_robots.tasks.open_world`)
and its moves (``events``): :func:`open_world_fields` writes a record's part with them,
:func:`verify_open_world` re-derives and compares it before a record is reused, and
:func:`summarise_open_world` sums what it re-derives, never the counts a line states.

Per distractor (a current object of a class the goal does not hold), its ``outcome``:

- ``cleared``: with ``task.clear_distractors=true``, its centre ended inside the bin;
- ``moved_to_goal``: else, the robot picked it to carry it onto a goal (the matcher matched
  it to a goal segment) — a distractor moved wrongly;
- ``left_in_place``: else, it ended within the success distance of where it stood;
- ``moved_aside``: else (put in a buffer spot to clear a goal, or knocked by another move).

Its ``success``: ``cleared`` when clearing, otherwise anything but ``moved_to_goal``.

Per missing goal object (absent from the current scene): ``reported`` when it has a goal
segment and the assignment leaves every one of its goal segments unmatched (the robot
reports it missing and attempts nothing for it). An achievable object whose goal segments
are all left unmatched is a goal *wrongly* reported missing.

The matching's open-world counts (:class:`objm.method.metrics.OpenWorldCounts`: partnered
targets, predicted and correct pairs, targets correctly left unmatched) come from the truth
indices too: a goal segment is partnered when a current segment has its truth index.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from objm.method.metrics import OpenWorldCounts, open_world_metrics

__all__ = ["OUTCOMES", "distractor_outcome", "missing_outcome", "matching_counts", "episode_counts",
           "open_world_fields", "verify_open_world", "summarise_open_world", "episode_open_world_ok",
           "open_world_failures", "open_world_note"]

#: A distractor's possible outcomes (module docstring).
OUTCOMES = ("left_in_place", "moved_to_goal", "moved_aside", "cleared")


def _segments(truth: Sequence[int], index: int) -> list[int]:
    return [k for k, t in enumerate(truth) if t == index]


def distractor_outcome(entry: dict[str, Any], matching: dict[str, Any], events: Sequence[dict[str, Any]], *,
                       tolerance_cm: float, clear: bool) -> dict[str, Any]:
    """A distractor's derived fields from its measured ones (``index``, ``displacement_cm``, ``in_bin``).

    Returns:
        ``segments`` (its current segments), ``matched_to`` (the goal segment assigned one of them,
        or None), ``moved_to_goal``, ``outcome`` and ``success``.
    """
    segs = _segments(matching["source_truth"], int(entry["index"]))
    matched = [k for k, a in enumerate(matching["assignment"]) if a in segs]
    moved = any(e.get("object") in segs and isinstance(e.get("goal"), int) and not isinstance(e.get("goal"), bool)
                and e.get("held") for e in events)
    if clear and entry.get("in_bin"):
        outcome = "cleared"
    elif moved:
        outcome = "moved_to_goal"
    elif float(entry["displacement_cm"]) <= tolerance_cm:
        outcome = "left_in_place"
    else:
        outcome = "moved_aside"
    return {"segments": segs, "matched_to": matched[0] if matched else None, "moved_to_goal": moved,
            "outcome": outcome, "success": outcome == "cleared" if clear else outcome != "moved_to_goal"}


def missing_outcome(entry: dict[str, Any], matching: dict[str, Any]) -> dict[str, Any]:
    """A missing goal object's derived fields from its ``index``.

    Returns:
        ``goal_segments``, ``matched_to`` (the current segment assigned to one of them, or None)
        and ``reported``.
    """
    assignment = matching["assignment"]
    segs = _segments(matching["target_truth"], int(entry["index"]))
    chosen = [assignment[k] for k in segs if assignment[k] != -1]
    return {"goal_segments": segs, "matched_to": chosen[0] if chosen else None,
            "reported": bool(segs) and not chosen}


def matching_counts(matching: dict[str, Any]) -> OpenWorldCounts:
    """The matching's open-world counts from its assignment and truth indices (module docstring)."""
    assignment, t_truth, s_truth = matching["assignment"], matching["target_truth"], matching["source_truth"]
    present = {t for t in s_truth if t >= 0}
    partnered = [t >= 0 and t in present for t in t_truth]
    return OpenWorldCounts(
        targets=len(t_truth), partnered=sum(partnered),
        pairs_predicted=sum(1 for a in assignment if a != -1),
        pairs_correct=sum(1 for a, t, p in zip(assignment, t_truth, partnered) if p and a != -1 and s_truth[a] == t),
        left_unmatched=sum(1 for a, p in zip(assignment, partnered) if not p and a == -1))


def episode_counts(distractors: Sequence[dict[str, Any]], missing: Sequence[dict[str, Any]],
                   matching: dict[str, Any], n_achievable: int, *, clear: bool) -> dict[str, Any]:
    """An episode's open-world counts from its (derived) distractor and missing entries."""
    assignment, t_truth = matching["assignment"], matching["target_truth"]
    wrongly = 0
    for j in range(n_achievable):
        segs = _segments(t_truth, j)
        wrongly += bool(segs) and all(assignment[k] == -1 for k in segs)
    counts = {"achievable": int(n_achievable), "distractors": len(distractors),
              **{o: sum(1 for d in distractors if d["outcome"] == o) for o in OUTCOMES},
              "missing": len(missing), "missing_reported": sum(1 for m in missing if m["reported"]),
              "goals_wrongly_reported_missing": int(wrongly)}
    if not clear:
        counts["cleared"] = None
    return counts


def open_world_fields(distractors: Sequence[dict[str, Any]], missing: Sequence[dict[str, Any]],
                      matching: dict[str, Any], events: Sequence[dict[str, Any]], n_achievable: int, *,
                      tolerance_cm: float, clear: bool, bin_: dict[str, Any] | None = None) -> dict[str, Any]:
    """A record's open-world part: ``distractors`` and ``missing`` (measured and derived fields) and counts.

    Args:
        distractors: per distractor ``label``, ``instance``, ``index``, ``displacement_cm``, ``in_bin``
            (None when not clearing) and ``visible_fraction``.
        missing: per missing goal object ``label``, ``goal_instance``, ``index``.
        matching: the record's ``matching`` (``assignment``, ``target_truth``, ``source_truth``).
        events: the record's moves.
        n_achievable: the achievable objects (the record's ``objects``).
        tolerance_cm: the success distance; ``clear``: ``task.clear_distractors``; ``bin_``: the bin.

    Returns:
        ``{"distractors": [...], "missing": [...], "open_world": {...}}``.
    """
    d = [{**e, **distractor_outcome(e, matching, events, tolerance_cm=tolerance_cm, clear=clear)}
         for e in distractors]
    m = [{**e, **missing_outcome(e, matching)} for e in missing]
    counts = episode_counts(d, m, matching, n_achievable, clear=clear)
    return {"distractors": d, "missing": m,
            "open_world": {**counts, "clear_distractors": bool(clear), "tolerance_cm": float(tolerance_cm),
                           "bin": bin_ if clear else None}}


def episode_open_world_ok(record: dict[str, Any]) -> bool:
    """Whether every distractor of the record succeeded (True without any)."""
    return all(bool(d.get("success")) for d in record.get("distractors") or [])


def _derived(record: dict[str, Any]) -> dict[str, Any]:
    """The record's open-world part re-derived from its measured fields, matching and moves."""
    ow = record["open_world"]
    measured_d = [{k: e[k] for k in ("label", "instance", "index", "displacement_cm", "in_bin", "visible_fraction")}
                  for e in record["distractors"]]
    measured_m = [{k: e[k] for k in ("label", "goal_instance", "index")} for e in record["missing"]]
    return open_world_fields(measured_d, measured_m, record["matching"], record.get("events") or [],
                             len(record["objects"]), tolerance_cm=float(ow["tolerance_cm"]),
                             clear=bool(ow["clear_distractors"]), bin_=ow.get("bin"))


def verify_open_world(record: dict[str, Any]) -> str | None:
    """Why a record's open-world part cannot be reused (its fields or counts do not re-derive), or None.

    A record without one (written before open-world scenes, or by a backend without them) has none to check.
    """
    matching = record.get("matching") or {}
    if "open_world" not in record:
        return "open-world fields without their counts" if ("distractors" in record or "missing" in record) else None
    try:
        again = _derived(record)
        counts = matching_counts(matching)
    except (KeyError, TypeError, ValueError, IndexError):
        return "malformed open-world fields"
    if again["distractors"] != record["distractors"] or again["missing"] != record["missing"]:
        return "distractor or missing-object outcomes do not re-derive"
    if again["open_world"] != record["open_world"]:
        return "open-world counts do not add up"
    if any(k in matching and matching[k] != v for k, v in counts.record_fields().items()):
        return "matching open-world counts do not add up"
    if bool(record.get("success")) != (all(bool(o.get("success")) for o in record["objects"])
                                       and episode_open_world_ok(record)):
        return "episode success does not add up"
    return None


def summarise_open_world(records: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """The open-world part of ``results.json``'s ``metrics``, re-derived from every record.

    Returns:
        ``distractors``, ``distractors_left_in_place``, ``distractors_moved_wrongly`` (picked to go onto a
        goal), ``distractors_moved_aside``, ``distractors_cleared`` (None unless clearing),
        ``distractor_success`` (fraction, None without distractors), ``missing``, ``missing_reported``,
        ``missing_report_rate``, ``goals_wrongly_reported_missing``, and the matching's open-world
        figures (:func:`objm.method.metrics.open_world_metrics`: ``targets`` … ``f1``, ``open_accuracy``).
    """
    total: dict[str, int] = {k: 0 for k in ("distractors", *OUTCOMES, "missing", "missing_reported",
                                            "goals_wrongly_reported_missing", "distractor_successes")}
    matched = OpenWorldCounts()
    clearing = False
    for r in records:
        matched = matched + matching_counts(r["matching"])
        if "open_world" not in r:
            continue
        again = _derived(r)
        clearing = clearing or bool(r["open_world"]["clear_distractors"])
        for k in ("distractors", *OUTCOMES, "missing", "missing_reported", "goals_wrongly_reported_missing"):
            total[k] += int(again["open_world"][k] or 0)
        total["distractor_successes"] += sum(bool(d["success"]) for d in again["distractors"])
    n_d, n_m = total["distractors"], total["missing"]
    return {
        "distractors": n_d,
        "distractors_left_in_place": total["left_in_place"],
        "distractors_moved_wrongly": total["moved_to_goal"],
        "distractors_moved_aside": total["moved_aside"],
        "distractors_cleared": total["cleared"] if clearing else None,
        "distractor_success": total["distractor_successes"] / n_d if n_d else None,
        "missing": n_m,
        "missing_reported": total["missing_reported"],
        "missing_report_rate": total["missing_reported"] / n_m if n_m else None,
        "goals_wrongly_reported_missing": total["goals_wrongly_reported_missing"],
        **open_world_metrics(matched),
    }


def open_world_failures(records: Iterable[dict[str, Any]]) -> list[str]:
    """One reason per distractor that failed and per missing goal object the matcher gave a current object."""
    out = []
    for r in records:
        for d in r.get("distractors") or []:
            if not d["success"]:
                out.append("distractor moved onto a goal (matched to it)" if d["outcome"] == "moved_to_goal"
                           else "distractor not cleared to the bin")
        out.extend("missing goal object not reported (matched to a current object)"
                   for m in r.get("missing") or [] if m["matched_to"] is not None)
    return out


def open_world_note(record: dict[str, Any]) -> str:
    """``", distractors: 1 left in place, 1 cleared; missing: 1/1 reported"`` for an overview's title ("" without)."""
    ow = record.get("open_world") or {}
    parts = []
    if ow.get("distractors"):
        said = [f"{ow[k]} {k.replace('_', ' ')}" for k in OUTCOMES if ow.get(k)]
        parts.append(f"distractors: {', '.join(said)}")
    if ow.get("missing"):
        parts.append(f"missing: {ow['missing_reported']}/{ow['missing']} reported")
    return f", {'; '.join(parts)}" if parts else ""
