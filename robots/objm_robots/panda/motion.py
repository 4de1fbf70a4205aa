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

from objm_robots.panda.robot import IK_RESTARTS

if TYPE_CHECKING:  # pragma: no cover
    from objm_robots.panda.env import PandaEnv
    from objm_robots.panda.robot import PandaArm

__all__ = ["Motion", "line_waypoints", "MAX_WAYPOINTS", "DEFAULT_TIME_LIMIT"]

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
        half_turns: ``robot.ik_half_turns`` (``nearer`` or ``both``), passed to
            :meth:`~objm_robots.panda.robot.PandaArm.ik` for every waypoint.
        waypoint_restarts: ``robot.ik_waypoint_restarts``: solver restarts of a line's
            intermediate waypoints, each seeded with the one before; the last waypoint (where
            the arm comes to rest) always gets :data:`~objm_robots.panda.robot.IK_RESTARTS`, and
            so does an intermediate one that fewer restarts do not reach.

    Attributes:
        failure: why the last refused or unreachable move failed (None while none has;
            the caller may reset it).
    """

    def __init__(self, env: "PandaEnv", time_limit: float = DEFAULT_TIME_LIMIT, half_turns: str = "both",
                 waypoint_restarts: int = IK_RESTARTS) -> None:
        self.env = env
        self.time_limit = float(time_limit)
        self.half_turns = half_turns
        self.waypoint_restarts = int(waypoint_restarts)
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
        qs, missed = line_waypoints(arm, start, goal, yaw0, yaw1, n, arm.joints(), half_turns=self.half_turns,
                                    restarts=self.waypoint_restarts)
        self._timed(t0)
        if missed is not None:
            return self._refuse(f"waypoint {missed}/{n} towards {np.round(goal, 4).tolist()} is out of reach")
        self._follow(np.array(qs), duration)
        self._converge(qs[-1], goal)
        return True

    def _timed(self, t0: float) -> None:
        """Count the seconds since ``t0`` as planning, and as its inverse-kinematics part ``ik``."""
        seconds = time.perf_counter() - t0
        self.env.timer.add("planning", seconds)
        self.env.timer.add("ik", seconds)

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


def line_waypoints(arm: "PandaArm", start: np.ndarray, goal: np.ndarray, yaw0: float, yaw1: float, n: int,
                   seed: np.ndarray, *, half_turns: str = "both", restarts: int = IK_RESTARTS
                   ) -> tuple[list[np.ndarray], int | None]:
    """The joint angles of a hand line's ``n`` waypoints, each solved seeded with the one before.

    Waypoint ``i`` puts the grasp point at ``start + (goal - start) * i / n`` with the fingers
    closing along ``yaw0 + (yaw1 - yaw0) * i / n``.

    Args:
        arm: the arm (its :meth:`~objm_robots.panda.robot.PandaArm.ik`).
        start, goal: the line's ends (world metres).
        yaw0, yaw1: the closing direction at its ends (radians).
        n: waypoints (at least 1).
        seed: joint angles the first waypoint starts from (the arm's, where the line starts).
        half_turns: ``robot.ik_half_turns`` (``nearer`` or ``both``).
        restarts: ``robot.ik_waypoint_restarts``: solver restarts of the waypoints before the
            last; the last one, and one that fewer restarts do not reach, gets
            :data:`~objm_robots.panda.robot.IK_RESTARTS`.

    Returns:
        ``(qs, missed)``: ``qs`` is ``[seed, q_1, …]`` up to the last waypoint reached, and
        ``missed`` the 1-based index of the first waypoint out of reach, or None (all reached).
    """
    qs = [np.asarray(seed, dtype=np.float64)]
    for i in range(1, n + 1):
        s = i / n
        point, closing = start + (goal - start) * s, yaw0 + (yaw1 - yaw0) * s
        tries = IK_RESTARTS if i == n else min(int(restarts), IK_RESTARTS)
        res = arm.ik(point, closing, seed=qs[-1], iterations=tries, half_turns=half_turns)
        if not res.ok() and tries < IK_RESTARTS:
            res = arm.ik(point, closing, seed=qs[-1], half_turns=half_turns)
        if not res.ok():
            return qs, i
        qs.append(res.q)
    return qs, None


def _closing_yaw(orn: Sequence[float]) -> float:
    """The world direction (radians) the fingers close along, from the hand quaternion."""
    from objm_robots.world.quiet_pybullet import pybullet as p

    rot = np.array(p.getMatrixFromQuaternion(list(orn))).reshape(3, 3)
    y = rot[:, 1]  # the fingers slide along the hand's y axis
    return math.atan2(y[1], y[0])


def _half_turn_delta(d: float) -> float:
    """``d`` modulo π, in [-π/2, π/2) (the gripper looks the same turned by π)."""
    return (d + math.pi / 2) % math.pi - math.pi / 2

