"""Object poses read from the simulation: a body's centre (a fixed material point) and its yaw.

:class:`~objm_robots.panda.env.PandaEnv` measures each object's centre offset once, at rest
(:meth:`~objm_robots.panda.env.PandaEnv.settle_objects`), and answers
:meth:`~objm_robots.panda.env.PandaEnv.object_pose` with it; tasks never read a pybullet client.
"""

from __future__ import annotations

import math

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p

__all__ = ["body_centre", "centre_offset"]


def centre_offset(client: int, body: int) -> np.ndarray:
    """The body-frame offset of a body's box centre from its base frame.

    Measured once (at rest, upright); :func:`body_centre` then follows the same material
    point through any later pose, so a turned object's "centre" does not drift the way
    the centre of its world-aligned box would.

    Args:
        client: the pybullet client.
        body: the body id.

    Returns:
        (3,) offset in the body frame (metres).
    """
    lo, hi = p.getAABB(body, -1, physicsClientId=client)
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return rot.T @ ((np.array(lo) + np.array(hi)) / 2 - np.array(pos))


def body_centre(client: int, body: int, offset: np.ndarray) -> tuple[np.ndarray, float]:
    """World position of a body's centre (see :func:`centre_offset`) and its yaw.

    Args:
        client: the pybullet client.
        body: the body id.
        offset: its :func:`centre_offset`.

    Returns:
        ``((3,) centre, yaw)``; yaw is the angle of the body's x axis in the table plane.
    """
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return np.array(pos) + rot @ offset, math.atan2(rot[1, 0], rot[0, 0])
