"""Shared helpers of the on-disk datasets (``apc``, ``folder``): image reading with errors that name the file.

A dataset turns an :class:`ImageFileError` into a :class:`~objm.types.ProblemFailure`
(the run records it in ``failures.jsonl`` and goes on), so the error carries the path.
Images are read by :func:`objm.io.images.read_image`, which refuses one whose header declares
more pixels than ``OBJM_MAX_IMAGE_PIXELS`` allows before decoding it.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path

import numpy as np

from objm.io.images import ImageFileError, read_image

__all__ = ["ImageFileError", "read_rgb", "read_raw", "crop_tag", "did_you_mean"]


def _imread(path: Path, flags: int) -> np.ndarray:
    # The core reader checks the header's pixel count before decoding (OBJM_MAX_IMAGE_PIXELS).
    return read_image(path, flags)


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read a colour image as H×W×3 uint8 RGB.

    Args:
        path: a PNG/JPEG file (8-bit; grey images are expanded to three channels).

    Returns:
        The RGB array.

    Raises:
        ImageFileError: if the file is missing, cannot be decoded or is too large.
    """
    import cv2

    path = Path(path)
    image = _imread(path, cv2.IMREAD_COLOR)  # always 3-channel BGR, 8-bit
    return np.ascontiguousarray(image[:, :, ::-1])


def read_raw(path: str | os.PathLike) -> np.ndarray:
    """Read an image with its stored bit depth and channels (masks, label and depth images).

    Args:
        path: a PNG file (8- or 16-bit).

    Returns:
        H×W (or H×W×C) array of the stored values.

    Raises:
        ImageFileError: if the file is missing, cannot be decoded or is too large.
    """
    import cv2

    return _imread(Path(path), cv2.IMREAD_UNCHANGED)


def crop_tag(padding: float, background: str | list[int], default_padding: float) -> str:
    """The crop-key suffix for non-default crop settings.

    Crop keys are embedding-cache keys: another padding or background fill is
    another crop, so it must get another key; the default settings keep the
    readable plain key.

    Args:
        padding: crop padding in use.
        background: ``"keep"`` or the RGB fill in use.
        default_padding: the dataset's default padding.

    Returns:
        ``""`` for the defaults, else e.g. ``"|pad=0.2,bg=0-0-0"``.
    """
    if padding == default_padding and background == "keep":
        return ""
    bg = "keep" if background == "keep" else "-".join(str(int(v)) for v in background)
    return f"|pad={padding:g},bg={bg}"


def did_you_mean(name: str, known: "list[str] | tuple[str, ...]") -> str:
    """`` (did you mean a, b?)`` for the closest of ``known`` to ``name``, or ``""``."""
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
    return f" (did you mean {', '.join(close)}?)" if close else ""
