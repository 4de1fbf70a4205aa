"""The Panda's parallel-jaw gripper: two prismatic fingers coupled by a gear constraint.

The URDF declares the second finger as a ``mimic`` of the first, which pybullet
ignores; a ``JOINT_GEAR`` constraint couples them instead, so only the first finger is
driven and the hand closes symmetrically about its centre line, whatever touches first.
"""

from __future__ import annotations

from objm_robots.world.quiet_pybullet import pybullet as p

from objm_robots.panda.robot import FINGER_JOINTS

__all__ = ["Gripper", "MAX_WIDTH"]

#: Widest opening of the Panda hand (metres between the finger pads).
MAX_WIDTH = 0.08


class Gripper:
    """Open, close and read the Panda hand.

    Args:
        client: the pybullet client.
        body: the Panda's body id.
        force: squeezing force of the driven finger (N); the gear passes it to the other.
        speed: finger speed while opening or closing (m/s, per finger).
        friction: lateral friction of the finger pads (Bullet multiplies the coefficients of
            the two bodies in contact, so pads of 1.5 on objects of 1.0 give 1.5).
    """

    def __init__(self, client: int, body: int, *, force: float = 40.0, speed: float = 0.1,
                 friction: float = 1.5) -> None:
        self.client, self.body = client, body
        self.force, self.speed = float(force), float(speed)
        a, b = FINGER_JOINTS
        gear = p.createConstraint(body, a, body, b, jointType=p.JOINT_GEAR, jointAxis=[1, 0, 0],
                                  parentFramePosition=[0, 0, 0], childFramePosition=[0, 0, 0],
                                  physicsClientId=client)
        # Ratio -1 makes the second finger follow the first (both axes open outwards).
        p.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=4 * self.force, physicsClientId=client)
        self.constraint = gear
        # The follower has no motor of its own: the gear moves it (a default velocity motor
        # would fight the constraint).
        p.setJointMotorControl2(body, b, p.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0, physicsClientId=client)
        for j in FINGER_JOINTS:
            p.changeDynamics(body, j, lateralFriction=friction, spinningFriction=0.1, rollingFriction=0.0,
                             frictionAnchor=True, physicsClientId=client)
        self.target = MAX_WIDTH

    def command(self, width: float, force: float | None = None) -> None:
        """Drive the fingers towards an opening of ``width`` metres.

        Args:
            width: target distance between the pads, clipped to [0, MAX_WIDTH].
            force: squeezing force (N); default the gripper's.
        """
        self.target = min(max(float(width), 0.0), MAX_WIDTH)
        p.setJointMotorControl2(self.body, FINGER_JOINTS[0], p.POSITION_CONTROL, targetPosition=self.target / 2,
                                force=self.force if force is None else float(force), maxVelocity=self.speed,
                                physicsClientId=self.client)

    def open(self, width: float = MAX_WIDTH) -> None:
        """Open to ``width`` (default fully)."""
        self.command(width)

    def close(self) -> None:
        """Close with the gripper's force until something (or the other finger) stops it."""
        self.command(0.0)

    def width(self) -> float:
        """The current distance between the finger pads (metres)."""
        states = p.getJointStates(self.body, FINGER_JOINTS, physicsClientId=self.client)
        return float(states[0][0] + states[1][0])
