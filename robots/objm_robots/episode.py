"""One rearrangement episode: goal image → segmentation → matching → planning → pick-and-place → score.

:func:`run_episode` is what ``objm rearrange`` runs per episode, in named steps:
:func:`perceive` (both images' masks, ground truth and crops), :func:`match_scenes` (the
shared matching step :func:`objm.method.match.match`, which the benchmark runs too), the
policy's rollout, then :func:`episode_record`. It returns the episode's ``episodes.jsonl``
record and the images its pictures are drawn from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from objm.errors import ObjmError
from objm.method.cropping import crop_from_mask
from objm.method.match import match
from objm.method.metrics import ProblemScore, score_problem
from objm.protocols import MaskCroppingSegmenter, PreparingMatcher
from objm.types import Crop, MatchingProblem
from objm_robots.perception import Located, annotate, label_crops, locate, segment_masks
from objm_robots.policy import PolicyResult, RearrangePolicy
from objm_robots.tasks.open_world import Clearing, mark_bin_moves, plan_clearing
from objm_robots.tasks.open_world_metrics import episode_open_world_ok
from objm_robots.tasks.rearrange import Episode, RearrangeTask
from objm_robots.world import Render

__all__ = ["run_episode", "perceive", "match_scenes", "episode_record", "EpisodeArtefacts", "Perception",
           "SceneMatch", "STAGES", "unlabelled_segments"]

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
        frame_steps, frame_stages: per frame, its physics step and the arm's stage (the video's captions).
        goal_centres, final_centres: ``(n, 3)`` world centres of the objects' goals and of where
            they ended (object order, as the record's ``objects``), for the overview's goal marks.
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
    frame_steps: list[int] = field(default_factory=list)
    frame_stages: list[str] = field(default_factory=list)
    goal_centres: np.ndarray | None = None
    final_centres: np.ndarray | None = None


def unlabelled_segments(target: list[Crop], source: list[Crop]) -> dict[str, list[int]]:
    """The episode record's ``unlabelled_segments``: indices of goal and current crops without a label."""
    return {"goal": [k for k, c in enumerate(target) if c.label is None],
            "current": [k for k, c in enumerate(source) if c.label is None]}


def _crops(segmenter: Any, rgb: np.ndarray, masks: list[np.ndarray], tag: str) -> list[Crop]:
    """Crops of given masks: a :class:`~objm.protocols.MaskCroppingSegmenter`'s own, else plain cut-outs."""
    if isinstance(segmenter, MaskCroppingSegmenter):
        return list(segmenter.crops(rgb, masks))
    return [crop_from_mask(rgb, m, key=f"{tag}/{k}") for k, m in enumerate(masks)]


@dataclass
class Perception:
    """What the robot sees of both images.

    Attributes:
        goal_masks, current_masks: full-image masks per segment.
        goal_truth, current_truth: per segment, the object index under it or -1 (spurious).
        target, source: the goal's and the current image's crops, with ground truth.
        goal_locations: where each goal segment is in the world.
        error: why segmentation failed (then no segments), or None.
    """

    goal_masks: list[np.ndarray]
    current_masks: list[np.ndarray]
    goal_truth: list[int]
    current_truth: list[int]
    target: list[Crop]
    source: list[Crop]
    goal_locations: list[Located]
    error: str | None = None


def perceive(segmenter: Any, task: RearrangeTask, ep: Episode) -> Perception:
    """Segment the goal and the first current image, annotate and crop each segment.

    A segmenter error (:class:`~objm.errors.ObjmError`) leaves both images without segments
    and is recorded as ``segments.error``: the episode fails and says why, the run goes on.
    """
    goal, cur = ep.goal, ep.initial
    cur_seg = task.object_seg(cur.seg)
    error = None
    try:
        g_masks = segment_masks(segmenter, goal.rgb, goal.depth, goal.camera, seg=ep.goal_seg)
        c_masks = segment_masks(segmenter, cur.rgb, cur.depth, cur.camera, seg=cur_seg)
    except ObjmError as exc:
        error, g_masks, c_masks = str(exc), [], []
    g_truth, c_truth = annotate(g_masks, ep.goal_seg), annotate(c_masks, cur_seg)
    # Truth indices cover the achievable objects, then the missing ones and the distractors.
    target = label_crops(_crops(segmenter, goal.rgb, g_masks, "goal"), g_truth, ep.truth_labels,
                         ep.truth_goal_instances, "goal")
    source = label_crops(_crops(segmenter, cur.rgb, c_masks, "current"), c_truth, ep.truth_labels,
                         ep.truth_current_instances, "current")
    return Perception(g_masks, c_masks, g_truth, c_truth, target, source,
                      [locate(goal.depth, m, goal.camera) for m in g_masks], error)


@dataclass(frozen=True)
class SceneMatch:
    """The matching step's outcome for the episode record.

    Attributes:
        assignment: per target, the source index or -1 (all -1 after an error or with no segments).
        source_assignment: per source its target, for an assigner that assigns per source; else None.
        score: the paper's accuracy terms.
        error: the matcher's error (``matching.error``), or None.
    """

    assignment: np.ndarray
    source_assignment: np.ndarray | None
    score: ProblemScore
    error: str | None = None


def match_scenes(matcher: Any, assigner: Any, problem: MatchingProblem, *, matcher_name: str | None = None
                 ) -> SceneMatch:
    """Match the goal's crops to the current ones with :func:`objm.method.match.match`.

    A :class:`~objm.protocols.PreparingMatcher` first prepares ``[*source, *target]``. A matcher
    error (:class:`~objm.errors.ObjmError`, a similarity of the wrong shape included) leaves every
    target unmatched and is recorded; the episode goes on. With no segment on either side there is
    nothing to match.
    """
    if problem.target and problem.source:
        try:
            if isinstance(matcher, PreparingMatcher):
                matcher.prepare([*problem.source, *problem.target])
            m = match(matcher, assigner, problem, matcher_name=matcher_name)
            return SceneMatch(m.assignment, m.source_assignment, m.score)
        except ObjmError as exc:
            error: str | None = str(exc)
    else:
        error = None
    unmatched = np.full(len(problem.target), -1, dtype=np.int64)
    return SceneMatch(unmatched, None, score_problem(problem, unmatched), error)


def run_episode(env: Any, task: RearrangeTask, segmenter: Any, matcher: Any, assigner: Any, *, seed: int,
                index: int, grasp_retries: int = 2, record: bool = False,
                matcher_name: str | None = None) -> tuple[dict[str, Any], EpisodeArtefacts]:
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
        matcher_name: how a matcher error names the matcher (default "the matcher").

    Returns:
        ``(record, artefacts)``: the ``episodes.jsonl`` line and the pictures' material.
    """
    t_start = time.perf_counter()
    ep = task.reset(env, seed, index, record=record)
    assert ep.initial is not None
    with env.timer.time("perception"):
        seen = perceive(segmenter, task, ep)
    with env.timer.time("matching"):
        match_by = "instance" if task.setting == "same_instance" else "label"
        problem = MatchingProblem(id=f"rearrange:{seed}/{index}", source=seen.source, target=seen.target,
                                  labels=task.labels, match_by=match_by)
        matched = match_scenes(matcher, assigner, problem, matcher_name=matcher_name)
    policy = RearrangePolicy(env, segmenter, task.object_seg, grasp_retries=grasp_retries)
    # task.clear_distractors: every current segment left unmatched gets a bin spot, one more goal of the policy's.
    bins = plan_clearing(task.bin, ep.initial.camera, env.table, env.reachable, seen.current_masks, seen.goal_masks,
                         matched.assignment.tolist()) if task.clear_distractors else Clearing()
    result = policy.run(seen.current_masks, [*seen.goal_masks, *bins.masks], [*seen.goal_locations, *bins.located],
                        [*matched.assignment.tolist(), *bins.sources], ep.initial)
    mark_bin_moves(result.events, len(seen.goal_masks))
    for src in bins.no_room:
        result.skipped[src] = "no free spot left in the bin"
    env.home()
    env.settle(0.3)
    final = env.observe()
    out = episode_record(env, task, ep, seen, matched, result, seed=seed, seconds=time.perf_counter() - t_start)
    art = EpisodeArtefacts(goal=ep.goal, initial=ep.initial, final=final, source=seen.source, target=seen.target,
                           assignment=matched.assignment.tolist(), correct=list(matched.score.per_target),
                           frames=list(env.frames), wrist=list(env.wrist_frames),
                           # A backend without them (RobotBackend does not require them) gets plain frames.
                           frame_steps=list(getattr(env, "frame_steps", [])),
                           frame_stages=list(getattr(env, "frame_stages", [])),
                           goal_centres=np.asarray(ep.goal_centres, dtype=float),
                           final_centres=np.array([env.object_pose(b)[0] for b in ep.bodies], dtype=float))
    return out, art


def _objects(task: RearrangeTask, env: Any, ep: Episode, seen: Perception, matched: SceneMatch,
             result: PolicyResult) -> list[dict[str, Any]]:
    """The record's ``objects``: per object its final error, success, attempts and why it failed."""
    errors = task.errors(env)
    assignment = matched.assignment.tolist()
    objects = []
    for j in range(len(ep.labels)):
        sources = [s for s, t in enumerate(seen.current_truth) if t == j]
        s = sources[0] if sources else None
        success = bool(errors[j] <= task.success_m)
        reason = None
        if seen.error is not None:
            reason = f"segmentation failed: {seen.error}"
        elif s is None:
            reason = "not segmented in the current image"
        elif s not in assignment:
            reason = "matched to no goal"
        elif s in result.skipped:
            reason = result.skipped[s]
        objects.append({
            "label": ep.labels[j],
            "goal_instance": ep.goal_instances[j],
            "instance": ep.current_instances[j],
            "error_cm": round(float(errors[j]) * 100, 2),
            "success": success,
            "attempts": int(result.attempts.get(s, 0)) if s is not None else 0,
            "failure": None if success else (reason or _why(result, s, matched.assignment, seen.target,
                                                            ep.labels[j])),
            # Of its pixels alone, the fraction the first image shows (< 0.95: occluded).
            "visible_fraction": round(float(ep.visible_fractions[j]), 4) if ep.visible_fractions else None,
        })
    return objects


def episode_record(env: Any, task: RearrangeTask, ep: Episode, seen: Perception, matched: SceneMatch,
                   result: PolicyResult, *, seed: int, seconds: float) -> dict[str, Any]:
    """The episode's ``episodes.jsonl`` line, measured on the final state of ``env``.

    Args:
        seconds: the episode's wall time so far (``seconds.total``); the stages' come from ``env.timer``.
    """
    objects = _objects(task, env, ep, seen, matched, result)
    score, by_source = matched.score, matched.source_assignment
    g_truth, c_truth = seen.goal_truth, seen.current_truth
    timing = {k: round(env.timer.seconds.get(k, 0.0), 3) for k in STAGES}
    timing["total"] = round(seconds, 3)
    open_world = task.open_world_fields(env, {"assignment": matched.assignment.tolist(), "target_truth": g_truth,
                                              "source_truth": c_truth}, result.events, len(objects))
    return {
        "episode": int(ep.index),
        "goal_index": ep.goal_index,
        "rearrangement": ep.rearrangement,
        "seed": int(seed),
        "setting": task.setting,
        "n_objects": len(ep.labels),
        "labels": ep.labels,
        "goal_instances": ep.goal_instances,
        "current_instances": ep.current_instances,
        "segments": {"goal": len(seen.goal_masks), "current": len(seen.current_masks),
                     "spurious": int(sum(t < 0 for t in g_truth) + sum(t < 0 for t in c_truth)),
                     "error": seen.error},
        # Segments with no object behind them (no ground-truth label): they took part in the
        # matching like any segment (semantic matchers use the known labels), by index per image.
        "unlabelled_segments": unlabelled_segments(seen.target, seen.source),
        "matching": {"correct": score.correct, "valid": score.valid,
                     "accuracy": round(score.correct / score.valid, 4) if score.valid else None,
                     "assignment": matched.assignment.tolist(), "target_truth": g_truth, "source_truth": c_truth,
                     **({"source_assignment": score.source_assignment} if by_source is not None else {}),
                     # The open-world counts of the assignment (partnered, pairs_predicted, pairs_correct, left_unmatched).
                     **score.open_world.record_fields(), "error": matched.error},
        "objects": objects,
        # The scene's planned occluding pair (object indices; null when drawn without one) and
        # the objects measured less than 95 % visible in the first image.
        "occlusion": {"occluder": ep.occluder, "occluded": ep.occluded, "objects": ep.occluded_objects},
        "occluded_objects": len(ep.occluded_objects),
        "objects_in_place": sum(o["success"] for o in objects),
        # Distractors and missing goal objects (scene.distractors, scene.missing): re-derived on resume.
        **open_world,
        # Every achievable object in place, and every distractor where it should be.
        "success": all(o["success"] for o in objects) and episode_open_world_ok(open_world),
        "steps": int(env.steps),
        "moves": len(result.events),
        "buffer_moves": sum(1 for e in result.events if e.get("goal") is None and not e.get("bin")),
        "bin_moves": sum(1 for e in result.events if e.get("bin")),
        "grasp_attempts": int(sum(result.attempts.values())),
        "grasp_failures": int(sum(result.failures.values())),
        "events": result.events,
        "seconds": timing,
    }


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
