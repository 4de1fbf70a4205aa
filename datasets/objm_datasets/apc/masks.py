"""Reading the APC benchmark's masks: label images, per-object confidence maps and their thresholds.

The file formats are described in :mod:`objm_datasets.apc.format` (the scenes, cameras and
depth live there); this module reads the masks of a frame (:func:`object_masks`) and counts,
once per benchmark and cached on disk, how many pixels of each object each frame shows
(:func:`visibility_index`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from pathlib import Path

import numpy as np

from objm.io.atomic import atomic_write_json
from objm.paths import cache_dir
from objm_datasets._files import ImageFileError, read_raw
from objm_datasets.apc.format import APC_OBJECTS, DEFAULT_MASK_PATTERN, INDEX_VERSION, SEGM_SCALE, ApcScene

__all__ = ["mask_path", "object_masks", "visibility_index", "read_threshold"]

log = logging.getLogger("objm.datasets.apc")


def mask_path(scene: ApcScene, frame: int, pattern: str, obj: str | None = None) -> Path:
    """The mask file of a frame (label image) or of one object in it (per-object pattern)."""
    return scene.path / pattern.format(frame=frame, object=obj or "")


_THRESHOLDS: dict[tuple[str, int, int], float] = {}


def read_threshold(path: str | os.PathLike) -> float:
    """One object's segmentation threshold, a ``<object>.thresh.txt`` as the toolbox writes it.

    The file holds one number (``dlmread`` reads its first value), the confidence in
    0..1 above which a pixel of the object's 16-bit mask (``value / 65535``) is the object.

    Args:
        path: the file.

    Returns:
        The threshold.

    Raises:
        ImageFileError: the file is missing, or its first value is not a finite number.
    """
    path = Path(path)
    try:
        st = path.stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
        if key in _THRESHOLDS:
            return _THRESHOLDS[key]
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ImageFileError(f"missing or unreadable threshold file {path}: {exc.strerror or exc}", path) from None
    first = text.replace(",", " ").split()[:1]
    try:
        value = float(first[0]) if first else math.nan
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ImageFileError(f"threshold file {path} must hold one number (a confidence in 0..1), "
                             f"got {text.strip()[:40]!r}", path)
    _THRESHOLDS[key] = value
    return value


def _unit_scale(values: np.ndarray) -> float:
    """The value of full confidence in a stored mask: its integer type's maximum (65535 for 16-bit)."""
    return float(np.iinfo(values.dtype).max) if np.issubdtype(values.dtype, np.integer) else 1.0


def object_masks(scene: ApcScene, frame: int, pattern: str = DEFAULT_MASK_PATTERN,
                 threshold: float = 0, threshold_pattern: str | None = None) -> dict[str, np.ndarray]:
    """The mask of every listed object of the scene in one frame.

    Args:
        scene: the scene.
        frame: the frame index.
        pattern: mask file pattern below the scene folder: a label image
            (``{frame}`` only; pixel = 6 × object id) or one file per object
            (``{frame}`` and ``{object}``; pixel > ``threshold`` = object).
        threshold: for per-object masks, the largest value that is background.
        threshold_pattern: for per-object masks, each object's own threshold file below
            the scene folder (``{object}`` in it, e.g. :data:`THRESHOLD_PATTERN`); a pixel
            is the object where ``value / dtype max > t`` (``runEval.m``). Replaces
            ``threshold``; None = ``threshold`` for every object.

    Returns:
        object name → H×W bool mask (possibly empty), for each of ``scene.objects``.

    Raises:
        ImageFileError: a mask or threshold file is missing or unreadable.
    """
    if "{object" not in pattern:
        path = mask_path(scene, frame, pattern)
        label = read_raw(path)
        if label.ndim == 3:  # a grey label image saved with colour channels
            label = label[..., 0]
        return {o: label == SEGM_SCALE * (APC_OBJECTS.index(o) + 1) for o in scene.objects}
    masks = {}
    for o in scene.objects:
        m = read_raw(mask_path(scene, frame, pattern, o))
        m = m.max(axis=2) if m.ndim == 3 else m
        if threshold_pattern is None:
            masks[o] = m > threshold
        else:
            t = read_threshold(scene.path / threshold_pattern.format(object=o))
            masks[o] = m.astype(np.float64) / _unit_scale(m) > t
    return masks


def _mask_files(scene: ApcScene, frame: int, pattern: str, threshold_pattern: str | None = None) -> list[Path]:
    if "{object" not in pattern:
        return [mask_path(scene, frame, pattern)]
    files = [mask_path(scene, frame, pattern, o) for o in scene.objects]
    if threshold_pattern is not None:
        files += [scene.path / threshold_pattern.format(object=o) for o in scene.objects]
    return files


def _signature(path: Path) -> list[int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


def visibility_index(scenes: list[ApcScene], pattern: str = DEFAULT_MASK_PATTERN, threshold: float = 0,
                     *, cache: bool = True, threshold_pattern: str | None = None
                     ) -> dict[str, dict[int, dict[str, int] | None]]:
    """How many pixels of each object each frame shows (read once, then cached on disk).

    Deciding which views share a visible object needs every mask; reading ~7,000
    masks takes a while, so the result is cached (``cache_dir("apc", "index")``),
    keyed by the scenes, the mask files' sizes and modification times.

    Args:
        scenes: the scenes (from :func:`find_scenes`).
        pattern: mask file pattern (see :func:`object_masks`).
        threshold: per-object mask threshold.
        cache: read and write the on-disk cache.
        threshold_pattern: per-object threshold files (see :func:`object_masks`); their
            sizes and modification times are part of the cache key.

    Returns:
        scene id → frame → object → pixel count; ``None`` for a frame whose mask is
        missing or unreadable (a problem using it then fails, naming the file).
    """
    files = {(s.id, f): _mask_files(s, f, pattern, threshold_pattern) for s in scenes for f in s.frames}
    key_data = [INDEX_VERSION, pattern, threshold, threshold_pattern,
                [[s.id, str(s.path.resolve()), list(s.objects), list(s.frames),
                  [_signature(p) for f in s.frames for p in files[(s.id, f)]]] for s in scenes]]
    key = hashlib.sha256(json.dumps(key_data).encode()).hexdigest()
    path = cache_dir("apc", "index") / f"{key[:32]}.json" if cache else None
    if path is not None and path.is_file():
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
            return {sid: {int(f): v for f, v in frames.items()} for sid, frames in stored.items()}
        except (OSError, ValueError, AttributeError):
            log.warning("ignoring a damaged APC index cache file %s", path)
    index: dict[str, dict[int, dict[str, int] | None]] = {}
    for s in scenes:
        index[s.id] = {}
        for f in s.frames:
            try:
                masks = object_masks(s, f, pattern, threshold, threshold_pattern)
            except ImageFileError:
                index[s.id][f] = None
                continue
            index[s.id][f] = {o: int(m.sum()) for o, m in masks.items()}
    if path is not None:
        try:
            atomic_write_json(path, {sid: {str(f): v for f, v in frames.items()} for sid, frames in index.items()})
        except OSError as exc:  # a read-only cache costs a re-read next time, nothing else
            log.warning("cannot write the APC index cache %s: %s", path, exc.strerror or exc)
    return index
