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

import cv2
import numpy as np

from objm_robots.grasping.base import (FINGER_HALF_WIDTH, FINGER_OUTER, FINGER_TIP_BELOW, PALM_ABOVE,
                                       PALM_HALF_LENGTH, PALM_HALF_WIDTH, Grasp, mask_points, principal_axes,
                                       table_height)
from objm_robots.world import Camera

__all__ = ["antipodal_grasp"]

def antipodal_grasp(
    depth: np.ndarray,
    mask: np.ndarray,
    camera: Camera,
    *,
    max_width: float,
    table_z: float | None = None,
    margin: float = 0.01,
    pad_depth: float = 0.035,
    clearance: float = 0.004,
    candidates: int = 12,
) -> Grasp | None:
    """The top-down antipodal grasp of the object under ``mask``.

    Args:
        depth: H×W metric depth of the overhead camera.
        mask: the object's H×W bool mask in that image.
        camera: the camera.
        max_width: the gripper's widest opening (metres; the backend's, e.g. the Panda's
            :data:`~objm_robots.panda.gripper.MAX_WIDTH`).
        table_z: height of the surface it stands on; ``None`` measures it around the mask.
        margin: opening beyond the object's width on each side (metres).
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
        if opening > max_width:
            opening = max_width
            if width > max_width - 0.004:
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
