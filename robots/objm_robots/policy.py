"""The closed-loop rearrangement policy: plan, pick, place, look again, plan anew.

Given the current objects (regions from the overhead image), the goal regions and the
matcher's assignment, the policy asks the planner for the move sequence, runs its first
move (an antipodal grasp from the latest depth image, carried to the goal or a buffer),
sends the arm home, takes a new image, re-segments it, follows every object to its new
region and plans again. A grasp that misses, or an object that does not land where it
should, is retried up to ``grasp_retries`` times; then the object is skipped. An object
whose grasp would put the hand on a close neighbour (an occluded object standing just
behind a taller one) waits until the planner's other moves have been made.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from objm.errors import ObjmError
from objm_robots.perception import Located, associate, locate, segment_masks
from objm_robots.planning import Region, plan_moves
from objm_robots.world import Camera, Render

__all__ = ["RearrangePolicy", "PolicyResult", "table_pixel_to_xy", "workspace_mask"]

# A place is verified when the object's centre is seen this close to where it was put.
_VERIFY_M = 0.02
# A lost object is looked for this far from where it should be.
_REFIND_M = 0.3
# Principal axes of rounder shapes than this mean little: they are not turned on placing.
_MIN_ELONGATION = 1.3


@dataclass
class PolicyResult:
    """What the policy did.

    Attributes:
        events: one dict per executed move (object, goal or buffer, grasp, outcome, ``steps``: its first and
            last physics step).
        skipped: source index → why it was not put on its goal.
        attempts: source index → grasp attempts.
        failures: source index → failed attempts (missed grasps, misplaced objects).
        done: source indices put on (or found on) their goals.
        knocked: source index → times it was found knocked off its goal by a later move.
        last: the last overhead observation (arm at home).
    """

    events: list[dict[str, Any]] = field(default_factory=list)
    skipped: dict[int, str] = field(default_factory=dict)
    attempts: dict[int, int] = field(default_factory=dict)
    failures: dict[int, int] = field(default_factory=dict)
    done: set[int] = field(default_factory=set)
    knocked: dict[int, int] = field(default_factory=dict)
    last: Render | None = None


def table_pixel_to_xy(camera: Camera, top_z: float) -> Callable[[float, float], tuple[float, float]]:
    """Pixel → the world (x, y) where its ray meets the table plane ``z = top_z``."""
    c2w = camera.camera_to_world
    k_inv = np.linalg.inv(camera.K)

    def to_xy(u: float, v: float) -> tuple[float, float]:
        ray = c2w[:3, :3] @ (k_inv @ np.array([u, v, 1.0]))
        t = (top_z - c2w[2, 3]) / ray[2]
        p = c2w[:3, 3] + t * ray
        return float(p[0]), float(p[1])

    return to_xy


def workspace_mask(camera: Camera, table: Any, reachable: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """Pixels of the table top, inside its placement disc, that the arm can reach.

    Args:
        camera: the overhead camera.
        table: the table (top height, placement radius).
        reachable: vectorised ``(x, y) arrays -> bool array`` reach test.

    Returns:
        H×W bool.
    """
    c2w = camera.camera_to_world
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    rays = np.stack([u, v, np.ones_like(u)], axis=-1).astype(np.float64) @ np.linalg.inv(camera.K).T @ c2w[:3, :3].T
    t = (table.top_z - c2w[2, 3]) / rays[..., 2]
    pts = c2w[:3, 3] + t[..., None] * rays
    x, y = pts[..., 0], pts[..., 1]
    return (np.hypot(x, y) <= table.placement_radius) & reachable(x, y)


class RearrangePolicy:
    """Runs the planner's moves on the environment, closed loop.

    Args:
        env: the robot backend (:class:`objm.protocols.RobotBackend`), reset with the episode's scene.
        segmenter: the segmenter (re-run after every move, to follow the objects).
        object_seg: seg buffer (body ids) → object indices, for ``sim_ground_truth``.
        grasp_retries: retries of a failed grasp or place before the object is skipped.
        max_moves: moves at most (default 3 per object, plus 2).
    """

    def __init__(self, env: Any, segmenter: Any, object_seg: Callable[[np.ndarray], np.ndarray],
                 grasp_retries: int = 2, max_moves: int | None = None) -> None:
        self.env, self.segmenter, self.object_seg = env, segmenter, object_seg
        self.retries = int(grasp_retries)
        self.max_moves = max_moves
        table = env.table
        self.top_z = table.top_z
        self.to_xy = table_pixel_to_xy(env.camera, self.top_z)
        with env.timer.time("planning"):
            self.free = workspace_mask(env.camera, table, env.reachable)

    def reachable(self, xy: tuple[float, float]) -> bool:
        """Whether the arm reaches straight down to (x, y) (the environment's reach annulus)."""
        return bool(self.env.reachable(np.array(xy[0]), np.array(xy[1])))

    def run(self, objects: Sequence[np.ndarray], goals: Sequence[np.ndarray], goal_located: Sequence[Located],
            assignment: Sequence[int], observation: Render) -> PolicyResult:
        """Put each assigned object on its goal.

        Args:
            objects: current object masks (source order).
            goals: goal masks (target order).
            goal_located: world positions and axes of the goals.
            assignment: per goal, the source index assigned to it, or -1.
            observation: the overhead image the object masks come from.

        Returns:
            The :class:`PolicyResult`.
        """
        env, res = self.env, PolicyResult(last=observation)
        masks = [np.asarray(m, bool) for m in objects]
        located = [locate(observation.depth, m, observation.camera) for m in masks]
        goal_regions = [Region(g, gl.xy) for g, gl in zip(goals, goal_located)]
        target_of = {int(s): k for k, s in enumerate(assignment) if int(s) >= 0}
        fixed: set[int] = set()
        # Objects whose grasp a close neighbour blocks (an occluded scene's pair): the others go first.
        deferred: set[int] = set()
        limit = self.max_moves if self.max_moves is not None else 3 * len(masks) + 2
        moves = 0
        while moves < limit:
            t0 = time.perf_counter()
            plan = plan_moves([Region(m, loc.xy) for m, loc in zip(masks, located)], goal_regions, assignment,
                              free=self.free, pixel_to_xy=self.to_xy, reachable=self.reachable,
                              fixed=sorted(fixed), done=sorted(res.done), defer=sorted(deferred))
            env.timer.add("planning", time.perf_counter() - t0)
            res.done.update(plan.in_place)
            res.skipped = dict(plan.skipped)
            if not plan.moves:
                break
            mv = plan.moves[0]
            if mv.obj not in deferred and any(m.obj != mv.obj for m in plan.moves) \
                    and not self._grasp_clear(masks[mv.obj], res.last):
                deferred.add(mv.obj)
                continue
            moves += 1
            first_step = env.steps
            event = self._execute(mv, masks[mv.obj], located[mv.obj],
                                  goal_located[mv.goal] if mv.goal is not None else None, res)
            # Look again: follow every object to where it is now.
            env.home()
            event["steps"] = [int(first_step), int(env.steps)]  # the physics steps of this move (the video's caption)
            obs = env.observe()
            res.last = obs
            with env.timer.time("perception"):
                try:
                    new = segment_masks(self.segmenter, obs.rgb, obs.depth, obs.camera,
                                        seg=self.object_seg(obs.seg))
                except ObjmError:
                    new = []  # nothing seen this time: every object keeps its last known region
                new_loc = [locate(obs.depth, m, obs.camera) for m in new]
                predicted = [loc.xy for loc in located]
                if event["held"]:
                    predicted[mv.obj] = mv.xy
                match = associate(predicted, [loc.xy for loc in new_loc])
                # An object not seen near where it should be (it slipped, toppled or was pushed)
                # takes the nearest region no other object claimed: the object moved last first.
                unclaimed = set(range(len(new))) - {j for j in match if j >= 0}
                for i in [mv.obj] + [i for i in range(len(masks)) if i != mv.obj]:
                    if match[i] < 0 and unclaimed:
                        j = min(sorted(unclaimed), key=lambda j: math.dist(predicted[i], new_loc[j].xy))
                        if math.dist(predicted[i], new_loc[j].xy) <= _REFIND_M:
                            match[i] = j
                            unclaimed.discard(j)
            for i, j in enumerate(match):
                if j >= 0:
                    masks[i], located[i] = new[j], new_loc[j]
            # An object already put on its goal that has been knocked off it since (by a
            # neighbour's move) goes back to the planner.
            for i in sorted(res.done):
                if i != mv.obj and i in target_of and \
                        math.dist(located[i].xy, goal_located[target_of[i]].xy) > _VERIFY_M:
                    res.done.discard(i)
                    res.knocked[i] = res.knocked.get(i, 0) + 1
                    if res.knocked[i] > self.retries:
                        fixed.add(i)
            landed = match[mv.obj] >= 0 and math.dist(located[mv.obj].xy, mv.xy) <= _VERIFY_M
            event["landed"] = bool(event["held"] and landed)
            event["seen_at"] = [round(v, 4) for v in located[mv.obj].xy]
            res.events.append(event)
            if event["landed"]:
                if mv.goal is not None:
                    res.done.add(mv.obj)
            else:
                res.failures[mv.obj] = res.failures.get(mv.obj, 0) + 1
                if res.failures[mv.obj] > self.retries:
                    fixed.add(mv.obj)
        for obj in target_of:
            if obj not in res.done and obj not in res.skipped and obj in fixed:
                res.skipped[obj] = "grasp failed too often"
        return res

    def _grasp_clear(self, mask: np.ndarray, obs: Render | None) -> bool:
        """Whether the object's grasp in ``obs`` keeps the hand clear of its neighbours."""
        if obs is None:
            return True
        with self.env.timer.time("perception"):
            grasp = self.env.plan_grasp(obs.depth, mask, obs.camera, self.top_z)
        return grasp is None or bool(grasp.clear)

    def _execute(self, mv: Any, mask: np.ndarray, here: Located, goal: Located | None,
                 res: PolicyResult) -> dict[str, Any]:
        env = self.env
        obs = res.last
        assert obs is not None
        res.attempts[mv.obj] = res.attempts.get(mv.obj, 0) + 1
        event: dict[str, Any] = {"object": mv.obj, "goal": mv.goal, "to": [round(v, 4) for v in mv.xy],
                                 "held": False}
        with env.timer.time("perception"):
            grasp = env.plan_grasp(obs.depth, mask, obs.camera, self.top_z)
        if grasp is None:
            event["error"] = env.failure or "no grasp fits the gripper"
            return event
        event["grasp"] = grasp.to_dict()
        # Turn elongated objects to their goal's axis (the gripper is symmetric: mod π).
        turn = 0.0
        if goal is not None and min(goal.elongation, here.elongation) >= _MIN_ELONGATION:
            turn = _half_turn(goal.axis_yaw - here.axis_yaw)
        c, s = math.cos(turn), math.sin(turn)
        off = np.array(grasp.position[:2]) - np.array(here.xy)
        place_xy = np.array(mv.xy) + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]])
        lift = grasp.position[2] - self.top_z
        # A missed pick opens the hand again; a refused place lets the object go where it is.
        ok = env.pick(grasp.position, grasp.yaw, grasp.opening)
        event["held"] = bool(ok)
        if not ok and env.failure:
            event["error"] = env.failure  # a refused move: non-finite, unreachable or too long
        if ok:
            placed = env.place((place_xy[0], place_xy[1], self.top_z + lift + 0.008), grasp.yaw + turn,
                               grasp.opening)
            event["placed"] = bool(placed)
        return event


def _half_turn(d: float) -> float:
    return (d + math.pi / 2) % math.pi - math.pi / 2
