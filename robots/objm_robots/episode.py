"""One rearrangement episode: goal image → segmentation → matching → planning → pick-and-place → score.

:func:`run_episode` is what ``objm rearrange`` runs per episode; it returns the
episode's ``episodes.jsonl`` record and the images its pictures are drawn from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from objm.method.assignment import assign_problem
from objm.method.cropping import crop_from_mask
from objm.errors import ObjmError
from objm.method.metrics import score_problem
from objm.types import Crop, MatchingProblem
from objm_robots.perception import annotate, label_crops, locate, segment_masks
from objm_robots.policy import RearrangePolicy
from objm_robots.tasks.rearrange import RearrangeTask
from objm_robots.world import Render

__all__ = ["run_episode", "EpisodeArtefacts", "STAGES", "unlabelled_segments"]

#: The stages whose seconds every record splits.
STAGES = ("physics", "rendering", "perception", "matching", "planning")


@dataclass
class EpisodeArtefacts:
    """The images and crops of an episode (for its pictures).

    Attributes:
        goal: the goal image; ``initial``: the first current image; ``final``: the last one.
        source: current crops; ``target``: goal crops (with ground truth).
        assignment: per target, the source index or -1.
        correct: per target, True / False / None (not valid), as scored.
        frames: rollout video frames (``record=true``); ``wrist``: wrist camera frames.
    """

    goal: Render
    initial: Render
    final: Render
    source: list[Crop]
    target: list[Crop]
    assignment: list[int]
    correct: list[bool | None]
    frames: list[np.ndarray] = field(default_factory=list)
    wrist: list[np.ndarray] = field(default_factory=list)


def unlabelled_segments(target: list[Crop], source: list[Crop]) -> dict[str, list[int]]:
    """The episode record's ``unlabelled_segments``: indices of goal and current crops without a label."""
    return {"goal": [k for k, c in enumerate(target) if c.label is None],
            "current": [k for k, c in enumerate(source) if c.label is None]}


def _crops(segmenter: Any, rgb: np.ndarray, masks: list[np.ndarray], tag: str) -> list[Crop]:
    cut = getattr(segmenter, "crops", None)
    if callable(cut):
        return list(cut(rgb, masks))
    return [crop_from_mask(rgb, m, key=f"{tag}/{k}") for k, m in enumerate(masks)]


def run_episode(env: Any, task: RearrangeTask, segmenter: Any, matcher: Any, assigner: Any, *, seed: int,
                index: int, grasp_retries: int = 2, record: bool = False) -> tuple[dict[str, Any], EpisodeArtefacts]:
    """Run episode ``index`` of a run with ``seed``.

    Args:
        env: the robot backend (:class:`~objm_robots.panda.env.PandaEnv`).
        task: the rearrangement task (scene settings, success distance).
        segmenter: an ``objm.segmenters`` plugin.
        matcher: an ``objm.matchers`` plugin.
        assigner: an ``objm.assigners`` plugin.
        seed: the run's seed; (seed, index) decides the episode.
        index: the episode index.
        grasp_retries: retries of a failed grasp before an object is skipped.
        record: keep rollout video frames.

    Returns:
        ``(record, artefacts)``: the ``episodes.jsonl`` line and the pictures' material.
    """
    t_start = time.perf_counter()
    ep = task.reset(env, seed, index, record=record)
    assert ep.initial is not None
    timer = env.timer
    n = len(ep.labels)
    seg_error = None
    with timer.time("perception"):
        goal, cur = ep.goal, ep.initial
        try:
            g_masks = segment_masks(segmenter, goal.rgb, goal.depth, goal.camera, seg=ep.goal_seg)
            c_masks = segment_masks(segmenter, cur.rgb, cur.depth, cur.camera, seg=task.object_seg(cur.seg))
        except ObjmError as exc:  # the episode fails and says why; the run goes on
            seg_error, g_masks, c_masks = str(exc), [], []
        g_truth = annotate(g_masks, ep.goal_seg)
        c_truth = annotate(c_masks, task.object_seg(cur.seg))
        target = label_crops(_crops(segmenter, goal.rgb, g_masks, "goal"), g_truth, ep.labels, ep.goal_instances,
                             "goal")
        source = label_crops(_crops(segmenter, cur.rgb, c_masks, "current"), c_truth, ep.labels,
                             ep.current_instances, "current")
        g_loc = [locate(goal.depth, m, goal.camera) for m in g_masks]

    match_error = None
    assignment = np.full(len(target), -1, dtype=np.int64)
    by_source = None
    with timer.time("matching"):
        if target and source:
            try:
                prepare = getattr(matcher, "prepare", None)
                if callable(prepare):
                    prepare([*source, *target])
                sim = np.asarray(matcher.similarity(source, target, task.labels))
                if sim.shape != (len(target), len(source)):
                    raise ObjmError(f"the matcher returned a similarity of shape {sim.shape}; "
                                    f"expected {(len(target), len(source))} (targets × sources)")
                # A matcher whose rule is the assignment (CLIP-Discrete) assigns; else the assigner.
                assignment, by_source = assign_problem(matcher, assigner, sim)
                assignment = np.asarray(assignment, dtype=np.int64)
            except ObjmError as exc:
                match_error = str(exc)
                assignment, by_source = np.full(len(target), -1, dtype=np.int64), None
    problem = MatchingProblem(id=f"rearrange:{seed}/{index}", source=source, target=target, labels=task.labels,
                              match_by="instance" if task.setting == "same_instance" else "label")
    score = score_problem(problem, assignment, source_assignment=by_source)

    policy = RearrangePolicy(env, segmenter, task.object_seg, grasp_retries=grasp_retries)
    result = policy.run(c_masks, g_masks, g_loc, assignment.tolist(), cur)
    env.home()
    env.settle(0.3)
    final = env.observe()

    errors = task.errors(env)
    success = errors <= task.success_m
    objects = []
    for j in range(n):
        sources = [s for s, t in enumerate(c_truth) if t == j]
        s = sources[0] if sources else None
        reason = None
        if seg_error is not None:
            reason = f"segmentation failed: {seg_error}"
        elif s is None:
            reason = "not segmented in the current image"
        elif s not in assignment.tolist():
            reason = "matched to no goal"
        elif s in result.skipped:
            reason = result.skipped[s]
        objects.append({
            "label": ep.labels[j],
            "goal_instance": ep.goal_instances[j],
            "instance": ep.current_instances[j],
            "error_cm": round(float(errors[j]) * 100, 2),
            "success": bool(success[j]),
            "attempts": int(result.attempts.get(s, 0)) if s is not None else 0,
            "failure": None if success[j] else (reason or _why(result, s, assignment, target, ep.labels[j])),
            # Of its pixels alone, the fraction the first image shows (< 0.95: occluded).
            "visible_fraction": round(float(ep.visible_fractions[j]), 4) if ep.visible_fractions else None,
        })
    attempts = sum(result.attempts.values())
    failures = sum(result.failures.values())
    seconds = {k: round(timer.seconds.get(k, 0.0), 3) for k in STAGES}
    seconds["total"] = round(time.perf_counter() - t_start, 3)
    record = {
        "episode": int(index),
        "goal_index": ep.goal_index,
        "rearrangement": ep.rearrangement,
        "seed": int(seed),
        "setting": task.setting,
        "n_objects": n,
        "labels": ep.labels,
        "goal_instances": ep.goal_instances,
        "current_instances": ep.current_instances,
        "segments": {"goal": len(g_masks), "current": len(c_masks),
                     "spurious": int(sum(t < 0 for t in g_truth) + sum(t < 0 for t in c_truth)),
                     "error": seg_error},
        # Segments with no object behind them (no ground-truth label): they took part in the
        # matching like any segment (semantic matchers use the known labels), by index per image.
        "unlabelled_segments": unlabelled_segments(target, source),
        "matching": {"correct": score.correct, "valid": score.valid,
                     "accuracy": round(score.correct / score.valid, 4) if score.valid else None,
                     "assignment": assignment.tolist(), "target_truth": g_truth, "source_truth": c_truth,
                     **({"source_assignment": score.source_assignment} if by_source is not None else {}),
                     "error": match_error},
        "objects": objects,
        # The scene's planned occluding pair (object indices; null when drawn without one) and
        # the objects measured less than 95 % visible in the first image.
        "occlusion": {"occluder": ep.occluder, "occluded": ep.occluded, "objects": ep.occluded_objects},
        "occluded_objects": len(ep.occluded_objects),
        "objects_in_place": int(success.sum()),
        "success": bool(success.all()),
        "steps": int(env.steps),
        "moves": len(result.events),
        "buffer_moves": sum(1 for e in result.events if e.get("goal") is None),
        "grasp_attempts": int(attempts),
        "grasp_failures": int(failures),
        "events": result.events,
        "seconds": seconds,
    }
    art = EpisodeArtefacts(goal=goal, initial=cur, final=final, source=source, target=target,
                           assignment=assignment.tolist(), correct=list(score.per_target),
                           frames=list(env.frames), wrist=list(env.wrist_frames))
    return record, art


def _why(result: Any, s: int | None, assignment: np.ndarray, target: list[Crop], label: str) -> str:
    """A one-phrase reason for an object that ended out of place."""
    if s is None:
        return "not segmented"
    goals = [k for k, a in enumerate(assignment.tolist()) if a == s]
    if goals and target[goals[0]].label != label:
        return f"matched to the goal of a {target[goals[0]].label or 'spurious segment'}"
    if result.failures.get(s):
        return f"{result.failures[s]} failed attempt(s)"
    return "placed off its goal (moved by another move, or slipped)"
