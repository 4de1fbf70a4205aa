"""Camera files of the published APC "Shelf & Tote" format (see objm_datasets/apc_format.py).

- :func:`shelf_poses`: the 15 views of the toolbox's sample shelf scene (3×5 snake grid);
- :func:`tote_poses`: the 18 views of its tote calibration (six sweeps of three);
- :func:`write_cam_info`: ``cam.info.txt`` with tab-separated %15.8e matrices.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def _pose(centre, forward):
    f = np.asarray(forward, float) / np.linalg.norm(forward)
    ref = np.array([0.0, 0.0, 1.0]) if abs(f[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(f, ref)
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, np.cross(f, right), f, centre
    return pose


def shelf_poses():
    """15 views: 3 rows × 5 columns, row by row in alternating direction (the sample scene's sweep)."""
    poses = []
    for k in range(15):
        r = k // 5
        c = k % 5 if r % 2 == 0 else 4 - k % 5
        yaw, pitch = math.radians(25 - 12.5 * c), math.radians(10 * r)
        forward = (math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch))
        poses.append(_pose((1.15, -0.15 + 0.075 * c, 1.156 + 0.061 * r), forward))
    return poses


def tote_poses():
    """18 views: six sweeps of three (positions and tilts of the toolbox's tote calibration)."""
    groups = [(0.0, 0.0, 0), (0.41, 0.19, 46), (0.26, 0.0, 0), (0.67, 0.19, 46), (0.22, 0.09, -31), (0.58, 0.02, 5)]
    poses = []
    for y, z, tilt in groups:
        for k in range(3):
            yaw, t = math.radians(-15 * k), math.radians(tilt)
            forward = (math.sin(yaw), -math.sin(t) * math.cos(yaw), -math.cos(t) * math.cos(yaw))
            poses.append(_pose((0.095 * k, y, z + 0.03 * k), forward))
    return poses


def _matrix(rows) -> str:
    """Rows of tab-separated %15.8e values, as in cam.info.txt."""
    return "".join("".join(f"{v:15.8e}\t " for v in row).rstrip(" ") + "\n" for row in rows)


def write_cam_info(folder: Path, env: str, bin_id: str | None, objects: list[str], poses) -> None:
    """``folder/cam.info.txt`` as the toolbox writes it: header, intrinsics, extrinsics, one pose per frame."""
    listed = ",".join(json.dumps(o) for o in objects)
    text = f"# Environment: {env}\n# Bin ID: {bin_id or 'N/A'}\n# Objects: [{listed}]\n"
    text += "\n# Color camera intrinsic matrix\n" + _matrix([[615.2, 0, 298.4], [0, 615.2, 247.5], [0, 0, 1]])
    text += "\n# Depth camera intrinsic matrix\n" + _matrix([[477.6, 0, 314.2], [0, 477.6, 245.9], [0, 0, 1]])
    text += "\n# Depth-to-color camera extrinsic matrix\n" + _matrix(np.eye(4))
    text += "\n# Bin-to-world transformation matrix\n" + _matrix(np.eye(4))
    for k, pose in enumerate(poses):
        text += f"\n# Camera-to-world extrinsic matrix (camera pose) for frame-{k:06d}\n" + _matrix(pose)
    (folder / "cam.info.txt").write_text(text)
