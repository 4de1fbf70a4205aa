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
from objm_robots.world import Appearance, Camera, Lighting, SceneSpec, World
from objm_robots.world.appearance import sample_appearance

__all__ = ["SimPlanner", "SideSpec", "SETTINGS", "DIFFICULTIES", "PROBLEM_VERSION"]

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


class SimPlanner:
    """The planning half of :class:`~objm_datasets.sim.SimDataset` (which mixes this in).

    It reads the dataset's validated settings (``catalogue``, ``setting``, ``difficulty``,
    ``n_way``, ``image_size``, ``camera_distance``, ``fov``, ``elevation``, ``view_change``,
    ``shadows``) and keeps the pybullet world in ``_world``.
    """

    _world: World | None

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
        return np.random.default_rng(words)

    def plan(self, index: int, seed: int) -> tuple[SideSpec, SideSpec]:
        """The scenes, cameras and looks of problem ``index``, without rendering them.

        The robot rearrangement task can build problem ``i``'s goal from this.

        Args:
            index: problem index.
            seed: the seed.

        Returns:
            ``(source, target)`` :class:`SideSpec` s.
        """
        rng = self._rng(index, seed, "objects")
        world = self.world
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

        rng = self._rng(index, seed, "scene")
        same_scene = self.difficulty in ("easy", "medium")
        if same_scene:
            # One layout for both sides: each slot fits both twins (cross_instance).
            slots = world.sample_slots(rng, [sorted({s, t}) for s, t in zip(src_ids, tgt_ids)])
            src_slots = tgt_slots = slots
        else:
            src_slots = world.sample_slots(rng, [[s] for s in src_ids])
            tgt_slots = world.sample_slots(rng, [[t] for t in tgt_ids])
        src_scene = world.scene(src_ids, src_slots)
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
