"""``lvis``: cross-instance matching problems from LVIS v1 ground-truth masks (paper Sec. IV).

Data: the LVIS v1 annotation file (``lvis_v1_train.json`` / ``lvis_v1_val.json``) and the
COCO 2017 images it points at, laid out as ``objm data fetch lvis --root DIR`` leaves them::

    DIR/lvis_v1_train.json
    DIR/train2017/000000391895.jpg     # folder and file from each image's coco_url
    DIR/val2017/...                    # (LVIS val also uses train2017 images)

Rules (see :mod:`objm_datasets.lvis.index`): the configured classes only (by default the
40 graspable ones of ``conf/dataset/lvis.yaml``), annotations of at least ``min_area``
pixels, and per image only the first instance (lowest annotation id) of each class.

Problem ``i`` samples ``n_way`` distinct labels; for each label it draws two different
instances — so, by the first-instance rule, from two different images — one for the
source, one for the target. The source list is shuffled. Everything is drawn from an RNG
seeded with (seed, i, n_way, the index's content), so problem ``i`` is the same whatever
was built before it: runs resume and shard.

``distractors`` and ``missing`` unbalance the problems (default 0 and 0: the paper's
one-to-one problems, drawn exactly as before): ``distractors=k`` adds k source crops of
usable classes the problem does not use; ``missing=k`` drops the source crops of k of its
labels, so those targets have no partner. Each may be ``[low, high]``, drawn per problem
from a generator of its own; ``meta`` then records the counts and the crop keys
(``distractor_objects``, ``missing_objects``: the targets left without a partner). Crops are cut with
:func:`objm.method.cropping.crop_from_mask` from masks decoded with pycocotools; their keys are
``lvis:ann/<annotation id>``. ``problem.meta`` records each crop's COCO image id.
"""

from __future__ import annotations

import hashlib
import logging
import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from objm.method.cropping import check_crop_options, crop_from_mask
from objm.errors import ConfigError, DataError
from objm.io.images import ImageFileError, read_image
from objm.paths import cache_dir
from objm.types import Crop, MatchingProblem, ProblemFailure
from objm_datasets._unbalanced import count_range, draw_count, unbalanced_meta
from objm_datasets.lvis.classes import SPLITS, default_classes, read_class_list
from objm_datasets.lvis.index import index_paths, load_or_build_index

__all__ = ["LvisDataset", "LvisPlan", "SPLITS", "default_classes", "read_class_list"]

log = logging.getLogger("objm.lvis")

#: Bump when problem sampling changes (the same seed then gives other problems).
PROBLEM_VERSION = 1


@dataclass(frozen=True)
class LvisPlan:
    """What problem ``index`` is made of, before any image is read.

    Attributes:
        labels: the ``n_way`` labels, in target order.
        source: index rows of the source crops (shuffled order).
        target: index rows of the target crops (``labels`` order).
        distractors: index rows of the source-only crops (also in ``source``); empty by default.
        missing: index rows of the targets whose partner was left out of ``source``.
    """

    labels: list[str]
    source: list[int]
    target: list[int]
    distractors: list[int] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)


class _ImageError(DataError):
    def __init__(self, message: str, path: Path) -> None:
        super().__init__(message)
        self.path = path


class LvisDataset:
    """LVIS cross-instance matching problems (see the module docstring).

    Args:
        root: folder holding the annotation file and the COCO image folders.
        split: ``train`` or ``val``.
        annotations: the annotation JSON (default ``<root>/lvis_v1_<split>.json``).
        classes: exact LVIS category names, a file listing them, or None for the shipped 40.
        min_area: least annotation area kept, in pixels (32² = 1024).
        n_way: labels per problem.
        n_problems: problems that :meth:`problems` yields.
        padding: crop padding, a fraction of the mask box's longer side.
        background: ``"keep"`` or an RGB triple filling non-object crop pixels.
        square: pad each crop box to a square (:func:`objm.method.cropping.crop_from_mask`).
        index_dir: where the prepared index is kept (default next to the data, else the cache).
        crop_cache: keep crops in ``cache_dir("lvis", "crops")`` so each is cut once.
        show_progress: progress bar while the index is built.
        device: ignored (accepted because pipelines pass it).
        square: pad each crop box to a square.
        distractors: source-only crops per problem, of classes it does not use: an integer or
            ``[low, high]`` drawn per problem (0: none, the paper's).
        missing: labels per problem whose source crop is left out, likewise.
    """

    def __init__(self, root: str | os.PathLike | None = None, split: str = "train",
                 annotations: str | os.PathLike | None = None, classes: Any = None, min_area: float = 1024,
                 n_way: int = 8, n_problems: int = 200, padding: float = 0.1, background: Any = "keep",
                 index_dir: str | os.PathLike | None = None, crop_cache: bool = True, show_progress: bool = True,
                 device: str | None = None, square: bool = False, distractors: int | Sequence[int] = 0,
                 missing: int | Sequence[int] = 0) -> None:
        if split not in SPLITS:
            raise ConfigError(f"split={split!r} is not valid for dataset 'lvis'; use one of: {', '.join(SPLITS)}")
        for name, value, low in (("n_way", n_way, 1), ("n_problems", n_problems, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"{name}={value!r} must be an integer >= {low}")
        if isinstance(min_area, bool) or not isinstance(min_area, (int, float)) or min_area < 0:
            raise ConfigError(f"min_area={min_area!r} must be a number of pixels >= 0, e.g. 1024 (32²)")
        check_crop_options(padding=padding, background=background, square=square)  # min_area filters annotations
        self.distractors = count_range("distractors", distractors, dataset="lvis")
        self.missing = count_range("missing", missing, dataset="lvis")
        if self.missing[1] > n_way:
            raise ConfigError(f"missing={self.missing[1]} but a problem has only n_way={n_way} targets; "
                              f"use missing <= {n_way}")
        self.square = bool(square)
        self.split, self.n_way, self.n_problems = split, n_way, n_problems
        self.min_area, self.padding = min_area, float(padding)
        self.background = background if background == "keep" else [int(v) for v in background]
        self.crop_cache = bool(crop_cache)
        self.root, self.annotations = self._locate(root, annotations, split)
        self._classes = read_class_list(classes)
        t0 = time.perf_counter()
        self.index, self.index_status, self.index_file = load_or_build_index(
            self.annotations, self._classes, min_area, index_dir=index_dir, show_progress=show_progress)
        self.index_seconds = time.perf_counter() - t0
        idx = self.index
        self._usable = np.array([k for k, rows in enumerate(idx.by_class) if len(rows) >= 2], dtype=np.int64)
        few = [name for k, name in enumerate(idx.classes) if len(idx.by_class[k]) < 2]
        if few:
            log.warning("LVIS classes with fewer than two instances in %s are never sampled: %s",
                        self.annotations, ", ".join(few))
        if n_way > len(self._usable):
            raise ConfigError(f"n_way={n_way} but only {len(self._usable)} of the {len(idx.classes)} LVIS classes "
                              f"have two or more instances in {self.annotations}; use n_way<={len(self._usable)}")
        if n_way + self.distractors[1] > len(self._usable):
            raise ConfigError(f"n_way={n_way} with distractors up to {self.distractors[1]} needs "
                              f"{n_way + self.distractors[1]} usable LVIS classes, {self.annotations} has "
                              f"{len(self._usable)}; use n_way + distractors <= {len(self._usable)}")
        content = "|".join([*idx.classes, str(float(min_area)), *(str(len(r)) for r in idx.by_class)])
        self._fingerprint = int(hashlib.sha256(content.encode()).hexdigest()[:15], 16)
        # Crops depend on the annotation file (which path, which version), the rules and the crop options.
        tag = (f"{self.annotations.resolve()}|{index_paths(self.annotations, self._classes, min_area)[0].stem}|"
               f"{self.padding}|{self.background}" + ("|square" if self.square else ""))
        self._crop_dir = cache_dir("lvis", "crops", hashlib.sha256(tag.encode()).hexdigest()[:16]) \
            if self.crop_cache else None
        self._images: OrderedDict[int, np.ndarray] = OrderedDict()  # a few decoded images (LRU)
        self.images_read = self.crops_cut = self.crop_cache_hits = 0

    # ------------------------------------------------------------------ paths
    @staticmethod
    def _locate(root: Any, annotations: Any, split: str) -> tuple[Path, Path]:
        fetch = "objm data fetch lvis --root DIR" + ("" if split == "train" else f" --split {split}")
        if annotations is not None:
            ann = Path(annotations).expanduser()
            base = Path(root).expanduser() if root is not None else ann.parent
            if not ann.is_file():
                raise DataError(f"LVIS annotation file {ann} not found",
                                hint=f"run: {fetch.replace('DIR', str(base))}")
            return base, ann
        if root is None:
            raise DataError("dataset.root is not set: it must name the LVIS data folder",
                            hint=f"run: {fetch}, then pass dataset.root=DIR")
        base = Path(root).expanduser()
        if not base.is_dir():
            raise DataError(f"LVIS root {base} does not exist", hint=f"run: {fetch.replace('DIR', str(base))}")
        name = f"lvis_v1_{split}.json"
        for ann in (base / name, base / "annotations" / name):
            if ann.is_file():
                return base, ann
        raise DataError(f"LVIS annotation file {base / name} not found", hint=f"run: {fetch.replace('DIR', str(base))}")

    # ------------------------------------------------------------------ public API
    @property
    def classes(self) -> list[str]:
        """The K labels: the configured LVIS class names."""
        return list(self.index.classes)

    @property
    def match_by(self) -> str:
        """Always ``"label"``: source and target show different instances of each class."""
        return "label"

    def __len__(self) -> int:
        return self.n_problems

    @staticmethod
    def problem_id(index: int) -> str:
        """The id of problem ``index`` (``"lvis:000042"``)."""
        return f"lvis:{index:06d}"

    @staticmethod
    def crop_key(ann_id: int) -> str:
        """The crop key of an annotation (``"lvis:ann/123456"``)."""
        return f"lvis:ann/{int(ann_id)}"

    def plan(self, index: int, seed: int) -> LvisPlan:
        """Which crops problem ``index`` is made of (no image is read).

        Args:
            index: problem index, ``>= 0``.
            seed: the seed.

        Returns:
            The :class:`LvisPlan`.
        """
        if index < 0:
            raise ConfigError(f"problem index {index} must be >= 0")
        rng = np.random.default_rng([PROBLEM_VERSION, int(seed) & 0xFFFFFFFFFFFFFFFF, int(index), self.n_way,
                                     self._fingerprint])
        chosen = rng.choice(self._usable, size=self.n_way, replace=False)
        by_class = [self.index.by_class[int(k)] for k in chosen]
        # Per class an instance a, then a second, different one b (first-instance rule: from another
        # image): the draws a1, b1, a2, b2, … in one call, the same stream as one call a draw.
        highs = np.empty(2 * len(by_class), dtype=np.int64)
        highs[0::2] = [len(rows) for rows in by_class]
        highs[1::2] = highs[0::2] - 1
        draws = rng.integers(0, highs)
        a, b = draws[0::2], draws[1::2]
        b = b + (b >= a)
        source = [int(rows[i]) for rows, i in zip(by_class, a.tolist())]
        target = [int(rows[i]) for rows, i in zip(by_class, b.tolist())]
        order = rng.permutation(self.n_way)
        labels = [self.index.classes[int(k)] for k in chosen]
        if self.distractors == (0, 0) and self.missing == (0, 0):
            return LvisPlan(labels=labels, source=[source[int(j)] for j in order], target=target)
        # Unbalanced: a generator of its own, so the balanced draws above are those of the default.
        rng = np.random.default_rng([PROBLEM_VERSION, int(seed) & 0xFFFFFFFFFFFFFFFF, int(index), self.n_way,
                                     self._fingerprint, 1])
        n_distractors, n_missing = draw_count(rng, self.distractors), draw_count(rng, self.missing)
        unused = np.setdiff1d(self._usable, chosen)
        distractors = []
        for k in (rng.choice(unused, size=n_distractors, replace=False) if n_distractors else []):
            rows = self.index.by_class[int(k)]
            distractors.append(int(rows[int(rng.integers(len(rows)))]))
        gone = set(int(j) for j in rng.choice(self.n_way, size=n_missing, replace=False)) if n_missing else set()
        kept = [source[j] for j in range(self.n_way) if j not in gone] + distractors
        return LvisPlan(labels=labels, source=[kept[int(j)] for j in rng.permutation(len(kept))], target=target,
                        distractors=distractors, missing=[target[j] for j in sorted(gone)])

    def problem(self, index: int, seed: int) -> MatchingProblem:
        """Problem ``index`` alone (random access: for sharding and resuming).

        Raises:
            DataError: if one of its images cannot be read.
        """
        plan = self.plan(index, seed)
        image_of = self.index.image_id[self.index.image_idx]
        return MatchingProblem(
            id=self.problem_id(index),
            source=[self.crop(r) for r in plan.source],
            target=[self.crop(r) for r in plan.target],
            labels=self.classes,
            match_by="label",
            meta={"source_images": [int(image_of[r]) for r in plan.source],
                  "target_images": [int(image_of[r]) for r in plan.target],
                  **(unbalanced_meta([self.crop_key(self.index.ann_id[r]) for r in plan.distractors],
                                     [self.crop_key(self.index.ann_id[r]) for r in plan.missing])
                     if self.distractors != (0, 0) or self.missing != (0, 0) else {})},
        )

    def problems(self, seed: int, *, skip: Iterable[str] | None = None) -> Iterator[MatchingProblem | ProblemFailure]:
        """Yield problems ``0 .. n_problems-1``; an unreadable image gives a :class:`ProblemFailure`.

        Args:
            seed: the seed; problem ``i`` depends only on (seed, i, config, index content).
            skip: problem ids not to yield — nor read images for — e.g. those already scored.

        Yields:
            :class:`~objm.types.MatchingProblem` (or :class:`~objm.types.ProblemFailure`), in index order.
        """
        done = set(skip or ())
        for i in range(self.n_problems):
            pid = self.problem_id(i)
            if pid in done:
                continue
            try:
                yield self.problem(i, seed)
            except _ImageError as exc:
                yield ProblemFailure(id=pid, reason=exc.message, path=str(exc.path))
            except DataError as exc:
                yield ProblemFailure(id=pid, reason=str(exc))

    def crop(self, row: int) -> Crop:
        """The crop of index row ``row`` (from the crop cache, else cut from its image)."""
        idx = self.index
        ann = int(idx.ann_id[row])
        key = self.crop_key(ann) if (self.padding == 0.1 and self.background == "keep") \
            else f"{self.crop_key(ann)}?padding={self.padding}&background={self.background}"
        key += "&square=true" if self.square and "?" in key else "?square=true" if self.square else ""
        label = idx.classes[int(idx.class_of[row])]
        cached = self._crop_dir / f"{ann}.png" if self._crop_dir is not None else None
        if cached is not None and cached.is_file():
            crop = self._read_cached(cached, key, label)
            if crop is not None:
                self.crop_cache_hits += 1
                return crop
        from pycocotools import mask as mask_utils

        image = self._image(int(idx.image_idx[row]))
        mask = mask_utils.decode(idx.rle(row)).astype(bool)
        crop = crop_from_mask(image, mask, key=key, label=label, padding=self.padding,
                              background=self.background, min_area=1, square=self.square)
        self.crops_cut += 1
        if cached is not None:
            self._write_cached(cached, crop)
        return crop

    def stats(self) -> dict[str, Any]:
        """Counts for ``results.json``: index status and time, images read, crops cut and cached."""
        return {"index": self.index_status, "index_file": str(self.index_file) if self.index_file else None,
                "index_seconds": round(self.index_seconds, 3), "instances": len(self.index),
                "images": int(self.index.image_id.shape[0]), "images_read": self.images_read,
                "crops_cut": self.crops_cut, "crop_cache_hits": self.crop_cache_hits}

    @classmethod
    def fetch(cls, root: str | os.PathLike, **options: Any) -> dict[str, Any]:
        """Download the annotations and the images the classes need (``objm data fetch lvis``).

        Args:
            root: the data folder.
            options: keyword options of :func:`objm_datasets.lvis.fetch.fetch_lvis` (``split``,
                ``classes``, ``min_area``, ``annotations_url``, ``images_url``, ``workers`` …).

        Returns:
            The fetch summary.
        """
        import inspect

        from objm_datasets.lvis.fetch import fetch_lvis

        known = [p for p in inspect.signature(fetch_lvis).parameters if p != "root"]
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ConfigError(f"fetch lvis has no option {unknown[0]!r}", hint=f"options: {', '.join(known)}")
        return fetch_lvis(root, **options)

    # ------------------------------------------------------------------ images and crop cache
    def _image(self, img: int) -> np.ndarray:
        if img in self._images:
            self._images.move_to_end(img)
            return self._images[img]
        import cv2

        path = self.root / str(self.index.image_file[img])
        try:  # the header's pixel count is checked before decoding (OBJM_MAX_IMAGE_PIXELS)
            bgr = read_image(path, cv2.IMREAD_COLOR)
        except ImageFileError as exc:
            raise _ImageError(exc.message, path) from None
        h, w = (int(v) for v in self.index.image_hw[img])
        if bgr.shape[:2] != (h, w):
            raise _ImageError(f"image {path} is {bgr.shape[1]}x{bgr.shape[0]} but the annotations say {w}x{h}", path)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # the same pixels as bgr[:, :, ::-1], ~30x faster than copying that view
        self.images_read += 1
        self._images[img] = rgb
        if len(self._images) > 8:  # the crops of one problem rarely share an image; keep a few
            self._images.popitem(last=False)
        return rgb

    @staticmethod
    def _read_cached(path: Path, key: str, label: str) -> Crop | None:
        import cv2

        try:
            bgra = read_image(path, cv2.IMREAD_UNCHANGED)
        except ImageFileError:
            return None  # missing, damaged or oversized: cut again
        if bgra.ndim != 3 or bgra.shape[2] != 4:
            return None  # a damaged cache entry is cut again
        return Crop(image=np.ascontiguousarray(bgra[:, :, 2::-1]), mask=bgra[:, :, 3] > 127, label=label,
                    instance=None, key=key)

    @staticmethod
    def _write_cached(path: Path, crop: Crop) -> None:
        import cv2

        bgra = np.dstack([crop.image[:, :, ::-1], crop.mask.astype(np.uint8) * 255])
        ok, data = cv2.imencode(".png", bgra)
        if not ok:
            return
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:  # temp file + rename: readers never see half a PNG (no fsync: it is only a cache)
            tmp.write_bytes(data.tobytes())
            os.replace(tmp, path)
        except OSError as exc:
            log.debug("cannot write crop cache %s: %s", path, exc)
            tmp.unlink(missing_ok=True)
