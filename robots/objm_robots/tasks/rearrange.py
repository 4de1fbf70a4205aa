"""The rearrangement task (the paper's robot experiment): make the table look like a goal image.

A goal scene of 2–10 objects of distinct classes is drawn from the catalogue, settled
and photographed; then the current scene holds the same objects (``same_instance``) or
their twins (``cross_instance``) at other, independently drawn poses. The table's gap
between objects keeps scenes uncluttered (room for the fingers), as in the paper's
protocol, which also has occasional occlusion but no dense clutter: with probability
``occlusion`` a current scene stands one object close behind a taller one, radially
outward from the overhead camera's nadir, so that the tall one hides a strip of it
(:mod:`objm_robots.world.occlusion`). The scene depends only on (seed, episode index):
goal ``g = index // rearrangements_per_goal`` fixes the goal, and each of its
rearrangements draws its own current scene.

Beyond the paper (:mod:`objm_robots.tasks.open_world`): ``distractors`` adds current objects
of classes the goal does not hold, ``missing`` leaves goal objects out of the current scene
(drawn from a stream of their own, so with both at 0 every scene is the paper's), and
``clear_distractors`` asks for every object the matcher leaves unmatched to be put in a bin.
The goal scene of (seed, g) is the same whatever these are.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from objm.errors import ConfigError, DataError
from objm_robots.tasks.base import OracleTarget, Task
from objm_robots.tasks.open_world import Bin, Distractor, MissingObject, check_open_counts, draw_open_world, open_count
from objm_robots.tasks.open_world_metrics import open_world_fields
from objm_robots.world import Render, Table, load_catalogue
from objm_robots.world.occlusion import OCCLUDED_BELOW, sample_occluded_slots
from objm_robots.world.scene import sample_slots

__all__ = ["RearrangeTask", "Episode", "SETTINGS", "GRASPABLE_CATALOGUE", "TASK_KEYS"]

#: Bump when scene sampling changes (the same seed then gives other scenes).
#: 2: every current scene first draws its occlusion coin (``occlusion``); occluded layouts
#: come from a stream of their own (word 2).
TASK_VERSION = 2
#: A word no other seed stream of objm uses, so rearrangement scenes never share a
#: random stream with the matching datasets' problems.
_STREAM = 0x7EA22A
SETTINGS = ("same_instance", "cross_instance")
#: The robot's catalogue: the built-in one with the instances the hand cannot span resized.
GRASPABLE_CATALOGUE = Path(__file__).with_name("graspable.yaml")
# Fractions of the gap tried in turn when a scene's objects do not fit the table with it.
_GAP_SHRINK = (1.0, 0.8, 0.6, 0.4)
#: Clearance between an occluder and the object it partly hides (metres): the 1-1.5 cm a
#: taller neighbour hides from 1.2 m must fall on the object, and the two must never touch.
OCCLUSION_GAP = 0.003
#: The task's keywords that are the ``task`` config group (conf/task/rearrange.yaml), not the scene's.
TASK_KEYS = ("clear_distractors", "bin_centre", "bin_size")


@dataclass
class Episode:
    """One episode's scene, as the task built it.

    The objects ``labels`` … ``goal_yaws`` describe are the *achievable* ones (in both scenes);
    ``missing`` and ``distractors`` the others. Segments are annotated in the truth space of
    :mod:`objm_robots.tasks.open_world` (achievable, then missing, then distractors).

    Attributes:
        index: episode index.
        goal_index: index of its goal scene; ``rearrangement``: which rearrangement of it.
        labels: class of each achievable object, in object order (one object per class).
        goal_instances: instance ids in the goal scene.
        current_instances: instance ids in the current scene (the same, or the twins).
        bodies: body ids of the current scene's achievable objects.
        goal_centres: (n, 3) goal centre of each object.
        goal_yaws: goal yaw of each object.
        goal: the goal image (overhead RGB-D, seg of body ids).
        goal_seg: the goal image's seg as object indices (-1 = not an object).
        initial: the first image of the current scene.
        occluder: truth index of the object placed to hide part of another (``None`` when the
            scene was drawn without occlusion); ``occluded``: that other object's index.
        visible_fractions: per achievable object, the fraction of its pixels that shows in
            ``initial`` (pixels seen / pixels it covers with the other objects out of the way).
        missing: the goal objects absent from the current scene (``scene.missing``).
        distractors: the current objects of classes the goal does not hold (``scene.distractors``).
        distractor_visible_fractions: per distractor, as ``visible_fractions``.
    """

    index: int
    goal_index: int
    rearrangement: int
    labels: list[str]
    goal_instances: list[str]
    current_instances: list[str]
    bodies: list[int]
    goal_centres: np.ndarray
    goal_yaws: list[float]
    goal: Render
    goal_seg: np.ndarray
    initial: Render | None = None
    occluder: int | None = None
    occluded: int | None = None
    visible_fractions: list[float] = field(default_factory=list)
    missing: list[MissingObject] = field(default_factory=list)
    distractors: list[Distractor] = field(default_factory=list)
    distractor_visible_fractions: list[float] = field(default_factory=list)

    @property
    def occluded_objects(self) -> list[int]:
        """Truth indices of the current objects less than 95 % visible in the first image."""
        first = len(self.labels) + len(self.missing)
        return [j for j, f in enumerate(self.visible_fractions) if f < OCCLUDED_BELOW] + \
            [first + i for i, f in enumerate(self.distractor_visible_fractions) if f < OCCLUDED_BELOW]

    @property
    def truth_labels(self) -> list[str]:
        """Every object's class, by truth index (achievable, missing, distractors)."""
        return [*self.labels, *(m.label for m in self.missing), *(d.label for d in self.distractors)]

    @property
    def truth_goal_instances(self) -> list[str | None]:
        """Every object's goal instance by truth index (None: a distractor, not in the goal)."""
        return [*self.goal_instances, *(m.goal_instance for m in self.missing), *([None] * len(self.distractors))]

    @property
    def truth_current_instances(self) -> list[str | None]:
        """Every object's current instance by truth index (None: missing from the current scene)."""
        return [*self.current_instances, *([None] * len(self.missing)), *(d.instance for d in self.distractors)]

    @property
    def current_truth(self) -> dict[int, int]:
        """Body id → truth index of every object in the current scene."""
        first = len(self.labels) + len(self.missing)
        return {**{b: j for j, b in enumerate(self.bodies)},
                **{d.body: first + i for i, d in enumerate(self.distractors)}}


class RearrangeTask(Task):
    """Rearrange the current scene to match the goal image.

    Args:
        n_objects: objects per scene, or ``[low, high]`` to draw it per goal (inclusive).
        setting: ``same_instance`` (the same objects) or ``cross_instance`` (their twins).
        rearrangements_per_goal: current scenes drawn per goal scene (the paper: 3).
        success_cm: an object is in place within this distance of its goal (centimetres).
        catalogue: a catalogue YAML (extends the built-in one); ``null`` = the robot's
            graspable catalogue.
        gap: least clearance between objects (metres): room for the fingers.
        placement_radius: objects stand inside this disc around the table centre (metres).
        settle_s: seconds of physics that let a new scene come to rest.
        occlusion: probability that a current scene stands one object close behind a taller
            one, partly hidden from the overhead camera (one such pair per scene at most;
            no occlusion where no pair fits).
        distractors: current objects of classes the goal does not hold, or ``[low, high]``
            drawn per episode (0: none, the paper's).
        missing: goal objects left out of the current scene, or ``[low, high]`` (0: none).
        clear_distractors: put every current object the matcher leaves unmatched in the bin
            (its success: inside the bin); False (default): leave it where it stands.
        bin_centre: world (x, y) of the bin's centre (metres), a rectangle on the table top.
        bin_size: the bin's extent along x and y (metres).
    """

    def __init__(self, n_objects: int | Sequence[int] = 4, setting: str = "same_instance",
                 rearrangements_per_goal: int = 1, success_cm: float = 3.0,
                 catalogue: str | os.PathLike | None = None, gap: float = 0.05, placement_radius: float = 0.27,
                 settle_s: float = 0.5, occlusion: float = 0.5, distractors: int | Sequence[int] = 0,
                 missing: int | Sequence[int] = 0, clear_distractors: bool = False,
                 bin_centre: Sequence[float] = (-0.29, 0.27), bin_size: Sequence[float] = (0.18, 0.12)) -> None:
        if setting not in SETTINGS:
            raise ConfigError(f"scene.setting={setting!r} is not valid; use one of: {', '.join(SETTINGS)}")
        self.catalogue = load_catalogue(catalogue if catalogue is not None else GRASPABLE_CATALOGUE)
        k = len(self.catalogue)
        lo, hi = _count_range(n_objects, k)
        self.n_range = (lo, hi)
        if not isinstance(rearrangements_per_goal, int) or rearrangements_per_goal < 1:
            raise ConfigError(f"scene.rearrangements_per_goal={rearrangements_per_goal!r} must be an integer >= 1")
        if isinstance(success_cm, bool) or not isinstance(success_cm, (int, float)) or success_cm <= 0:
            raise ConfigError(f"success_cm={success_cm!r} must be a positive number (centimetres)")
        if isinstance(occlusion, bool) or not isinstance(occlusion, (int, float)) or not 0 <= occlusion <= 1:
            raise ConfigError(f"scene.occlusion={occlusion!r} must be a probability between 0 and 1",
                              hint="e.g. scene.occlusion=0.5; 0 = never")
        self.occlusion = float(occlusion)
        self.setting = setting
        self.rearrangements_per_goal = rearrangements_per_goal
        self.success_m = float(success_cm) / 100.0
        self.table = Table(gap=float(gap), placement_radius=float(placement_radius))
        self.settle_s = float(settle_s)
        self.distractors, self.missing = open_count("distractors", distractors), open_count("missing", missing)
        check_open_counts(self.distractors, self.missing, self.n_range, k)
        if not isinstance(clear_distractors, bool):
            raise ConfigError(f"task.clear_distractors={clear_distractors!r} must be true or false")
        self.clear_distractors = clear_distractors
        self.bin = Bin.from_config(bin_centre, bin_size, self.table)
        self.episode: Episode | None = None

    @property
    def open_world(self) -> bool:
        """Whether scenes may hold distractors or miss goal objects."""
        return self.distractors[1] > 0 or self.missing[1] > 0

    @property
    def labels(self) -> list[str]:
        """The catalogue's K class names (the labels of -K matchers)."""
        return self.catalogue.names

    def _rng(self, seed: int, *words: int) -> np.random.Generator:
        return np.random.default_rng([TASK_VERSION, _STREAM, int(seed) & 0xFFFFFFFFFFFFFFFF,
                                      SETTINGS.index(self.setting), *self.n_range,
                                      int(self.catalogue.fingerprint[:15], 16), *words])

    # ---------------------------------------------------------------- Task
    def reset(self, env: Any, seed: int, index: int = 0, *, record: bool = False) -> Episode:
        """Build episode ``index``: goal scene → goal image, then the current scene.

        Args:
            env: the robot backend (:class:`objm.protocols.RobotBackend`; a fresh simulation is started).
            seed: the run's seed.
            index: the episode index.
            record: record the rollout video.

        Returns:
            The :class:`Episode`; ``initial`` holds the first image of the current scene.
        """
        g, r = divmod(int(index), self.rearrangements_per_goal)
        rng = self._rng(seed, 0, g)
        n = int(rng.integers(self.n_range[0], self.n_range[1] + 1))
        classes = self.catalogue.classes
        chosen = [classes[int(c)] for c in rng.choice(len(classes), size=n, replace=False)]
        goal_ids, cur_ids = [], []
        for c in chosen:
            if self.setting == "cross_instance":
                a, b = rng.choice(len(c.instances), size=2, replace=False)
            else:
                a = b = int(rng.integers(len(c.instances)))
            goal_ids.append(c.instances[int(a)].id)
            cur_ids.append(c.instances[int(b)].id)
        # Missing objects and distractors come from a stream of their own (word 3), drawn only
        # when asked for: the paper's scenes stay exactly as they were.
        gone, extra = draw_open_world(self._rng(seed, 3, g, r), classes, [c.name for c in chosen],
                                      self.distractors, self.missing) if self.open_world else ([], [])
        keep = [j for j in range(n) if j not in set(gone)]
        # Truth index of goal object j: the achievable ones first, then the missing ones.
        goal_truth = {j: (keep.index(j) if j in keep else len(keep) + gone.index(j)) for j in range(n)}
        scene_ids = [cur_ids[j] for j in keep] + extra
        world = env.reset(self.catalogue, self.table, record=record)
        goal_scene = world.scene(goal_ids, self._slots(world, rng, goal_ids))
        # Each rearrangement of goal g draws its own current layout.
        cur_rng = self._rng(seed, 1, g, r)
        # The coin is always drawn, and an occluded layout has a stream of its own, so a
        # scene drawn without occlusion (coin or no fitting pair) is the same whatever the
        # probability.
        occlude = float(cur_rng.uniform()) < self.occlusion
        pair = self._occluded_slots(world, self._rng(seed, 2, g, r), scene_ids, env) if occlude else None
        cur_slots = pair[0] if pair is not None else self._slots(world, cur_rng, scene_ids)
        cur_scene = world.scene(scene_ids, cur_slots)

        goal_bodies = [world.arrange(goal_scene)[i] for i in goal_ids]
        env.settle_objects(goal_bodies, self.settle_s)
        poses = [env.object_pose(b) for b in goal_bodies]
        goal = env.observe()
        goal_seg = _object_seg(goal.seg, {b: goal_truth[j] for j, b in enumerate(goal_bodies)})

        bodies = [world.arrange(cur_scene)[i] for i in scene_ids]
        env.settle_objects(bodies, self.settle_s)
        nk = len(keep)

        def truth(k: int | None) -> int | None:  # a current scene index as a truth index
            return None if k is None else (k if k < nk else k + len(gone))

        ep = Episode(index=int(index), goal_index=g, rearrangement=r, labels=[chosen[j].name for j in keep],
                     goal_instances=[goal_ids[j] for j in keep], current_instances=[cur_ids[j] for j in keep],
                     bodies=bodies[:nk], goal_centres=np.array([poses[j][0] for j in keep]).reshape(-1, 3),
                     goal_yaws=[poses[j][1] for j in keep], goal=goal, goal_seg=goal_seg,
                     occluder=truth(pair[1][0]) if pair is not None else None,
                     occluded=truth(pair[1][1]) if pair is not None else None,
                     missing=[MissingObject(label=chosen[j].name, goal_instance=goal_ids[j],
                                            goal_centre=tuple(float(v) for v in poses[j][0]),
                                            goal_yaw=float(poses[j][1])) for j in gone],
                     distractors=[Distractor(label=self.catalogue.instance(iid).label, instance=iid, body=b,
                                             start=tuple(float(v) for v in env.object_pose(b)[0]))
                                  for iid, b in zip(extra, bodies[nk:])])
        self.episode = ep
        ep.initial = env.observe()
        fractions = self.visible_fractions(env, ep.initial.seg)
        ep.visible_fractions, ep.distractor_visible_fractions = fractions[:nk], fractions[nk:]
        return ep

    def visible_fractions(self, env: Any, seg: np.ndarray) -> list[float]:
        """Per current object, the fraction of its pixels that ``seg`` shows.

        Each object is rendered alone from the overhead camera (the others moved out of
        sight; the simulation's state is saved before and restored after, bit for bit, with
        no physics step between), so the simulation goes on as if nothing had been measured.

        Args:
            env: the robot backend (its :meth:`~objm.protocols.RobotBackend.visible_fractions`).
            seg: a seg buffer of body ids from that camera (e.g. ``Episode.initial.seg``).

        Returns:
            One fraction per current object: the achievable ones in object order, then the
            distractors (1.0 = nothing hides it).
        """
        ep = self._require()
        fractions = env.visible_fractions([*ep.bodies, *(d.body for d in ep.distractors)], seg)
        return [round(f, 4) for f in fractions]  # as recorded, so counts agree with the records

    def _occluded_slots(self, world: Any, rng: np.random.Generator, instances: list[str],
                        env: Any) -> tuple[list[Any], tuple[int, int]] | None:
        """A layout with one object partly hidden behind a taller one, or ``None`` if none fits."""
        extents = [world.footprint(i).half_extents for i in instances]
        maps = [world.height_map(i) for i in instances]
        cam = env.camera
        height = float(cam.eye[2]) - self.table.top_z
        return sample_occluded_slots(rng, extents, maps, self.table, camera_height=height, near_gap=OCCLUSION_GAP,
                                     nadir=(float(cam.eye[0]), float(cam.eye[1])),
                                     fill_gaps=[self.table.gap * shrink for shrink in _GAP_SHRINK])

    def _slots(self, world: Any, rng: np.random.Generator, instances: list[str]) -> list[Any]:
        """Non-overlapping slots; many large objects that do not fit with the full gap get a
        narrower one (still drawn from ``rng`` alone, so the scene stays a function of the seed)."""
        extents = [world.footprint(i).half_extents for i in instances]
        for shrink in _GAP_SHRINK:
            table = dataclasses.replace(self.table, gap=self.table.gap * shrink)
            try:
                return sample_slots(rng, extents, table)
            except DataError:
                if shrink == _GAP_SHRINK[-1]:
                    raise
        raise AssertionError("unreachable")

    def errors(self, env: Any) -> np.ndarray:
        """Distance in the table plane (metres) of every object from its goal centre."""
        ep = self._require()
        now = np.array([env.object_pose(b)[0] for b in ep.bodies])
        return np.linalg.norm(now[:, :2] - ep.goal_centres[:, :2], axis=1)

    def distractor_displacements(self, env: Any) -> np.ndarray:
        """Distance in the table plane (metres) of every distractor from where it stood at first."""
        ep = self._require()
        if not ep.distractors:
            return np.zeros(0)
        now = np.array([env.object_pose(d.body)[0] for d in ep.distractors])
        start = np.array([d.start for d in ep.distractors])
        return np.linalg.norm(now[:, :2] - start[:, :2], axis=1)

    def distractors_in_bin(self, env: Any) -> list[bool]:
        """Per distractor, whether its centre is inside the bin."""
        ep = self._require()
        return [bool(self.bin.contains(*env.object_pose(d.body)[0][:2])) for d in ep.distractors]

    def open_world_fields(self, env: Any, matching: dict[str, Any], events: Sequence[dict[str, Any]],
                          n_objects: int) -> dict[str, Any]:
        """The episode record's ``distractors``, ``missing`` and ``open_world``, measured on ``env`` now.

        Args:
            env: the robot backend, in the episode's final state.
            matching: the record's ``matching`` (assignment and truth indices).
            events: the record's moves.
            n_objects: the achievable objects.

        Returns:
            :func:`objm_robots.tasks.open_world_metrics.open_world_fields`.
        """
        ep = self._require()
        first = len(ep.labels) + len(ep.missing)
        moved = self.distractor_displacements(env)
        in_bin = self.distractors_in_bin(env) if self.clear_distractors else [None] * len(ep.distractors)
        fractions = ep.distractor_visible_fractions or [None] * len(ep.distractors)
        distractors = [{"label": d.label, "instance": d.instance, "index": first + i,
                        "displacement_cm": round(float(moved[i]) * 100, 2), "in_bin": in_bin[i],
                        "visible_fraction": None if fractions[i] is None else round(float(fractions[i]), 4)}
                       for i, d in enumerate(ep.distractors)]
        missing = [{"label": m.label, "goal_instance": m.goal_instance, "index": len(ep.labels) + i}
                   for i, m in enumerate(ep.missing)]
        return open_world_fields(distractors, missing, matching, events, n_objects,
                                 tolerance_cm=round(self.success_m * 100, 6), clear=self.clear_distractors,
                                 bin_=self.bin.to_dict())

    def reward(self, env: Any) -> float:
        """Fraction of the achievable objects within ``success_cm`` of their goals."""
        return float((self.errors(env) <= self.success_m).mean())

    def done(self, env: Any) -> bool:
        """Every achievable object within ``success_cm`` of its goal, and every distractor where it
        should be: in the bin (``clear_distractors``), else within ``success_cm`` of where it stood."""
        ok = bool((self.errors(env) <= self.success_m).all())
        if self.clear_distractors:
            return ok and all(self.distractors_in_bin(env))
        return ok and bool((self.distractor_displacements(env) <= self.success_m).all())

    def oracle(self, env: Any) -> list[OracleTarget]:
        """Each achievable object's goal centre and yaw (its own, or its twin's); distractors have no goal."""
        ep = self._require()
        return [OracleTarget(body=b, label=lab, goal=tuple(float(v) for v in c), goal_yaw=float(y))
                for b, lab, c, y in zip(ep.bodies, ep.labels, ep.goal_centres, ep.goal_yaws)]

    def object_seg(self, seg: np.ndarray) -> np.ndarray:
        """A seg buffer of body ids as the current objects' truth indices (-1 = table, robot, nothing)."""
        return _object_seg(seg, self._require().current_truth)

    def _require(self) -> Episode:
        if self.episode is None:
            raise RuntimeError("RearrangeTask.reset() must be called first")
        return self.episode


def _object_seg(seg: np.ndarray, truth: dict[int, int]) -> np.ndarray:
    """``seg``'s body ids as truth indices (body id → index in ``truth``; -1 elsewhere)."""
    out = np.full(seg.shape, -1, dtype=np.int16)
    for b, j in truth.items():
        out[seg == b] = j
    return out


def _count_range(n_objects: Any, k: int) -> tuple[int, int]:
    if isinstance(n_objects, str) or not hasattr(n_objects, "__iter__"):
        vals = [n_objects]
    else:  # a list, tuple or OmegaConf ListConfig
        vals = list(n_objects)
    if len(vals) == 1:
        vals = vals * 2
    ok = len(vals) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in vals)
    if not ok or not 1 <= vals[0] <= vals[1] <= k:
        raise ConfigError(f"scene.n_objects={n_objects!r} must be an integer or [low, high] with "
                          f"1 <= low <= high <= {k} (the catalogue's classes)", hint="e.g. scene.n_objects=6")
    return int(vals[0]), int(vals[1])

