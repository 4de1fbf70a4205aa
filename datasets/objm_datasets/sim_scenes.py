"""Planning the ``sim`` dataset's problems: objects, layouts, cameras and looks, before rendering.

:class:`SimPlanner` is mixed into :class:`~objm_datasets.sim.SimDataset`; its
:meth:`~SimPlanner.plan` turns (seed, index) into a :class:`SideSpec` per side, drawing from
generators that are pure functions of the problem's inputs (see :meth:`SimPlanner._rng`), so
problem ``i`` never depends on the problems generated before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from objm.errors import ConfigError
from objm_datasets._unbalanced import CountRange, draw_count
from objm_robots.world import Appearance, Camera, Lighting, SceneSpec, World
from objm_robots.world.appearance import sample_appearance

__all__ = ["SimPlanner", "SideSpec", "Unbalance", "SETTINGS", "DIFFICULTIES", "PROBLEM_VERSION"]

#: Bump when problem sampling changes (the same seed then gives other problems).
PROBLEM_VERSION = 1

SETTINGS = ("same_instance", "cross_instance")
DIFFICULTIES = ("easy", "medium", "hard", "hardest")


@dataclass(frozen=True)
class SideSpec:
    """What one side (source or target) of a problem shows, before rendering.

    Attributes:
        scene: the objects and their poses (object index = position in ``scene.objects``).
        camera: the camera.
        appearance: table, background and lighting.
    """

    scene: SceneSpec
    camera: Camera
    appearance: Appearance


@dataclass(frozen=True)
class Unbalance:
    """How problem ``i`` departs from one-to-one (``dataset.distractors`` / ``dataset.missing``).

    Attributes:
        distractors: source-only instance ids (of classes no target has).
        missing: positions (in the problem's class order) of the pairs whose source is left out.
        missing_instances: the target instance ids of those pairs.
        source_order: the order the source objects stand in (a permutation of the present
            pairs' sources followed by the distractors), so a position is no hint.
    """

    distractors: list[str]
    missing: list[int]
    missing_instances: list[str]
    source_order: list[int]


class SimPlanner:
    """The planning half of :class:`~objm_datasets.sim.SimDataset` (which mixes this in).

    It reads the dataset's validated settings (``catalogue``, ``setting``, ``difficulty``,
    ``n_way``, ``distractors``, ``missing``, ``image_size``, ``camera_distance``, ``fov``,
    ``elevation``, ``view_change``, ``shadows``) and keeps the pybullet world in ``_world``.
    """

    _world: World | None
    distractors: CountRange = (0, 0)
    missing: CountRange = (0, 0)

    @property
    def world(self) -> World:
        """The pybullet world (connected on first use)."""
        if self._world is None:
            self._world = World(self.catalogue, appearance=self._default_appearance())
        return self._world

    def _default_appearance(self) -> Appearance:
        return Appearance(lighting=Lighting(shadow=self.shadows))

    def _rng(self, index: int, seed: int, part: str) -> np.random.Generator:
        """The generator of one part of problem ``index``: a pure function of its inputs.

        ``"objects"`` (classes and instances) leaves the difficulty out, so problem ``i``
        shows the same objects at every difficulty. ``"scene"`` (layouts, cameras,
        appearance) tells only same-scene (easy, medium) from rearranged (hard, hardest)
        difficulties, so that easy and medium problem ``i`` share the scene and the source
        view, and hard and hardest share both layouts and views: comparisons between
        difficulties are paired, and differ by exactly what the difficulty changes.
        ``"unbalanced"`` (distractors and missing objects) leaves the difficulty out too, and is
        a stream of its own, so the default (no distractor, none missing) draws exactly what it
        drew before.
        """
        if index < 0:
            raise ConfigError(f"problem index {index} must be >= 0")
        words = [
            PROBLEM_VERSION,
            int(seed) & 0xFFFFFFFFFFFFFFFF,  # any int seed (also negative) is a valid entropy word
            int(index),
            SETTINGS.index(self.setting),
            self.n_way,
            int(self.catalogue.fingerprint[:15], 16),
        ]
        if part == "scene":
            words += [1, int(self.difficulty in ("easy", "medium"))]
        elif part == "unbalanced":
            words += [2]
        return np.random.default_rng(words)

    def _objects(self, index: int, seed: int) -> tuple[list[int], list[str], list[str]]:
        """Problem ``index``'s classes (catalogue positions) and each one's source and target instance."""
        rng = self._rng(index, seed, "objects")
        classes = self.catalogue.classes
        chosen = rng.choice(len(classes), size=self.n_way, replace=False)
        src_ids, tgt_ids = [], []
        for c in chosen:
            insts = classes[int(c)].instances
            if self.setting == "cross_instance":
                a, b = rng.choice(len(insts), size=2, replace=False)
            else:
                a = b = int(rng.integers(len(insts)))
            src_ids.append(insts[int(a)].id)
            tgt_ids.append(insts[int(b)].id)
        return [int(c) for c in chosen], src_ids, tgt_ids

    def unbalance(self, index: int, seed: int) -> Unbalance | None:
        """Problem ``index``'s distractors and missing objects; None when both knobs are 0 (the paper's problems).

        The counts are drawn per problem from ``distractors`` and ``missing`` (``(low, high)``);
        distractor classes from the catalogue's classes the problem does not use (one instance
        each), missing pairs from the problem's ``n_way`` pairs.
        """
        if self.distractors == (0, 0) and self.missing == (0, 0):
            return None
        chosen, _, tgt_ids = self._objects(index, seed)
        rng = self._rng(index, seed, "unbalanced")
        n_distractors, n_missing = draw_count(rng, self.distractors), draw_count(rng, self.missing)
        classes = self.catalogue.classes
        unused = [k for k in range(len(classes)) if k not in set(chosen)]
        picked = rng.choice(len(unused), size=n_distractors, replace=False) if n_distractors else []
        distractors = []
        for k in picked:
            insts = classes[unused[int(k)]].instances
            distractors.append(insts[int(rng.integers(len(insts)))].id)
        missing = sorted(int(k) for k in rng.choice(self.n_way, size=n_missing, replace=False)) if n_missing else []
        order = [int(k) for k in rng.permutation(self.n_way - n_missing + n_distractors)]
        return Unbalance(distractors=distractors, missing=missing, missing_instances=[tgt_ids[k] for k in missing],
                         source_order=order)

    def plan(self, index: int, seed: int) -> tuple[SideSpec, SideSpec]:
        """The scenes, cameras and looks of problem ``index``, without rendering them.

        The robot rearrangement task can build problem ``i``'s goal from this.

        Args:
            index: problem index.
            seed: the seed.

        Returns:
            ``(source, target)`` :class:`SideSpec` s.
        """
        world = self.world
        _, src_ids, tgt_ids = self._objects(index, seed)
        # Distractors and missing objects (dataset.distractors / dataset.missing; None: one-to-one).
        extra = self.unbalance(index, seed)
        present = [k for k in range(self.n_way) if extra is None or k not in extra.missing]
        distractors = extra.distractors if extra is not None else []
        src_objects = [src_ids[k] for k in present] + distractors

        rng = self._rng(index, seed, "scene")
        same_scene = self.difficulty in ("easy", "medium")
        if same_scene:
            # One layout for both sides: each slot fits both twins (cross_instance); a distractor
            # gets a slot of its own, and a missing object's slot stays empty in the source.
            slots = world.sample_slots(rng, [sorted({s, t}) for s, t in zip(src_ids, tgt_ids)]
                                       + [[d] for d in distractors])
            tgt_slots = slots[:self.n_way]
            src_slots = [slots[k] for k in present] + slots[self.n_way:]
        else:
            src_slots = world.sample_slots(rng, [[s] for s in src_objects])
            tgt_slots = world.sample_slots(rng, [[t] for t in tgt_ids])
        if extra is not None:
            src_objects = [src_objects[k] for k in extra.source_order]
            src_slots = [src_slots[k] for k in extra.source_order]
        src_scene = world.scene(src_objects, src_slots)
        # The target lists its objects in another order, so object index k is not a hint.
        order = [int(k) for k in rng.permutation(self.n_way)]
        tgt_scene = world.scene([tgt_ids[k] for k in order], [tgt_slots[k] for k in order])

        az = float(rng.uniform(0.0, 360.0))
        el = float(rng.uniform(*self.elevation))
        if self.difficulty == "easy":
            t_az = az + (self.view_change if rng.uniform() < 0.5 else -self.view_change)
        else:
            # The opposite view (medium), also for rearranged scenes, so that each
            # difficulty adds one change to the one before: view (medium), arrangement
            # (hard), then table, background and light (hardest).
            t_az = az + 180.0 + float(rng.uniform(-10.0, 10.0))
        if same_scene:
            t_el = float(np.clip(el + rng.uniform(-5.0, 5.0), *self.elevation))
        else:
            t_el = float(rng.uniform(*self.elevation))  # another capture: any height
        src_app = self._default_appearance()
        tgt_app = sample_appearance(rng, shadow=self.shadows) if self.difficulty == "hardest" else src_app
        return (
            SideSpec(src_scene, self._camera(az, el), src_app),
            SideSpec(tgt_scene, self._camera(t_az % 360.0, t_el), tgt_app),
        )

    def _camera(self, azimuth: float, elevation: float) -> Camera:
        w, h = self.image_size
        return Camera.orbit(
            self.world.orbit_target(), self.camera_distance, azimuth, elevation, width=w, height=h, fov_y=self.fov
        )
