"""Cutting object crops out of an image with an instance mask.

Crop geometry (the paper is silent on it): the mask's bounding box grown by
``padding`` (10 % of its longer side by default) on every side. Every image model then
applies its own evaluation transform, which for CLIP (shorter side to 224) and the
ImageNet CNNs (shorter side to 256) resizes and then centre-crops 224×224: of an
elongated object's box (a fork, a marker) only the middle square survives. ``square=True`` pads the box to a square
around its centre first (image pixels where the image has them, else ``background``'s
fill or black), so the centre crop keeps the whole object. The default is ``False``
(objm's behaviour before the option; every dataset exposes it as ``dataset.square``).
"""

from __future__ import annotations

import numpy as np

from objm.errors import DataError
from objm.types import Crop

__all__ = ["crop_from_mask", "mask_bbox", "check_crop_options", "square_window", "paste_mask"]

#: Fill of square-padding pixels beyond the image when ``background`` is ``"keep"``.
OUTSIDE_FILL = (0, 0, 0)


def check_crop_options(*, padding: float, background: str | list[int] | tuple[int, int, int],
                       min_area: int | None = None, square: bool | None = None
                       ) -> tuple[float, str | tuple[int, int, int], int | None]:
    """Validate a dataset's crop settings (its config), before any work.

    Args:
        padding: fraction of the object box's longer side added around it (>= 0).
        background: ``"keep"`` or an RGB fill triple with values in 0..255.
        min_area: least number of visible object pixels (>= 1); None skips the check
            (a dataset whose area filter means something else checks its own).
        square: pad the box to a square (``dataset.square``): must be a boolean; None
            skips the check (a dataset without the option).

    Returns:
        ``(padding, background, min_area)`` normalised (float, "keep" or a tuple, int).

    Raises:
        ConfigError: naming the bad value and what is allowed.
    """
    from objm.errors import ConfigError

    if square is not None and not isinstance(square, bool):
        raise ConfigError(f"square={square!r} must be true or false (pad the crop box to a square)")

    if min_area is not None and (isinstance(min_area, bool) or not isinstance(min_area, int) or min_area < 1):
        raise ConfigError(f"min_area={min_area!r} must be an integer >= 1 (pixels)")
    if isinstance(padding, bool) or not isinstance(padding, (int, float)) or padding < 0:
        raise ConfigError(f"padding={padding!r} must be >= 0 (a fraction of the object box)")
    if isinstance(background, str):
        if background != "keep":
            raise ConfigError(f"background={background!r} must be 'keep' or an RGB triple such as [0, 0, 0]")
        fill: str | tuple[int, int, int] = "keep"
    else:
        values = list(background)
        if len(values) != 3 or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255
                                       for v in values):
            raise ConfigError(f"background={background!r} must be 'keep' or an RGB triple such as [0, 0, 0]")
        fill = (values[0], values[1], values[2])
    return float(padding), fill, min_area


def mask_bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    """Tight bounding box of a boolean mask.

    Args:
        mask: H×W boolean (or 0/1) array.

    Returns:
        ``(y0, x0, y1, x1)`` with exclusive ends, so ``mask[y0:y1, x0:x1]`` holds every
        object pixel.

    Raises:
        DataError: if the mask holds no pixel.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise DataError("empty mask: the object has no pixels")
    return int(rows[0]), int(cols[0]), int(rows[-1]) + 1, int(cols[-1]) + 1


def square_window(start: int, stop: int, side: int, size: int) -> tuple[int, int]:
    """A window of length ``side`` on an axis of ``size`` pixels that holds ``[start, stop)``.

    Centred on ``[start, stop)``, then shifted to lie inside ``0..size`` where it fits
    (real pixels rather than fill); where ``side > size`` it is centred on the axis and
    reaches past both ends (the caller fills what lies outside).

    Args:
        start: first pixel of the box on this axis.
        stop: one past its last pixel.
        side: the window's length (>= ``stop - start``).
        size: the axis length of the image.

    Returns:
        ``(lo, hi)`` with ``hi - lo == side``; may be negative / past ``size`` only when
        ``side > size``.
    """
    if side > size:
        lo = -((side - size) // 2)
        return lo, lo + side
    lo = (start + stop - side) // 2
    lo = min(max(lo, 0), size - side)
    return lo, lo + side


def crop_from_mask(
    image: np.ndarray,
    mask: np.ndarray,
    *,
    key: str,
    label: str | None = None,
    instance: str | None = None,
    padding: float = 0.1,
    background: str | tuple[int, int, int] | list[int] = "keep",
    min_area: int = 1,
    square: bool = False,
) -> Crop:
    """Cut one object out of an image.

    The crop is the mask's bounding box grown by ``padding`` (a fraction of the box's
    longer side, on every side) and clipped to the image. With ``square=True`` the grown
    box is made a square of its longer side instead, centred on the object and shifted
    to stay inside the image where it fits (:func:`square_window`); pixels beyond the
    image (an object longer than the image's shorter side) are filled with
    ``background``'s RGB fill, or black with ``"keep"``, and are not object pixels.

    Args:
        image: H×W×3 uint8 RGB image.
        mask: H×W boolean instance mask of the object in ``image``.
        key: stable unique id of the crop (e.g. ``"sim:scene/12/obj/3"``).
        label: class name, where known.
        instance: instance id, where known.
        padding: fraction of the longer box side added around the box.
        background: ``"keep"`` leaves the pixels around the object as they are; an
            RGB triple (e.g. ``[0, 0, 0]``) fills every non-object pixel of the crop.
        min_area: the least number of object pixels; fewer raise :class:`DataError`.
        square: pad the box to a square, so that a model's resize-and-centre-crop keeps
            the whole object.

    Returns:
        The :class:`~objm.types.Crop`, its ``box`` the window cut from ``image``:
        ``(x0, y0, x1, y1)``, after padding, ends exclusive (a square window may reach past
        the image; see above). The box is not part of ``key``.

    Raises:
        DataError: on an empty or too-small mask, or mismatched shapes.
    """
    image = np.asarray(image)
    mask = np.asarray(mask).astype(bool, copy=False)
    if image.ndim != 3 or image.shape[2] != 3:
        raise DataError(f"crop {key!r}: image must be H×W×3 RGB, got shape {image.shape}")
    if mask.shape != image.shape[:2]:
        raise DataError(f"crop {key!r}: mask shape {mask.shape} does not match image {image.shape[:2]}")
    if padding < 0:
        raise DataError(f"crop {key!r}: padding must be >= 0, got {padding}")
    area = int(mask.sum())
    if area < max(1, min_area):
        raise DataError(
            f"crop {key!r}: mask has {area} pixel(s), fewer than min_area={max(1, min_area)}"
            + (" (empty mask)" if area == 0 else "")
        )
    y0, x0, y1, x1 = mask_bbox(mask)
    pad = int(round(padding * max(y1 - y0, x1 - x0)))
    h, w = mask.shape
    if square:
        side = max(y1 - y0, x1 - x0) + 2 * pad
        (wy0, wy1), (wx0, wx1) = square_window(y0, y1, side, h), square_window(x0, x1, side, w)
        fill = OUTSIDE_FILL if isinstance(background, str) else tuple(int(v) for v in background)
        crop_img = np.empty((side, side, 3), dtype=np.uint8)
        crop_img[:] = np.asarray(fill, dtype=np.int64).clip(0, 255).astype(np.uint8)
        crop_mask = np.zeros((side, side), dtype=bool)
        sy0, sy1, sx0, sx1 = max(0, wy0), min(h, wy1), max(0, wx0), min(w, wx1)
        crop_img[sy0 - wy0:sy1 - wy0, sx0 - wx0:sx1 - wx0] = image[sy0:sy1, sx0:sx1]
        crop_mask[sy0 - wy0:sy1 - wy0, sx0 - wx0:sx1 - wx0] = mask[sy0:sy1, sx0:sx1]
        box = (wx0, wy0, wx1, wy1)
    else:
        y0, x0, y1, x1 = max(0, y0 - pad), max(0, x0 - pad), min(h, y1 + pad), min(w, x1 + pad)
        crop_img = np.ascontiguousarray(image[y0:y1, x0:x1], dtype=np.uint8).copy()
        crop_mask = np.ascontiguousarray(mask[y0:y1, x0:x1]).copy()
        box = (x0, y0, x1, y1)
    if not (isinstance(background, str) and background == "keep"):
        if isinstance(background, str):
            raise DataError(f"crop {key!r}: background must be 'keep' or an RGB triple, got {background!r}")
        fill = np.asarray(list(background), dtype=np.int64)
        if fill.shape != (3,) or (fill < 0).any() or (fill > 255).any():
            raise DataError(f"crop {key!r}: background fill must be three values in 0..255, got {background!r}")
        crop_img[~crop_mask] = fill.astype(np.uint8)
    return Crop(image=crop_img, mask=crop_mask, label=label, instance=instance, key=key, box=box)


def paste_mask(crop: Crop, shape: tuple[int, ...]) -> np.ndarray:
    """The full-image mask of a crop: its ``mask`` put back at its ``box``.

    Args:
        crop: a crop whose ``box`` is set (:func:`crop_from_mask` sets it).
        shape: the source image's shape (H, W, ...).

    Returns:
        H×W bool; the part of a square window beyond the image is left out.

    Raises:
        DataError: when the crop has no box, or its box lies wholly outside the image.
    """
    if crop.box is None:
        raise DataError(f"crop {crop.key!r} has no box: where it was cut from its image is unknown")
    h, w = int(shape[0]), int(shape[1])
    x0, y0, x1, y1 = crop.box
    sx0, sy0, sx1, sy1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
    if sx0 >= sx1 or sy0 >= sy1:
        raise DataError(f"crop {crop.key!r}: box {crop.box} lies outside the {w}×{h} image")
    out = np.zeros((h, w), dtype=bool)
    out[sy0:sy1, sx0:sx1] = crop.mask[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0]
    return out
