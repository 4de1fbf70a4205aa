"""A depth image and its camera, for segmenters that need them (``segmenter=depth_tabletop``).

A real RGB-D camera gives a depth image and its intrinsics; a segmenter such as
``depth_tabletop`` back-projects the depth (``camera.point_cloud(depth)``), fits the table
plane and keeps what stands on it. :class:`PinholeCamera` is that camera in its own frame
(OpenCV: x right, y down, z forward; the eye at the origin), so no extrinsics are needed:
heights are measured from the fitted plane, whatever the camera's pose.

Camera file (YAML, read strictly: a duplicate key is an error)::

    fx: 615.0          # focal lengths and principal point in pixels
    fy: 615.0
    cx: 320.0
    cy: 240.0
    depth_scale: 0.001 # metres per unit of a 16-bit depth PNG (default 0.001: millimetres)
    far: 10.0          # optional: depth at or beyond this (metres) is no reading

(``K: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` may stand for the four numbers.) Depth files
are 16-bit PNGs (the folder dataset's ``depth.png``: millimetres) or ``.npy`` arrays of
metres; zero, negative and non-finite values are "no reading".
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from objm.errors import DataError

__all__ = ["PinholeCamera", "read_camera", "read_depth", "NO_READING"]

#: The depth (metres) a pixel without a reading gets: beyond every camera's ``far``.
NO_READING = 1.0e4


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera in its own frame (see the module docstring).

    Attributes:
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels.
        far: depth at or beyond this (metres) counts as no reading.
        depth_scale: metres per unit of a 16-bit depth PNG.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    far: float = NO_READING
    depth_scale: float = 0.001

    @property
    def eye(self) -> tuple[float, float, float]:
        """The camera centre: the origin of its own frame."""
        return (0.0, 0.0, 0.0)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the standard name of the intrinsics matrix
        """3×3 intrinsics."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def point_cloud(self, depth: np.ndarray) -> np.ndarray:
        """H×W×3 points (metres, camera frame) of a depth image along the optical axis."""
        d = np.asarray(depth, dtype=np.float64)
        v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]]
        return np.stack([(u - self.cx) / self.fx * d, (v - self.cy) / self.fy * d, d], axis=-1)

    def clean(self, depth: np.ndarray) -> np.ndarray:
        """``depth`` (metres) with every pixel without a reading set beyond ``far``."""
        d = np.asarray(depth, dtype=np.float64).copy()
        bad = ~np.isfinite(d) | (d <= 0) | (d >= self.far)
        d[bad] = max(NO_READING, self.far * 2)
        return d


def _number(data: dict[str, Any], key: str, path: Path, positive: bool = True) -> float:
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (positive and value <= 0):
        raise DataError(f"{path}: {key} must be a {'positive ' if positive else ''}number, got {value!r}",
                        hint="see objm match --help (fx, fy, cx, cy in pixels)")
    return float(value)


def read_camera(path: str | os.PathLike) -> PinholeCamera:
    """A :class:`PinholeCamera` from a camera file (the module docstring's format).

    Raises:
        DataError: a missing file, a duplicate key, a missing or non-numeric value (naming the file).
    """
    from objm.io.strict_yaml import load_yaml

    path = Path(path)
    if not path.is_file():
        raise DataError(f"camera file {path} does not exist", hint="write fx, fy, cx, cy (pixels) into a YAML file")
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a mapping with fx, fy, cx, cy (pixels)")
    if "K" in data:
        k = np.asarray(data["K"], dtype=object)
        if k.shape != (3, 3):
            raise DataError(f"{path}: K must be a 3×3 matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
        data = {**data, "fx": k[0][0], "fy": k[1][1], "cx": k[0][2], "cy": k[1][2]}
    known = {"fx", "fy", "cx", "cy", "K", "depth_scale", "far"}
    extra = sorted(set(map(str, data)) - known)
    if extra:
        raise DataError(f"{path}: unknown key {extra[0]!r}; a camera file holds {', '.join(sorted(known))}")
    far = _number(data, "far", path) if data.get("far") is not None else NO_READING
    scale = _number(data, "depth_scale", path) if data.get("depth_scale") is not None else 0.001
    return PinholeCamera(fx=_number(data, "fx", path), fy=_number(data, "fy", path),
                         cx=_number(data, "cx", path, positive=False), cy=_number(data, "cy", path, positive=False),
                         far=far, depth_scale=scale)


def read_depth(path: str | os.PathLike, camera: PinholeCamera, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A depth image in metres (pixels without a reading beyond ``camera.far``).

    Args:
        path: a 16-bit PNG (units of ``camera.depth_scale``) or a ``.npy`` float array (metres).
        camera: its camera.
        shape: the colour image's shape, which the depth must match (H, W first).

    Raises:
        DataError: missing, unreadable, 8-bit or colour, or of another size (naming the file).
    """
    import cv2

    from objm.io.images import read_image

    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise DataError(f"cannot read depth {path}: {exc}") from exc
        if depth.ndim != 2 or depth.dtype.kind not in "fiu":
            raise DataError(f"depth {path} must be an H×W array of metres, got shape {depth.shape} {depth.dtype}")
        metres = depth.astype(np.float64)
    else:
        raw = read_image(path, cv2.IMREAD_UNCHANGED)
        if raw.ndim != 2 or raw.dtype != np.uint16:
            raise DataError(f"depth {path} must be a single-channel 16-bit PNG (units of depth_scale, default "
                            f"millimetres), got {raw.dtype} with {1 if raw.ndim == 2 else raw.shape[2]} channel(s)")
        metres = raw.astype(np.float64) * camera.depth_scale
    if shape is not None and metres.shape != tuple(shape[:2]):
        raise DataError(f"depth {path} is {metres.shape[1]}×{metres.shape[0]} but its colour image is "
                        f"{shape[1]}×{shape[0]}: they must be registered (same size)")
    return camera.clean(metres)
