"""Where the crops of ``objm classify`` and ``objm prompts tune`` come from.

- a dataset's problems: every unique labelled crop (by key) of its first ``n_problems``
  problems; a dataset with a ``labelled_crops(seed)`` method (yielding each labelled crop once)
  is asked for its crops directly, which saves building problems;
- a folder of crops per class, ``DIR/<label>/<name>.png`` (:func:`folder_crops`).

:func:`embed_crops` reduces a source to keys, labels and image features, chunk by chunk.
"""

from __future__ import annotations

import itertools
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from omegaconf import DictConfig

from objm.errors import DataError
from objm.io.images import read_image
from objm.method.similarity import l2_normalise
from objm.protocols import Dataset, LabelledCropsDataset, SizedDataset
from objm.runs import progress
from objm.types import Crop, ProblemFailure

__all__ = ["CropSource", "Embedded", "folder_crops", "dataset_crops", "crop_source", "embed_crops"]

log = logging.getLogger("objm.crops")

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")
_MASK_SUFFIX = ".mask.png"


@dataclass
class Embedded:
    """Crops reduced to keys, labels and L2-normalised image features (what tuning needs)."""

    keys: list[str]
    labels: list[str]
    features: np.ndarray


@dataclass
class CropSource:
    """Where the crops of ``classify`` and ``prompts tune`` come from.

    Attributes:
        classes: the K labels, in order.
        crops: ``crops(skip)`` yields each labelled crop once, leaving out keys in ``skip``.
        name: what to record (``sim``, ``folder:/path``).
        stats: counts filled while iterating (problems walked, failures, crops without a known label).
    """

    classes: list[str]
    crops: Callable[[set[str]], Iterator[Crop]]
    name: str
    stats: dict[str, int] = field(default_factory=dict)


def _read_image(path: Path, flags: int) -> np.ndarray:
    # The header's pixel count is checked before decoding (objm.io.images, OBJM_MAX_IMAGE_PIXELS).
    return read_image(path, flags)


def _folder_crop(path: Path, label: str) -> Crop:
    import cv2

    raw = _read_image(path, cv2.IMREAD_UNCHANGED)
    if raw.ndim == 2:
        raw = cv2.cvtColor(raw, cv2.COLOR_GRAY2BGR)
    if raw.dtype != np.uint8:
        raise DataError(f"image {path} is {raw.dtype}; crops must be 8-bit")
    alpha = raw[:, :, 3] if raw.shape[2] == 4 else None
    rgb = cv2.cvtColor(raw[:, :, :3], cv2.COLOR_BGR2RGB)
    mask_file = path.with_name(path.stem + _MASK_SUFFIX)
    if mask_file.is_file():
        mask = _read_image(mask_file, cv2.IMREAD_GRAYSCALE) > 0
        if mask.shape != rgb.shape[:2]:
            raise DataError(f"mask {mask_file} is {mask.shape[1]}×{mask.shape[0]} but {path} is "
                            f"{rgb.shape[1]}×{rgb.shape[0]}")
    elif alpha is not None:
        mask = alpha > 0
    else:
        mask = np.ones(rgb.shape[:2], dtype=bool)  # no mask given: the whole crop is the object
    return Crop(image=np.ascontiguousarray(rgb), mask=mask, label=label, instance=None,
                key=f"crops:{label}/{path.name}")


def folder_crops(root: str | os.PathLike) -> CropSource:
    """Crops from ``DIR/<label>/<name>.{png,jpg,…}``: one sub-folder per class.

    A crop's mask is ``<name>.mask.png`` beside it (non-zero = object) if present, else its
    alpha channel if it has one, else the whole image. Keys are ``crops:<label>/<file name>``.

    Args:
        root: the folder.

    Returns:
        The :class:`CropSource` (classes: the sub-folder names holding images, sorted).

    Raises:
        DataError: the folder does not exist or holds no class folder with images.
    """
    base = Path(root).expanduser()
    if not base.is_dir():
        raise DataError(f"crop folder {base} does not exist", hint="lay it out as DIR/<label>/<name>.png")
    files: dict[str, list[Path]] = {}
    for sub in sorted(p for p in base.iterdir() if p.is_dir() and not p.name.startswith(".")):
        images = sorted(p for p in sub.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES
                        and not p.name.lower().endswith(_MASK_SUFFIX) and not p.name.startswith("."))
        if images:
            files[sub.name] = images
    if not files:
        raise DataError(f"crop folder {base} has no class folders with images",
                        hint="lay it out as DIR/<label>/<name>.png, one folder per class")

    def crops(skip: set[str]) -> Iterator[Crop]:
        for label, paths in files.items():
            for path in paths:
                if f"crops:{label}/{path.name}" not in skip:
                    yield _folder_crop(path, label)

    return CropSource(classes=list(files), crops=crops, name=f"folder:{base.resolve()}")


def dataset_crops(dataset: Any, seed: int, name: str = "dataset") -> CropSource:
    """The unique labelled crops of a dataset's problems (or of its ``labelled_crops(seed)``, where it has one).

    Args:
        dataset: an objm dataset (``problems(seed)``, ``classes``).
        seed: the seed its problems are drawn with.
        name: the dataset's name, recorded.

    Returns:
        The :class:`CropSource`; its ``stats`` count ``problems``, ``failures``, ``unlabelled`` and
        ``unknown_label`` (crops whose label is not one of the dataset's classes, left out).
    """
    classes = list(dict.fromkeys((dataset.classes if isinstance(dataset, Dataset) else None) or []))
    if not classes:
        raise DataError(f"dataset {name!r} lists no classes: zero-shot classification needs its K labels")
    known = set(classes)
    stats = {"problems": 0, "failures": 0, "unlabelled": 0, "unknown_label": 0}

    def items() -> Iterator[Crop | ProblemFailure]:
        if isinstance(dataset, LabelledCropsDataset):  # a dataset that can list its crops saves building problems
            yield from dataset.labelled_crops(seed)
            return
        built = progress.stage("problems", unit="problems",
                               total=int(dataset.n_problems) if isinstance(dataset, SizedDataset) else None).start()
        for problem in dataset.problems(seed):
            if isinstance(problem, ProblemFailure):
                built.advance(1, failed=1)
                yield problem
                continue
            stats["problems"] += 1
            built.advance(1)
            yield from (*problem.source, *problem.target)
        built.finish()

    def crops(skip: set[str]) -> Iterator[Crop]:
        seen = set(skip)
        for item in items():
            if isinstance(item, ProblemFailure):
                stats["failures"] += 1
                log.warning("problem %s skipped: %s", item.id, item.reason)
                continue
            if item.key in seen:
                continue
            seen.add(item.key)
            if item.label is None:
                stats["unlabelled"] += 1
            elif item.label not in known:
                stats["unknown_label"] += 1
            else:
                yield item

    return CropSource(classes=classes, crops=crops, name=name, stats=stats)


def crop_source(cfg: DictConfig, seed: int, crops_dir: str | None = None) -> CropSource:
    """The crops a command's config selects: ``crops_dir`` if given, else the configured dataset.

    Args:
        cfg: the composed config (``dataset`` node).
        seed: the seed.
        crops_dir: a folder of crops per class, or None.
    """
    if crops_dir not in (None, ""):
        return folder_crops(str(crops_dir))
    from objm.config.compose import plugin_name
    from objm.config.plugins import build_plugin

    return dataset_crops(build_plugin("dataset", cfg.dataset), seed, plugin_name(cfg.dataset, "dataset"))


def embed_crops(matcher: Any, source: CropSource, chunk_size: int = 256, show_progress: bool = True) -> Embedded:
    """Embed every crop of ``source`` with the matcher's image tower (through its embedding cache).

    Only keys, labels and features are kept, so the crops' pixels are released chunk by chunk.

    Args:
        matcher: a matcher with ``features(crops)``.
        source: the crops.
        chunk_size: crops per batch.
        show_progress: draw a progress bar.

    Returns:
        The :class:`Embedded` crops.
    """
    from objm.runs.progress import Stages

    keys: list[str] = []
    labels: list[str] = []
    parts: list[np.ndarray] = []
    batch: list[Any] = []
    # The crops' problems and the embedding (an EmbeddingMatcher's cache) report their own stages;
    # inside a command's Stages these join its display.
    with Stages(show=show_progress):
        for crop in itertools.chain(source.crops(set()), [None]):  # None: flush the last batch
            if crop is not None:
                batch.append(crop)
            if batch and (crop is None or len(batch) >= chunk_size):
                parts.append(l2_normalise(matcher.features(batch)))
                keys.extend(c.key for c in batch)
                labels.extend(c.label for c in batch)
                batch = []
    if not keys:
        raise DataError(f"no labelled crops in {source.name}",
                        hint="check the dataset (n_problems, classes) or the crops folder")
    return Embedded(keys, labels, np.concatenate(parts))
