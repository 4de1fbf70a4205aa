"""The Franka Panda arm from ``pybullet_data``: joints, inverse kinematics, joint commands.

Inverse kinematics runs on a *kinematic twin*: a second copy of the arm in its own
``p.DIRECT`` client that is never stepped. Solving there lets us reset joints freely
and iterate pybullet's damped-least-squares solver to convergence without disturbing
the simulated arm (resetting the real arm's joints would teleport it, and drop what it
holds). The twin is reset to the seed configuration before every solve, so a solution
depends only on its inputs: episodes stay deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p
import pybullet_data

__all__ = ["PandaArm", "IKResult", "IK_RESTARTS", "PANDA_URDF", "ARM_JOINTS", "FINGER_JOINTS", "GRASP_LINK",
           "HAND_LINK"]

PANDA_URDF = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
#: Revolute arm joints (panda_joint1..7).
ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
#: Prismatic finger joints (panda_finger_joint1, 2).
FINGER_JOINTS = (9, 10)
#: The hand link (wrist camera mount).
HAND_LINK = 8
#: ``panda_grasptarget``: a point between the finger pads, 0.105 m below the hand.
GRASP_LINK = 11

# Joint limits of the URDF (arm, then both fingers): IK's null space needs all movable joints.
_LOWER = (-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671, 0.0, 0.0)
_UPPER = (2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671, 0.04, 0.04)
_RANGES = tuple(u - lo for lo, u in zip(_LOWER, _UPPER))
_MOVABLE = ARM_JOINTS + FINGER_JOINTS
#: Torque limits of the URDF (N·m): the position servos may use all of it.
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: Outer restarts of one inverse-kinematics solve (:meth:`PandaArm.ik`'s default): the first half
#: with the null-space solver, the rest with the plain one.
IK_RESTARTS = 12
#: A tucked configuration: hand high above the robot's base, out of the overhead camera's view.
HOME = (0.0, -1.1, 0.0, -2.7, 0.0, 1.75, math.pi / 4)
# A hand-pointing-down configuration that IK's null space pulls towards (joint 1 and 7 are
# set per target): elbow up, so the arm stays clear of the objects it reaches over.
_TOP_DOWN = (0.0, 0.25, 0.0, -2.1, 0.0, 2.35, math.pi / 4)


@dataclass(frozen=True)
class IKResult:
    """An inverse-kinematics solution.

    Attributes:
        q: the 7 arm joint angles (radians).
        position_error: distance of the reached grasp point from the target (metres).
        orientation_error: ``1 - |<q_reached, q_target>|`` of the quaternions (0 = exact).
    """

    q: np.ndarray
    position_error: float
    orientation_error: float

    def ok(self, tol_m: float = 3e-3, tol_orn: float = 2e-3) -> bool:
        """Whether the solution reaches the target within the tolerances."""
        return self.position_error <= tol_m and self.orientation_error <= tol_orn


def top_down(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion of a hand pointing straight down, its fingers closing along ``yaw``.

    Args:
        yaw: world angle (radians) of the direction the fingers close along.

    Returns:
        The (x, y, z, w) quaternion of the grasp link.
    """
    # With roll π the hand's z points down; the fingers close along the hand's y axis,
    # so the hand is turned by yaw - π/2 about the world z axis.
    return tuple(p.getQuaternionFromEuler([math.pi, 0.0, _wrap(yaw - math.pi / 2)]))  # type: ignore[return-value]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class PandaArm:
    """The Panda in a physics client, with a kinematic twin for inverse kinematics.

    Args:
        client: the pybullet client of the simulation.
        base_position: where the robot's base stands (metres).
        base_yaw: rotation of the base about the world z axis (radians).
    """

    def __init__(self, client: int, base_position: Sequence[float], base_yaw: float = 0.0) -> None:
        self.client = client
        self.base_position = tuple(float(x) for x in base_position)
        orn = p.getQuaternionFromEuler([0.0, 0.0, base_yaw])
        self.body = p.loadURDF(str(PANDA_URDF), self.base_position, orn, useFixedBase=True,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        self._ik_client = p.connect(p.DIRECT)
        # The twin needs only kinematics: no visual meshes (the largest part of loading).
        self._ik_body = p.loadURDF(str(PANDA_URDF), self.base_position, orn, useFixedBase=True,
                                   flags=p.URDF_IGNORE_VISUAL_SHAPES, physicsClientId=self._ik_client)
        self.reset(HOME)

    # ---------------------------------------------------------------- state
    def reset(self, q: Sequence[float], finger: float = 0.04) -> None:
        """Teleport the arm to joint angles ``q`` (only before physics starts)."""
        for j, a in zip(ARM_JOINTS, q):
            p.resetJointState(self.body, j, float(a), physicsClientId=self.client)
        for j in FINGER_JOINTS:
            p.resetJointState(self.body, j, finger, physicsClientId=self.client)
        self.command(q)

    def joints(self) -> np.ndarray:
        """The current 7 arm joint angles."""
        states = p.getJointStates(self.body, ARM_JOINTS, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def grasp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion of the grasp-target link."""
        s = p.getLinkState(self.body, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(s[4]), np.array(s[5])

    def link_pose(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion of any link's frame."""
        s = p.getLinkState(self.body, link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(s[4]), np.array(s[5])

    def command(self, q: Sequence[float]) -> None:
        """Set the arm's joint position servos' targets (applied by the next physics steps)."""
        p.setJointMotorControlArray(self.body, ARM_JOINTS, p.POSITION_CONTROL, targetPositions=[float(a) for a in q],
                                    forces=ARM_FORCES, physicsClientId=self.client)

    # ---------------------------------------------------------------- kinematics
    def ik(self, position: Sequence[float], yaw: float, seed: Sequence[float] | None = None,
           iterations: int = IK_RESTARTS, half_turns: str = "both") -> IKResult:
        """Joint angles that put the grasp-target link at ``position``, pointing down at ``yaw``.

        The gripper is symmetric under a half turn, so ``yaw`` and ``yaw + π`` are both
        targets; the solution nearer the seed (within the joint limits) wins.

        Args:
            position: world target of the grasp point (metres).
            yaw: direction the fingers close along (radians).
            seed: joint angles to start from (default: the arm's current ones).
            iterations: outer solver restarts from the previous solution (each at most
                100 solver iterations, so a solve is bounded).
            half_turns: ``both``: solve both half turns and keep the one nearer the seed;
                ``nearer``: solve only the half turn whose hand orientation is nearer the
                seed's, and fall back to ``both`` when it misses. On a hand line the seed is
                the previous waypoint, 2 cm away, and the other half turn needs the wrist
                turned by π, so ``both`` keeps the nearer one too: half the solves for the
                same joint targets (every waypoint of a 6-object episode, and the tests' lines).

        Returns:
            The best :class:`IKResult`; a non-finite ``position``, ``yaw`` or ``seed`` gets
            one with infinite errors (not :meth:`~IKResult.ok`) without calling the solver.
        """
        seed_q = np.asarray(self.joints() if seed is None else seed, dtype=np.float64)
        pos = np.asarray(position, dtype=np.float64)
        if pos.shape != (3,) or not np.isfinite(pos).all() or not math.isfinite(float(yaw)) \
                or not np.isfinite(seed_q).all():
            # pybullet's null-space solver never returns on a NaN target: refuse it here.
            return IKResult(q=np.where(np.isfinite(seed_q), seed_q, 0.0), position_error=math.inf,
                            orientation_error=math.inf)
        solved: dict[int, IKResult] = {}

        def turn(k: int) -> IKResult:  # the solve of half turn k (0: yaw, 1: yaw + π), once
            if k not in solved:
                solved[k] = self._solve(pos, _wrap(yaw + k * math.pi), seed_q, iterations)
            return solved[k]

        if half_turns == "nearer":
            first = turn(self._nearer_half_turn(seed_q, yaw))
            if first.ok():
                return first
        best: IKResult | None = None
        for k in (0, 1):
            res = turn(k)
            if best is None or _score(res, seed_q) < _score(best, seed_q):
                best = res
        assert best is not None
        if not best.ok():
            # A local minimum from this seed: start again from the canonical pose facing
            # the target (the solution may then be farther from the seed, but it reaches).
            for y in (yaw, yaw + math.pi):
                canonical = np.array(self._rest(pos, _wrap(y))[:7])
                res = self._solve(pos, _wrap(y), canonical, iterations)
                if _score(res, seed_q) < _score(best, seed_q):
                    best = res
        return best

    def _nearer_half_turn(self, seed: np.ndarray, yaw: float) -> int:
        """0 if the top-down hand at ``yaw`` is nearer the seed's hand orientation than at ``yaw + π``, else 1."""
        cid, body = self._ik_client, self._ik_body
        for j, a in zip(_MOVABLE, list(seed) + [0.02, 0.02]):
            p.resetJointState(body, j, float(a), physicsClientId=cid)
        orn = np.array(p.getLinkState(body, GRASP_LINK, computeForwardKinematics=True, physicsClientId=cid)[5])
        near = [abs(float(np.dot(orn, top_down(_wrap(yaw + k * math.pi))))) for k in (0, 1)]
        return 0 if near[0] >= near[1] else 1

    def _rest(self, pos: np.ndarray, yaw: float) -> list[float]:
        """The null-space rest pose for a target: joint 1 faces it, joint 7 turns the hand to yaw."""
        facing = math.atan2(pos[1] - self.base_position[1], pos[0] - self.base_position[0])
        rest = list(_TOP_DOWN)
        rest[0] = facing
        rest[6] = float(np.clip(_wrap(math.pi / 4 + facing - yaw), -2.8, 2.8))
        return rest + [0.02, 0.02]

    def _solve(self, pos: np.ndarray, yaw: float, seed: np.ndarray, iterations: int) -> IKResult:
        cid, body = self._ik_client, self._ik_body
        orn = top_down(yaw)
        rest_all = self._rest(pos, yaw)
        q = list(seed) + [0.02, 0.02]
        for it in range(iterations):
            for j, a in zip(_MOVABLE, q):
                p.resetJointState(body, j, a, physicsClientId=cid)
            if it < iterations // 2:
                # First the null-space solver, which keeps the arm near the rest pose and in
                # its limits; it stops a few millimetres short, so ...
                kwargs = dict(lowerLimits=_LOWER, upperLimits=_UPPER, jointRanges=_RANGES, restPoses=rest_all)
            else:
                # ... the plain solver, started there, converges the last millimetres.
                kwargs = {}
            q = list(p.calculateInverseKinematics(
                body, GRASP_LINK, pos.tolist(), orn, maxNumIterations=100, residualThreshold=1e-6,
                physicsClientId=cid, **kwargs))
            if not all(math.isfinite(a) for a in q):
                # A degenerate solve: no solution from here (never fed back to the solver).
                return IKResult(q=np.asarray(seed, dtype=np.float64), position_error=math.inf,
                                orientation_error=math.inf)
            q = [min(max(a, lo), hi) for a, lo, hi in zip(q, _LOWER, _UPPER)]  # finite: np.clip's values, cheaper
            for j, a in zip(_MOVABLE, q):
                p.resetJointState(body, j, a, physicsClientId=cid)
            s = p.getLinkState(body, GRASP_LINK, computeForwardKinematics=True, physicsClientId=cid)
            err = float(np.linalg.norm(np.array(s[4]) - pos))
            if err < 2e-4:
                break
        orn_err = 1.0 - abs(float(np.dot(np.array(s[5]), np.array(orn))))
        return IKResult(q=np.array(q[:7]), position_error=err, orientation_error=orn_err)

    def close(self) -> None:
        """Disconnect the kinematic twin's client (the simulation's client is the world's)."""
        if self._ik_client >= 0:
            try:
                p.disconnect(physicsClientId=self._ik_client)
            except p.error:
                pass
            self._ik_client = -1


def _score(res: IKResult, seed: np.ndarray) -> float:
    # Reaching the target dominates; among solutions that reach it, the one nearer the seed
    # (less wrist spinning) wins.
    miss = 0.0 if res.ok() else 10.0 + res.position_error * 100 + res.orientation_error * 100
    return miss + float(np.abs(res.q - seed).sum()) * 0.01
