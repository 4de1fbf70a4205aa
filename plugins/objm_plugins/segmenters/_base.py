"""What the built-in segmenters share: full-image masks first, crops cut from them."""

from __future__ import annotations

import hashlib
from typing import Any, Sequence

import numpy as np

from objm.method.cropping import crop_from_mask
from objm.errors import ConfigError
from objm.types import Crop

__all__ = ["MaskSegmenter", "centroid_order"]


class MaskSegmenter:
    """A segmenter that finds full-image instance masks; :meth:`segment` crops them.

    Args:
        min_area: masks with fewer pixels are dropped.
        padding: crop padding, a fraction of the box's longer side.
        background: ``keep`` or an RGB triple painted outside the mask in each crop.
    """

    #: The entry-point name (crop keys start with it).
    name = "segmenter"

    def __init__(self, min_area: int = 64, padding: float = 0.1, background: str | Sequence[int] = "keep") -> None:
        if isinstance(min_area, bool) or not isinstance(min_area, int) or min_area < 1:
            raise ConfigError(f"segmenter.min_area={min_area!r} must be an integer >= 1 (pixels)")
        if isinstance(padding, bool) or not isinstance(padding, (int, float)) or padding < 0:
            raise ConfigError(f"segmenter.padding={padding!r} must be a number >= 0")
        if not (background == "keep" or (not isinstance(background, str) and len(list(background)) == 3)):
            raise ConfigError(f"segmenter.background={background!r} must be 'keep' or an RGB triple such as [0, 0, 0]")
        self.min_area, self.padding = int(min_area), float(padding)
        self.background = background if background == "keep" else [int(v) for v in background]

    def masks(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None,
              **kwargs: Any) -> list[np.ndarray]:
        """Full-image instance masks (H×W bool), one per object found."""
        raise NotImplementedError

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None,
                **kwargs: Any) -> list[Crop]:
        """Crops of the objects found (the segmenter contract).

        Args:
            rgb: H×W×3 uint8 image.
            depth: H×W metric depth, where the segmenter uses it.
            camera: the :class:`~objm_robots.world.Camera`, where it uses one.
            **kwargs: segmenter-specific inputs (e.g. ``seg`` for ``sim_ground_truth``).

        Returns:
            One :class:`~objm.types.Crop` per mask, keys ``<name>:<image digest>/<k>``, each
            with its ``box`` in ``rgb`` (so a crop's full-image mask is
            :func:`objm.method.cropping.paste_mask`).
        """
        return self.crops(rgb, self.masks(rgb, depth, camera, **kwargs))

    def crops(self, rgb: np.ndarray, masks: Sequence[np.ndarray]) -> list[Crop]:
        """Cut crops for given masks (keys from the image's content, so they are stable; boxes set)."""
        tag = hashlib.sha256(np.ascontiguousarray(rgb).tobytes()).hexdigest()[:16]
        return [crop_from_mask(rgb, m, key=f"{self.name}:{tag}/{k}", padding=self.padding,
                               background=self.background, min_area=1) for k, m in enumerate(masks)]


def centroid_order(mask: np.ndarray) -> tuple[float, float]:
    """Sort key of a mask: its centroid's row, then column (top to bottom, left to right)."""
    v, u = np.nonzero(mask)
    return float(v.mean()), float(u.mean())
