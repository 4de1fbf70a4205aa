"""What one match is asked with: an image and its object masks per side, checked, then cut into crops.

Every check fails with one line naming the argument and what is wrong with it (a
:class:`~objm.errors.DataError`), so the Python API, ``objm match`` and ``objm serve`` (as a
400 body) give the same message: ``goal_masks[2] is empty (no True pixel) …``,
``current_rgb has dtype float64 …``, ``goal_masks[1] is 60×80 (H×W) but goal_rgb is 480×640``.

Crops are cut with :func:`objm.method.cropping.crop_from_mask` and the crop settings of the
folder dataset (``dataset.padding``, ``dataset.background``, ``dataset.square``,
``dataset.min_area``), so one pair matched here and the same pair run as ``dataset=folder`` see
the very same pixels. A mask with fewer than ``min_area`` pixels is *skipped* (too occluded to
match; the folder dataset leaves such an object out of its image too): it takes no part in the
matching and is reported as skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from objm.errors import DataError
from objm.types import Crop

__all__ = ["CropSettings", "MAX_OBJECTS", "check_image", "check_masks", "check_labels", "cut_crops"]

#: The most masks one image may come with (bounds the work and memory of one request).
MAX_OBJECTS = 512


@dataclass(frozen=True)
class CropSettings:
    """How objects are cut out of an image (the folder dataset's options; see the module docstring).

    Attributes:
        padding: fraction of the object box's longer side added on every side.
        background: ``"keep"`` or an RGB fill of the non-object pixels.
        square: pad the box to a square first.
        min_area: masks with fewer pixels are skipped.
    """

    padding: float = 0.1
    background: str | tuple[int, int, int] = "keep"
    square: bool = False
    min_area: int = 64

    @classmethod
    def from_config(cls, node: Any) -> "CropSettings":
        """The settings of a ``dataset`` config node (validated: one-line :class:`ConfigError`)."""
        from objm.method.cropping import check_crop_options

        square = node.get("square", False)
        padding, background, min_area = check_crop_options(
            padding=node.get("padding", 0.1), background=node.get("background", "keep"),
            min_area=node.get("min_area", 64), square=square)
        return cls(padding=padding, background=background, square=bool(square), min_area=int(min_area or 1))

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (``GET /config``, ``matches.json``)."""
        bg = self.background if isinstance(self.background, str) else list(self.background)
        return {"padding": self.padding, "background": bg, "square": self.square, "min_area": self.min_area}


def _hw(shape: Sequence[int]) -> str:
    return f"{shape[0]}×{shape[1]}"


def check_image(name: str, image: Any) -> np.ndarray:
    """``image`` as an H×W×3 uint8 RGB array, or a one-line error naming ``name``.

    Raises:
        DataError: not a numpy array, another dtype, not three channels, empty, or more pixels
            than ``OBJM_MAX_IMAGE_PIXELS`` allows.
    """
    from objm.io.images import MAX_PIXELS_ENV, max_image_pixels

    if not isinstance(image, np.ndarray):
        raise DataError(f"{name} must be a numpy array (H×W×3 uint8 RGB), got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise DataError(f"{name} has dtype {image.dtype}; expected uint8 RGB (0–255)"
                        + (": scale 0–1 floats with (image * 255).round().astype(np.uint8)"
                           if image.dtype.kind == "f" else ""))
    if image.ndim != 3 or image.shape[2] != 3:
        grey = image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1)
        raise DataError(f"{name} has shape {tuple(image.shape)}; expected H×W×3 RGB"
                        + (" (a greyscale image: objm needs colour)" if grey else
                           " (drop an alpha channel with image[..., :3])" if image.ndim == 3 and image.shape[2] == 4
                           else ""))
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise DataError(f"{name} is empty ({_hw(image.shape)} pixels)")
    limit = max_image_pixels()
    if image.shape[0] * image.shape[1] > limit:
        raise DataError(f"{name} is {image.shape[1]}×{image.shape[0]} pixels, more than the limit of {limit:,}",
                        hint=f"raise it with {MAX_PIXELS_ENV}=…")
    return np.ascontiguousarray(image)


def check_masks(name: str, masks: Any, shape: Sequence[int], image_name: str = "the image") -> list[np.ndarray]:
    """``masks`` as a list of H×W bool arrays, one per object, each fitting an image of ``shape``.

    Args:
        name: the argument's name in errors (``goal_masks``).
        masks: a list (or tuple) of H×W bool arrays, or one N×H×W bool array.
        shape: the image's shape (its H, W come first).
        image_name: the image's argument name in errors (``goal_rgb``).

    Raises:
        DataError: naming the argument (and the mask's index) and what is wrong: not masks, a
            single H×W array, another dtype, another size than the image, an empty mask, too many.
    """
    if masks is None:
        raise DataError(f"{name} is missing: pass one H×W bool mask per object")
    if isinstance(masks, np.ndarray):
        if masks.ndim == 2:
            raise DataError(f"{name} is one {_hw(masks.shape)} array; pass a list of H×W masks or an N×H×W array "
                            "(one mask per object): [mask] for a single object")
        if masks.ndim != 3:
            raise DataError(f"{name} has shape {tuple(masks.shape)}; expected N×H×W (one H×W mask per object)")
        items = list(masks)
    elif isinstance(masks, (list, tuple)):
        items = list(masks)
    else:
        raise DataError(f"{name} must be a list of H×W bool arrays or an N×H×W bool array, "
                        f"got {type(masks).__name__}")
    if len(items) > MAX_OBJECTS:
        raise DataError(f"{name} holds {len(items)} masks; at most {MAX_OBJECTS} objects per image")
    out = []
    for i, m in enumerate(items):
        where = f"{name}[{i}]"
        if not isinstance(m, np.ndarray):
            raise DataError(f"{where} must be a numpy H×W bool array, got {type(m).__name__}")
        if m.dtype != np.bool_:
            raise DataError(f"{where} has dtype {m.dtype}; expected bool: pass mask > 0 (non-zero = object)")
        if m.ndim != 2:
            raise DataError(f"{where} has shape {tuple(m.shape)}; expected H×W")
        if tuple(m.shape) != tuple(shape[:2]):
            raise DataError(f"{where} is {_hw(m.shape)} (H×W) but {image_name} is {_hw(shape)}: "
                            "a mask must have its image's size")
        if not m.any():
            raise DataError(f"{where} is empty (no True pixel): drop it, or check the segmentation")
        out.append(np.ascontiguousarray(m))
    return out


def check_labels(labels: Any, name: str = "labels") -> list[str] | None:
    """The label vocabulary: a list of distinct non-empty names (None: none given).

    Raises:
        DataError: not a list of strings, an empty name, or a name given twice.
    """
    if labels is None:
        return None
    if isinstance(labels, str) or not isinstance(labels, (list, tuple)):
        raise DataError(f"{name} must be a list of class names such as ['mug', 'bowl'], got {labels!r}"[:300])
    out: list[str] = []
    for i, label in enumerate(labels):
        if not isinstance(label, str) or not label.strip():
            raise DataError(f"{name}[{i}] must be a non-empty class name, got {label!r}"[:300])
        if label.strip() in out:
            raise DataError(f"{name} names {label.strip()!r} twice; keep one")
        out.append(label.strip())
    return out


def cut_crops(side: str, image: np.ndarray, masks: Sequence[np.ndarray], settings: CropSettings) -> list[Crop | None]:
    """One crop per mask (None where the mask has fewer than ``settings.min_area`` pixels).

    Crop keys are ``deploy:<side>/<index>@<content hash>``: unique in a request, and the
    embedding cache (which keys on the key and the pixels) serves a crop seen before.
    """
    import hashlib

    from objm.method.cropping import crop_from_mask

    out: list[Crop | None] = []
    for i, mask in enumerate(masks):
        if int(mask.sum()) < settings.min_area:
            out.append(None)
            continue
        crop = crop_from_mask(image, mask, key=f"deploy:{side}/{i}", padding=settings.padding,
                              background=settings.background, min_area=settings.min_area, square=settings.square)
        h = hashlib.blake2b(f"{crop.image.shape}|".encode(), digest_size=8)
        h.update(crop.image.tobytes())
        h.update(np.packbits(crop.mask).tobytes())
        out.append(Crop(image=crop.image, mask=crop.mask, label=None, instance=None,
                        key=f"deploy:{side}/{i}@{h.hexdigest()}", box=crop.box))
    return out
