"""What the grasp planners share: the :class:`Grasp` they return, the Panda hand's
geometry, and the depth geometry of a mask (its world points, the table around it, its
principal axes).

Nothing here knows the gripper's width: a planner takes it as ``max_width`` (the robot
backend passes its gripper's, :data:`objm_robots.panda.gripper.MAX_WIDTH` for the Panda).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from objm_robots.world import Camera

__all__ = ["Grasp", "mask_points", "principal_axes", "table_height", "FINGER_TIP_BELOW", "FINGER_OUTER",
           "FINGER_HALF_WIDTH", "PALM_ABOVE", "PALM_HALF_LENGTH", "PALM_HALF_WIDTH"]

# Panda hand geometry (measured from the URDF's collision meshes): the pads' tips are
# 11 mm below the grasp-target point, and each finger reaches 31 mm outwards from its pad
# and 15 mm either side of the closing line. The palm's underside is 35 mm above the grasp
# point and spans 105 mm either way along the closing line, 36 mm across it: a tall
# neighbour there stops the hand before the fingers reach a low object.
FINGER_TIP_BELOW = 0.011
FINGER_OUTER = 0.031
FINGER_HALF_WIDTH = 0.015
PALM_ABOVE = 0.035
PALM_HALF_LENGTH = 0.105
PALM_HALF_WIDTH = 0.036


@dataclass(frozen=True)
class Grasp:
    """A top-down parallel-jaw grasp.

    Attributes:
        position: world position (metres) of the grasp point between the finger pads.
        yaw: world direction (radians) the fingers close along.
        opening: finger opening to approach with (metres).
        width: the object's extent across the fingers (metres).
        height: the object's top above the table (metres).
        elongation: ratio of the principal axes' spreads (1 = round).
        axis_yaw: direction of the major axis (radians), for turning the object on placing.
        clear: True if no neighbour stands in the finger footprints.
    """

    position: tuple[float, float, float]
    yaw: float
    opening: float
    width: float
    height: float
    elongation: float
    axis_yaw: float
    clear: bool = True

    def finite(self) -> bool:
        """Whether every number of the grasp is finite (a NaN grasp is no grasp)."""
        values = (*self.position, self.yaw, self.opening, self.width, self.height, self.elongation, self.axis_yaw)
        return len(self.position) == 3 and all(math.isfinite(float(v)) for v in values)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-able)."""
        d = asdict(self)
        d["position"] = [round(float(v), 5) for v in self.position]
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in d.items()}


def mask_points(depth: np.ndarray, mask: np.ndarray, camera: Camera, erode: int = 1) -> np.ndarray:
    """World points of a mask's pixels.

    Args:
        depth: H×W metric depth.
        mask: H×W bool.
        camera: the camera that took ``depth``.
        erode: pixels shaved off the mask's edge first (edge pixels mix object and table).

    Returns:
        (n, 3) world points (the un-eroded mask's if erosion leaves fewer than 5 pixels).
    """
    m = mask.astype(bool)
    if erode > 0:
        eroded = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=erode).astype(bool)
        if eroded.sum() >= 5:
            m = eroded
    v, u = np.nonzero(m)
    valid = depth[v, u] < camera.far * 0.999
    return camera.pixel_to_world(u[valid], v[valid], depth[v[valid], u[valid]])


def table_height(depth: np.ndarray, mask: np.ndarray, camera: Camera, ring: int = 6) -> float:
    """The table's height around an object: the median height of a ring just outside its mask.

    Args:
        depth: H×W metric depth.
        mask: the object's H×W bool mask.
        camera: the camera.
        ring: ring width in pixels.

    Returns:
        z of the supporting surface (metres).
    """
    m = mask.astype(np.uint8)
    near = cv2.dilate(m, np.ones((3, 3), np.uint8), iterations=2)
    far = cv2.dilate(m, np.ones((3, 3), np.uint8), iterations=2 + ring)
    band = (far > 0) & (near == 0)
    pts = mask_points(depth, band, camera, erode=0)
    if len(pts) == 0:
        return float(np.min(mask_points(depth, mask, camera, erode=0)[:, 2]))
    # The lower half of the ring: neighbours standing in it are higher than the table.
    z = np.sort(pts[:, 2])
    return float(np.median(z[: max(1, len(z) // 2)]))


def principal_axes(xy: np.ndarray) -> tuple[float, float]:
    """Direction of the major axis of 2-D points and the ratio of the spreads.

    Args:
        xy: (n, 2) points.

    Returns:
        ``(yaw, elongation)``: the major axis's angle in radians, and
        sqrt(major variance / minor variance) (1 for round shapes).
    """
    c = xy - xy.mean(axis=0)
    cov = c.T @ c / max(1, len(c) - 1)
    vals, vecs = np.linalg.eigh(cov)
    major = vecs[:, 1]
    elongation = math.sqrt(max(vals[1], 1e-12) / max(vals[0], 1e-12))
    return math.atan2(major[1], major[0]), elongation
