"""Arm motions: straight hand lines through inverse-kinematics waypoints, and joint moves.

A hand line is cut into waypoints a couple of centimetres apart, each solved by IK
seeded with the one before (so the arm moves smoothly and the hand really travels the
straight line, e.g. straight down onto an object rather than sweeping across its
neighbours). The path is timed with a smoothstep profile, so a held object is not
jerked at the start and end, and followed with the joint position servos.

Every move is bounded: a non-finite target is refused before any solver runs, a line
has at most :data:`MAX_WAYPOINTS` waypoints (each a bounded IK solve), and a move whose
timed path would take longer than the time limit (simulated seconds) is refused. A
refused or unreachable move returns False, says why in :attr:`Motion.failure`, and
leaves the arm where it was: the episode goes on and records the failure.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from objm_robots.panda.env import PandaEnv

__all__ = ["Motion", "MAX_WAYPOINTS", "DEFAULT_TIME_LIMIT"]

_WAYPOINT_M = 0.02
#: Waypoints of one hand line at most (4 m at 2 cm: farther than the arm reaches).
MAX_WAYPOINTS = 200
#: Default limit (simulated seconds) of one move.
DEFAULT_TIME_LIMIT = 30.0
# Smoothstep's peak speed is 1.5 times its mean: the nominal speed is the peak.
_PEAK = 1.5


class Motion:
    """Moves the environment's arm, stepping physics while it goes.

    Args:
        env: the environment (its arm, timer and :meth:`~PandaEnv.step`).
        time_limit: longest move (simulated seconds); a longer one is refused.

    Attributes:
        failure: why the last refused or unreachable move failed (None while none has;
            the caller may reset it).
    """

    def __init__(self, env: "PandaEnv", time_limit: float = DEFAULT_TIME_LIMIT) -> None:
        self.env = env
        self.time_limit = float(time_limit)
        self.failure: str | None = None

    def _refuse(self, why: str) -> bool:
        self.failure = why
        return False

    def line(self, target: Sequence[float], yaw: float, speed: float) -> bool:
        """Move the grasp point along a straight line to ``target``, turning the hand to ``yaw``.

        Args:
            target: world position of the grasp point.
            yaw: final finger closing direction (radians); the gripper is symmetric, so
                the nearer of ``yaw`` and ``yaw + π`` is used.
            speed: peak hand speed (m/s).

        Returns:
            False (without moving) if the target or yaw is not finite, a waypoint is out of
            reach, or the line needs too many waypoints or too long; else True.
        """
        env = self.env
        arm = env.arm
        assert arm is not None
        goal = np.asarray(target, dtype=np.float64)
        if goal.shape != (3,) or not np.isfinite(goal).all() or not math.isfinite(float(yaw)):
            return self._refuse(f"non-finite move target {np.round(goal, 4).tolist()} yaw {yaw}")
        if not (math.isfinite(float(speed)) and speed > 0):
            return self._refuse(f"move speed {speed} is not a positive number")
        t0 = time.perf_counter()
        start, orn = arm.grasp_pose()
        yaw0 = _closing_yaw(orn)
        yaw1 = yaw0 + _half_turn_delta(yaw - yaw0)
        dist = float(np.linalg.norm(goal - start))
        turn = abs(yaw1 - yaw0)
        duration = max(dist / speed, turn / 1.5) * _PEAK
        if duration > self.time_limit:
            return self._refuse(f"the move would take {duration:.1f} s (robot.move_time_limit={self.time_limit:g})")
        n = max(1, int(math.ceil(max(dist / _WAYPOINT_M, turn / 0.2))))
        if n > MAX_WAYPOINTS:
            return self._refuse(f"the move needs {n} waypoints (at most {MAX_WAYPOINTS})")
        qs = [arm.joints()]
        for i in range(1, n + 1):
            s = i / n
            res = arm.ik(start + (goal - start) * s, yaw0 + (yaw1 - yaw0) * s, seed=qs[-1])
            if not res.ok():
                env.timer.add("planning", time.perf_counter() - t0)
                return self._refuse(f"waypoint {i}/{n} towards {np.round(goal, 4).tolist()} is out of reach")
            qs.append(res.q)
        env.timer.add("planning", time.perf_counter() - t0)
        self._follow(np.array(qs), duration)
        self._converge(qs[-1], goal)
        return True

    def joints(self, q: Sequence[float], speed: float = 1.0) -> bool:
        """Move in joint space to ``q`` (peak joint speed ``speed`` rad/s).

        Returns:
            False (without moving) if ``q`` is not 7 finite angles or the move would take
            longer than the time limit, else True.
        """
        arm = self.env.arm
        assert arm is not None
        q0, q1 = arm.joints(), np.asarray(q, dtype=np.float64)
        if q1.shape != q0.shape or not np.isfinite(q1).all():
            return self._refuse(f"non-finite joint target {np.round(q1, 4).tolist()}")
        if not (math.isfinite(float(speed)) and speed > 0):
            return self._refuse(f"joint speed {speed} is not a positive number")
        duration = float(np.abs(q1 - q0).max()) / speed * _PEAK
        if duration > self.time_limit:
            return self._refuse(f"the move would take {duration:.1f} s (robot.move_time_limit={self.time_limit:g})")
        self._follow(np.stack([q0, q1]), duration)
        self._converge(q1, None)
        return True

    def _follow(self, qs: np.ndarray, duration: float) -> None:
        env = self.env
        steps = max(1, int(round(duration / env.time_step)))
        segments = len(qs) - 1
        for k in range(1, steps + 1):
            t = k / steps
            s = (3 * t * t - 2 * t * t * t) * segments
            i = min(int(s), segments - 1)
            q = qs[i] + (qs[i + 1] - qs[i]) * (s - i)
            env.arm.command(q)  # type: ignore[union-attr]
            env.step()

    def _converge(self, q: Sequence[float], goal: np.ndarray | None, seconds: float = 0.5) -> None:
        """Hold the final target until the arm has settled on it."""
        env = self.env
        arm = env.arm
        assert arm is not None
        arm.command(q)
        for k in range(int(round(seconds / env.time_step))):
            env.step()
            if k % 6 == 5:
                err = np.abs(arm.joints() - np.asarray(q)).max()
                close = goal is None or float(np.linalg.norm(arm.grasp_pose()[0] - goal)) < 1.5e-3
                if err < 2e-3 and close:
                    return


def _closing_yaw(orn: Sequence[float]) -> float:
    """The world direction (radians) the fingers close along, from the hand quaternion."""
    from objm_robots.world.quiet_pybullet import pybullet as p

    rot = np.array(p.getMatrixFromQuaternion(list(orn))).reshape(3, 3)
    y = rot[:, 1]  # the fingers slide along the hand's y axis
    return math.atan2(y[1], y[0])


def _half_turn_delta(d: float) -> float:
    """``d`` modulo π, in [-π/2, π/2) (the gripper looks the same turned by π)."""
    return (d + math.pi / 2) % math.pi - math.pi / 2

