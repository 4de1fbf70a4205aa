"""Top-down antipodal grasps from a depth image and an object's mask (no learning).

The object's visible surface is back-projected through the camera model; in the table
plane its principal axes give the grasp: the fingers close along the minor axis (the
narrowest way across, where the two contacts face each other), centred on the box the
points span along those axes, opened a margin wider than the object is across, at a
height below the object's top that the finger pads can reach without touching the
table. Candidate yaws around the principal one, and grasp points off the middle of long
objects, are tried when the hand would land on a neighbour (anything in a finger's
footprint higher than the finger tips, or under the palm higher than the palm).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from objm_robots.panda.gripper import MAX_WIDTH
from objm_robots.world import Camera

__all__ = ["Grasp", "antipodal_grasp", "mask_points", "principal_axes", "table_height"]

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


def antipodal_grasp(
    depth: np.ndarray,
    mask: np.ndarray,
    camera: Camera,
    *,
    table_z: float | None = None,
    margin: float = 0.01,
    max_opening: float = MAX_WIDTH,
    pad_depth: float = 0.035,
    clearance: float = 0.004,
    candidates: int = 12,
) -> Grasp | None:
    """The top-down antipodal grasp of the object under ``mask``.

    Args:
        depth: H×W metric depth of the overhead camera.
        mask: the object's H×W bool mask in that image.
        camera: the camera.
        table_z: height of the surface it stands on; ``None`` measures it around the mask.
        margin: opening beyond the object's width on each side (metres).
        max_opening: the gripper's widest opening.
        pad_depth: how far below the object's top the pads' centre may go (metres).
        clearance: least gap between the finger tips and the table.
        candidates: yaws tried (evenly over a half turn, the principal one first).

    Returns:
        The :class:`Grasp`, or ``None`` when the object is wider than the gripper opens
        every way across, or its mask holds too few points.
    """
    core = mask_points(depth, mask, camera)
    if len(core) < 5:
        return None
    z0 = table_height(depth, mask, camera) if table_z is None else float(table_z)
    # The top from the mask's core (edge pixels may mix in the table's depth) ...
    top = float(np.percentile(core[:, 2], 95))
    height = top - z0
    # ... the extent from every mask pixel that stands on the object (eroding would make it
    # look a pixel narrower on each side, and the fingers would close too early).
    pts = mask_points(depth, mask, camera, erode=0)
    pts = pts[pts[:, 2] > z0 + 0.002] if (pts[:, 2] > z0 + 0.002).sum() >= 5 else core
    xy = pts[:, :2]
    major, elongation = principal_axes(xy)
    # The pads' centre half-way down the object (a ball's widest girth), at most pad_depth
    # below its top, and never so low that the finger tips hit the table.
    z = max(top - min(max(0.5 * height, 0.01), pad_depth), z0 + FINGER_TIP_BELOW + clearance)
    best: tuple[float, Grasp] | None = None
    for k in range(candidates):
        # The principal closing direction (the minor axis) first, then alternately either side of it.
        step = (k + 1) // 2 * (1 if k % 2 else -1)
        yaw = major + math.pi / 2 + step * math.pi / candidates
        across = np.array([math.cos(yaw), math.sin(yaw)])
        along = np.array([-across[1], across[0]])
        a, b = xy @ across, xy @ along
        width = float(a.max() - a.min())
        opening = width + 2 * margin
        if opening > max_opening:
            opening = max_opening
            if width > max_opening - 0.004:
                continue  # it would not fit between the pads
        middle = across * (a.max() + a.min()) / 2 + along * (b.max() + b.min()) / 2
        # Along a long object the fingers may also close off its middle, away from a neighbour.
        reach = max(0.0, (b.max() - b.min()) / 2 - FINGER_HALF_WIDTH - 0.005)
        for shift in (0.0, 0.015, -0.015, 0.03, -0.03):
            if abs(shift) > reach:
                continue
            centre = middle + shift * along
            clear = _hand_clear(depth, camera, mask, centre, across, along, opening, z)
            grasp = Grasp(position=(float(centre[0]), float(centre[1]), float(z)), yaw=_wrap(yaw),
                          opening=opening, width=width, height=height, elongation=elongation,
                          axis_yaw=_wrap(major), clear=clear)
            # Clear of neighbours first, then the narrowest way across (most antipodal), then
            # the principal direction and the object's middle.
            score = (0.0 if clear else 1.0) + width + 1e-4 * k + 1e-3 * abs(shift)
            if best is None or score < best[0]:
                best = (score, grasp)
            if clear:
                break
        if best is not None and best[1].clear and k == 0:
            break
    return best[1] if best is not None and best[1].finite() else None


def _hand_clear(depth: np.ndarray, camera: Camera, mask: np.ndarray, centre: np.ndarray, across: np.ndarray,
                along: np.ndarray, opening: float, z: float) -> bool:
    """Whether the fingers' and the palm's footprints are free of anything that would stop them."""
    tip = z - FINGER_TIP_BELOW
    boxes = []
    for side in (-1.0, 1.0):  # each finger, from its pad outwards, down to its tip
        inner = opening / 2
        boxes.append((centre + side * (inner + FINGER_OUTER / 2) * across, FINGER_OUTER / 2, FINGER_HALF_WIDTH, tip))
    # The palm, over everything but the object itself.
    boxes.append((centre, PALM_HALF_LENGTH, PALM_HALF_WIDTH, z + PALM_ABOVE))
    for middle, half_across, half_along, floor in boxes:
        corners = [middle + da * across + db * along for da in (-half_across, half_across)
                   for db in (-half_along, half_along)]
        if _higher_than(depth, camera, mask, corners, floor + 0.003):
            return False
    return True


def _higher_than(depth: np.ndarray, camera: Camera, mask: np.ndarray, corners: list[np.ndarray],
                 floor: float) -> bool:
    """Whether anything but the object stands above ``floor`` inside the table-plane box ``corners``."""
    h, w = depth.shape
    uv, _ = camera.project(np.array([[c[0], c[1], floor] for c in corners]))
    foot = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(foot, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    sel = (foot > 0) & ~cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if not sel.any():
        return False
    v, u = np.nonzero(sel)
    return bool((camera.pixel_to_world(u, v, depth[v, u])[:, 2] > floor).any())


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
