"""The Panda's motion primitives: home, top-down pick, place (a mixin of :class:`~objm_robots.panda.env.PandaEnv`).

A policy drives the arm through these; they use the episode state that
:meth:`PandaEnv.reset <objm_robots.panda.env.PandaEnv.reset>` builds (the arm's
:class:`~objm_robots.panda.motion.Motion`, the :class:`~objm_robots.panda.gripper.Gripper`,
the table) and step physics through :meth:`PandaEnv.step <objm_robots.panda.env.PandaEnv.step>`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from objm_robots.panda.gripper import MAX_WIDTH
from objm_robots.panda.robot import HOME

__all__ = ["PandaPrimitives"]


class PandaPrimitives:
    """Home, pick and place for :class:`~objm_robots.panda.env.PandaEnv` (which mixes this in)."""

    def home(self) -> bool:
        """Move the arm to its tucked pose, out of the overhead camera's view (False if refused)."""
        self.stage = "home"
        return self.motion.joints(HOME, speed=1.5)

    def pick(self, position: Sequence[float], yaw: float, opening: float) -> bool:
        """Top-down grasp: pre-shape, approach from above, descend, close, lift.

        Args:
            position: world position of the grasp point between the finger pads.
            yaw: direction the fingers close along (radians).
            opening: finger opening before closing (metres).

        Returns:
            True if something is held after lifting (the fingers did not close fully),
            False if the grasp missed or the pose is unreachable, not finite or too far
            (:attr:`failure` says why a move was refused); the hand is then opened again.
        """
        held = self._pick(position, yaw, opening)
        if not held:
            self.gripper.open()  # type: ignore[union-attr]
        self._failure = self.motion.failure
        return held

    def _pick(self, position: Sequence[float], yaw: float, opening: float) -> bool:
        assert self.gripper is not None
        self.motion.failure = None
        x, y, z = (float(v) for v in position)
        top = self.world.table.top_z + self.settings.motion.safe_height  # type: ignore[union-attr]
        approach, transit = self.settings.motion.approach_speed, self.settings.motion.transit_speed
        # ``stage`` names each part of the move on the rollout video's frames.
        self.stage = "approach"
        self.gripper.open(min(MAX_WIDTH, opening))
        if not self.motion.line((x, y, top), yaw, transit):
            return False
        if self.settings.camera.wrist_camera:
            self.wrist_frames.append(self.observe_wrist().rgb)
        self.stage = "descend"
        if not self.motion.line((x, y, z), yaw, approach):
            self.stage = "lift"
            self.motion.line((x, y, top), yaw, approach)
            return False
        self.stage = "grasp"
        self.gripper.close()
        self._wait_fingers()
        self.stage = "lift"
        self.motion.line((x, y, top), yaw, approach)
        return self.holding()

    def place(self, position: Sequence[float], yaw: float, release_width: float) -> bool:
        """Carry what is held to ``position`` at the safe height, lower it, open, retreat.

        Args:
            position: world position the grasp point is lowered to.
            yaw: finger closing direction while placing (radians).
            release_width: finger opening to release to (metres; a little wider than the object).

        Returns:
            False if the place pose is unreachable (:attr:`failure` says why): the hand then
            lets the object go where it is and physics runs 0.3 s; else True.
        """
        placed = self._place(position, yaw, release_width)
        if not placed:
            self.stage = "release"
            self.gripper.open()  # type: ignore[union-attr]
            self.settle(0.3, until_still=False)
        self._failure = self.motion.failure
        return placed

    def _place(self, position: Sequence[float], yaw: float, release_width: float) -> bool:
        assert self.gripper is not None
        self.motion.failure = None
        x, y, z = (float(v) for v in position)
        top = self.world.table.top_z + self.settings.motion.safe_height  # type: ignore[union-attr]
        approach, transit = self.settings.motion.approach_speed, self.settings.motion.transit_speed
        self.stage = "carry"
        if not self.motion.line((x, y, top), yaw, transit):
            return False
        self.stage = "lower"
        if not self.motion.line((x, y, z), yaw, approach):
            return False
        self.stage = "release"
        self.gripper.open(min(MAX_WIDTH, release_width))
        self._wait_fingers(0.4)
        self.stage = "retreat"
        self.motion.line((x, y, top), yaw, approach)
        return True

    def holding(self, min_width: float = 0.004) -> bool:
        """Whether the closed fingers are held apart by something."""
        assert self.gripper is not None
        return self.gripper.width() > min_width

    def _wait_fingers(self, seconds: float = 0.6) -> None:
        """Step until the fingers stop moving (contact or target reached)."""
        assert self.gripper is not None
        last = self.gripper.width()
        for k in range(int(round(seconds / self.time_step))):
            self.step()
            if k % 6 == 5:
                w = self.gripper.width()
                if abs(w - last) < 2e-4 and k > 24:
                    return
                last = w

    def reachable(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether the hand reaches straight down to table points (x, y) (vectorised)."""
        d = np.hypot(np.asarray(x) - self.base[0], np.asarray(y) - self.base[1])
        return (d >= self.reach[0]) & (d <= self.reach[1])
