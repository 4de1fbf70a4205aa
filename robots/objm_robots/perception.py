"""From an overhead RGB-D image to object regions: segment, annotate, locate, track.

- :func:`segment_masks` runs any segmenter and returns full-image masks (a
  :class:`~objm.protocols.MaskSegmenter`, as every built-in one is, gives them directly; for
  one that only returns crops, each crop's mask is put back where its ``Crop.box`` says it
  was cut).
- :func:`annotate` gives each mask the ground truth of the object under most of it
  (for scoring matches, and for matchers that need labels, e.g. CLIP-SemFeat-N).
- :func:`locate` turns a mask into a world position and axis through depth and the camera.
- :func:`associate` follows objects from one image to the next.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from objm.errors import DataError
from objm.method.cropping import paste_mask
from objm.protocols import MaskSegmenter, accepts_keyword
from objm.types import Crop
from objm_robots.grasping import mask_points, principal_axes

__all__ = ["Located", "segment_masks", "annotate", "label_crops", "locate", "associate"]


@dataclass(frozen=True)
class Located:
    """A mask's place in the world.

    Attributes:
        xy: world (x, y) of the centre of its visible surface's box along its principal axes.
        axis_yaw: direction of its major axis (radians).
        elongation: ratio of the principal spreads (1 = round; the axis means little below ~1.3).
    """

    xy: tuple[float, float]
    axis_yaw: float
    elongation: float


def segment_masks(segmenter: Any, rgb: np.ndarray, depth: np.ndarray, camera: Any,
                  seg: np.ndarray | None = None) -> list[np.ndarray]:
    """Full-image masks from any segmenter.

    Args:
        segmenter: an ``objm.segmenters`` plugin: its ``masks`` where it is a
            :class:`~objm.protocols.MaskSegmenter`, else its crops' masks put back at their
            ``Crop.box`` (:func:`objm.method.cropping.paste_mask`).
        rgb: H×W×3 image.
        depth: H×W metric depth.
        camera: the camera.
        seg: the simulator's segmentation buffer as object indices, passed to segmenters
            that take a ``seg`` keyword (``sim_ground_truth``).

    Returns:
        H×W bool masks.

    Raises:
        DataError: a crop-only segmenter's crop has no box (or one outside the image).
    """
    has_masks = isinstance(segmenter, MaskSegmenter)
    target = segmenter.masks if has_masks else segmenter.segment
    kwargs = {"seg": seg} if seg is not None and accepts_keyword(target, "seg", var_keyword=True) else {}
    out = target(rgb, depth, camera, **kwargs)
    if has_masks:
        return [np.asarray(m, dtype=bool) for m in out]
    return [_crop_mask(segmenter, c, rgb.shape) for c in out]


def _crop_mask(segmenter: Any, crop: Crop, shape: tuple[int, ...]) -> np.ndarray:
    """The full-image mask of a crop-only segmenter's crop, from its box."""
    if crop.box is None:
        raise DataError(f"segmenter {type(segmenter).__name__} returned crop {crop.key!r} without a box, so the "
                        "robot cannot tell where the object is: set Crop.box (objm.method.cropping.crop_from_mask "
                        "does) or give the segmenter a masks(rgb, depth, camera) method")
    return paste_mask(crop, shape)


def annotate(masks: Sequence[np.ndarray], object_seg: np.ndarray, min_fraction: float = 0.5) -> list[int]:
    """The ground-truth object under each mask.

    Args:
        masks: H×W bool masks.
        object_seg: H×W object indices (-1 = no object).
        min_fraction: the object must cover at least this fraction of the mask.

    Returns:
        Per mask, the object index, or -1 (a spurious segment).
    """
    out = []
    for m in masks:
        ids = object_seg[m]
        ids = ids[ids >= 0]
        if len(ids) == 0:
            out.append(-1)
            continue
        vals, counts = np.unique(ids, return_counts=True)
        best = int(np.argmax(counts))
        out.append(int(vals[best]) if counts[best] >= min_fraction * m.sum() else -1)
    return out


def label_crops(crops: Sequence[Crop], truth: Sequence[int], labels: Sequence[str], instances: Sequence[str],
                side: str) -> list[Crop]:
    """Crops carrying the ground truth of their objects.

    A spurious segment (truth -1) gets no label and an instance id that matches nothing,
    so it never counts as a correct match.

    Args:
        crops: the crops, in mask order.
        truth: per crop, the object index or -1 (from :func:`annotate`).
        labels: class of each object.
        instances: instance id of each object.
        side: ``goal`` or ``current`` (spurious ids name it).

    Returns:
        New crops with ``label`` and ``instance`` set.
    """
    out = []
    for k, (c, t) in enumerate(zip(crops, truth)):
        if t >= 0:
            out.append(dataclasses.replace(c, label=labels[t], instance=instances[t]))
        else:
            out.append(dataclasses.replace(c, label=None, instance=f"spurious:{side}/{k}"))
    return out


def locate(depth: np.ndarray, mask: np.ndarray, camera: Any) -> Located:
    """Where a mask's object is in the world.

    Args:
        depth: H×W metric depth.
        mask: H×W bool.
        camera: the camera.

    Returns:
        The :class:`Located` (the centre of the visible surface's box along its principal axes).
    """
    pts = mask_points(depth, mask, camera)
    if len(pts) < 3:
        v, u = np.nonzero(mask)
        pts = camera.pixel_to_world(u, v, depth[v, u])
    xy = pts[:, :2]
    yaw, elong = principal_axes(xy) if len(xy) >= 3 else (0.0, 1.0)
    major = np.array([math.cos(yaw), math.sin(yaw)])
    minor = np.array([-major[1], major[0]])
    a, b = xy @ major, xy @ minor
    centre = major * (a.max() + a.min()) / 2 + minor * (b.max() + b.min()) / 2
    return Located(xy=(float(centre[0]), float(centre[1])), axis_yaw=yaw, elongation=elong)


def associate(predicted: Sequence[tuple[float, float]], observed: Sequence[tuple[float, float]],
              max_distance: float = 0.06) -> list[int]:
    """Which observed region is each tracked object now (nearest, one-to-one).

    Args:
        predicted: where each tracked object is expected (world x, y).
        observed: where each newly segmented region is.
        max_distance: farther pairs are not associated (metres).

    Returns:
        Per tracked object, the observed index or -1 (lost).
    """
    out = [-1] * len(predicted)
    if not predicted or not observed:
        return out
    cost = np.linalg.norm(np.asarray(predicted)[:, None, :] - np.asarray(observed)[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(np.minimum(cost, 10 * max_distance))
    for r, c in zip(rows, cols):
        if cost[r, c] <= max_distance:
            out[int(r)] = int(c)
    return out
