"""``apc``: the MIT-Princeton APC 2016 "Shelf & Tote" benchmark, in the paper's four settings.

``objm run dataset=apc dataset.root=DIR dataset.difficulty=easy|medium|hard|hardest``
on the data as published (:mod:`objm_datasets.apc.format` documents the format and
where it was read; ``objm data fetch apc`` downloads it). A problem is a pair of
images — a source frame and a target frame — and its crops are the objects visible
in each (ground-truth ``segm`` masks, at least ``min_area`` pixels). APC objects are
unique products, so the name is both label and instance: ``match_by="instance"``,
and ``labels`` are the 39 names. Which pairs each difficulty holds is defined in
:mod:`objm_datasets.apc.pairs`.

Sampling: every candidate pair is enumerated in a fixed order; a seeded permutation
picks ``n_problems`` of them (all, if fewer). Problem ``i`` depends only on (seed,
``i``, config, data): it is candidate ``perm[i]``, and a generator seeded with
``(seed, i)`` draws which image is the source, the frames of hard/hardest pairs
(uniformly among frame pairs showing a common object) and the crop order on each
side (so that list positions carry no hint).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence
from urllib.parse import urlparse

import numpy as np

from objm.method.cropping import check_crop_options, crop_from_mask
from objm.errors import ConfigError, DataError
from objm.paths import cache_dir
from objm.types import Crop, MatchingProblem, ProblemFailure
from objm_datasets._files import ImageFileError, crop_tag, did_you_mean, read_rgb
from objm_datasets.apc.format import APC_OBJECTS, COLOR_PATTERN, DEFAULT_MASK_PATTERN, ApcScene, find_scenes
from objm_datasets.apc.masks import mask_path, object_masks, visibility_index
from objm_datasets.apc.pairs import DIFFICULTIES, Candidate, candidates, valid_frame_pairs, visible_sets

__all__ = ["ApcDataset", "APC_OBJECTS", "DIFFICULTIES", "BENCHMARK_URL", "DESCRIPTIONS_FILE", "default_root"]

log = logging.getLogger("objm.datasets.apc")

#: The "Shelf & Tote" benchmark archive (linked from apc.cs.princeton.edu; the same
#: server holds the training set as .../downloads/training.zip).
BENCHMARK_URL = "http://3dvision.princeton.edu/projects/2016/apc/downloads/benchmark.zip"
#: Short descriptions of the 39 objects (``label: [description, …]``), for tuned prompts (Table II's CLIP+).
DESCRIPTIONS_FILE = Path(__file__).parent.parent / "apc_descriptions.yaml"
#: Bump when problem sampling changes (the same seed then gives other problems).
PROBLEM_VERSION = 1
_DEFAULT_PADDING = 0.1


def default_root() -> Path:
    """Where ``objm data fetch apc`` puts the benchmark when no ``--root`` is given."""
    return cache_dir() / "datasets" / "apc"


def _check_number(name: str, value: Any, low: float | None, high: float | None, example: str) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (low is None or value >= low) and (high is None or value <= high)
    if not ok:
        bounds = " and ".join(b for b in (f">= {low:g}" if low is not None else "",
                                          f"<= {high:g}" if high is not None else "") if b)
        raise ConfigError(f"{name}={value!r} must be a number{' ' + bounds if bounds else ''} ({example})")


def _fetch_hint(root: Path) -> str:
    return f"run: objm data fetch apc --root {root}"


class ApcDataset:
    """APC 2016 "Shelf & Tote" matching problems (see the module docstring).

    Args:
        root: the extracted benchmark (the folder holding ``office/`` and
            ``warehouse/``); ``None`` = :func:`default_root`.
        difficulty: ``easy``, ``medium``, ``hard`` or ``hardest``.
        n_problems: the most problems to yield; fewer when there are fewer candidate pairs.
        classes: the labels ``K`` (default: the 39 APC objects); a subset leaves the
            other objects out of the crops and of the pair rules.
        mask_pattern: mask files below a scene folder: the ground-truth label image
            (default) or per-object masks with ``{object}`` in the pattern.
        mask_threshold: per-object masks: the largest pixel value that is background
            (one threshold for every object; unused with ``threshold_pattern``).
        threshold_pattern: per-object masks: each object's own threshold file below the
            scene folder, as the toolbox writes them (``masks/{object}.thresh.txt``: one
            confidence in 0..1; object = value / 65535 > it); None = ``mask_threshold``.
        min_area: an object is present in a frame with at least this many mask pixels
            (200: the toolbox's evaluation ignores smaller segments).
        padding: crop padding, a fraction of the object box's longer side.
        background: ``"keep"`` or an RGB triple filling non-object crop pixels.
        square: pad the crop box to a square (see :func:`objm.method.cropping.crop_from_mask`).
        close_ratio: easy views: centre distance at most this × the nearest-view spacing.
        close_max_angle: easy views: optical axes at most this many degrees apart.
        opposite_views: medium: the number of most-distant disjoint view pairs per scene.
        cache: keep the mask visibility index in the on-disk cache.

    Raises:
        ConfigError: an invalid option (one line naming it).
        DataError: no scenes under ``root`` (with the fetch command), or a malformed file.
    """

    match_by = "instance"

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        difficulty: str = "easy",
        n_problems: int = 200,
        classes: Sequence[str] | None = None,
        mask_pattern: str = DEFAULT_MASK_PATTERN,
        mask_threshold: float = 0,
        min_area: int = 200,
        padding: float = _DEFAULT_PADDING,
        background: str | Sequence[int] = "keep",
        square: bool = False,
        threshold_pattern: str | None = None,
        close_ratio: float = 1.5,
        close_max_angle: float = 25.0,
        opposite_views: int = 2,
        cache: bool = True,
    ) -> None:
        if difficulty not in DIFFICULTIES:
            raise ConfigError(f"difficulty={difficulty!r} is not valid for dataset 'apc'; "
                              f"use one of: {', '.join(DIFFICULTIES)}")
        if isinstance(n_problems, bool) or not isinstance(n_problems, int) or n_problems < 0:
            raise ConfigError(f"n_problems={n_problems!r} must be an integer >= 0")
        self.classes: list[str] = self._check_classes(classes)
        if "{frame" not in str(mask_pattern):
            raise ConfigError(f"mask_pattern={mask_pattern!r} must contain {{frame}} (e.g. {DEFAULT_MASK_PATTERN!r})")
        check_crop_options(padding=padding, background=background, min_area=min_area, square=square)
        if threshold_pattern in ("", None):
            threshold_pattern = None
        elif "{object" not in str(threshold_pattern) or "{object" not in str(mask_pattern):
            raise ConfigError(f"threshold_pattern={threshold_pattern!r} needs {{object}} in it and per-object masks "
                              f"(mask_pattern with {{object}}, now {mask_pattern!r})",
                              hint="e.g. mask_pattern='masks/frame-{frame:06d}.{object}.mask.png' "
                                   "threshold_pattern='masks/{object}.thresh.txt'")
        _check_number("close_ratio", close_ratio, 1.0, None, "e.g. 1.5")
        _check_number("close_max_angle", close_max_angle, 0.0, 180.0, "degrees, e.g. 25")
        _check_number("mask_threshold", mask_threshold, None, None, "a pixel value, e.g. 0")
        if isinstance(opposite_views, bool) or not isinstance(opposite_views, int) or opposite_views < 1:
            raise ConfigError(f"opposite_views={opposite_views!r} must be an integer >= 1")
        self.root = Path(root).expanduser() if root not in (None, "") else default_root()
        self.difficulty = difficulty
        self.mask_pattern, self.mask_threshold = str(mask_pattern), float(mask_threshold)
        self.threshold_pattern = None if threshold_pattern is None else str(threshold_pattern)
        self.min_area, self.padding, self.square = min_area, float(padding), bool(square)
        self.background = background if background == "keep" else [int(v) for v in background]
        self._tag = crop_tag(self.padding, self.background, _DEFAULT_PADDING) + ("|square" if self.square else "")
        if self.mask_pattern != DEFAULT_MASK_PATTERN:  # other masks (e.g. predicted ones) are other crops
            source = json.dumps([self.mask_pattern, self.mask_threshold, self.threshold_pattern])
            self._tag += f"|masks={hashlib.sha256(source.encode()).hexdigest()[:8]}"

        if not self.root.is_dir():
            raise DataError(f"APC data root {self.root} does not exist", hint=_fetch_hint(self.root))
        scenes = find_scenes(self.root, self.classes)
        if not scenes:
            raise DataError(f"no APC 'Shelf & Tote' scenes (folders with a cam.info.txt) under {self.root}",
                            hint=_fetch_hint(self.root))
        self.scenes: dict[str, ApcScene] = {s.id: s for s in scenes}
        index = visibility_index(scenes, self.mask_pattern, self.mask_threshold, cache=bool(cache),
                                 threshold_pattern=self.threshold_pattern)
        self._unreadable = sum(v is None for frames in index.values() for v in frames.values())
        self._visible = visible_sets(scenes, index, min_area)
        self.candidates: list[Candidate] = candidates(
            scenes, self._visible, difficulty, close_ratio=float(close_ratio),
            close_max_angle=float(close_max_angle), opposite_count=opposite_views)
        self.n_problems = min(n_problems, len(self.candidates))
        if not self.candidates:
            log.warning("dataset 'apc' (%s) has no %s pairs under %s", difficulty, difficulty, self.root)
        self._orders: dict[int, np.ndarray] = {}

    @staticmethod
    def _check_classes(classes: Sequence[str] | None) -> list[str]:
        if classes is None:
            return list(APC_OBJECTS)
        if isinstance(classes, str) or not all(isinstance(c, str) for c in classes):
            raise ConfigError(f"classes must be a list of APC object names, got {classes!r}")
        for name in classes:
            if name not in APC_OBJECTS:
                raise ConfigError(f"classes: {name!r} is not an APC 2016 object{did_you_mean(name, APC_OBJECTS)}")
        dup = [c for c, k in Counter(classes).items() if k > 1]
        if dup or not classes:
            raise ConfigError(f"classes must list each APC object once (repeated: {dup})" if dup
                              else "classes must not be empty")
        return list(classes)

    # ------------------------------------------------------------------ public API
    def __len__(self) -> int:
        return self.n_problems

    def problem_id(self, index: int) -> str:
        """The id of problem ``index`` (``"apc:hard/000042"``)."""
        return f"apc:{self.difficulty}/{index:06d}"

    def stats(self) -> dict[str, Any]:
        """Counts recorded in ``results.json`` (``dataset_stats``)."""
        envs = Counter(s.environment for s in self.scenes.values())
        return {"scenes": len(self.scenes), "shelf_scenes": envs["shelf"], "tote_scenes": envs["tote"],
                "candidate_pairs": len(self.candidates), "unreadable_mask_frames": self._unreadable}

    def problems(self, seed: int, *, start: int = 0, skip: Iterable[str] | None = None
                 ) -> Iterator[MatchingProblem | ProblemFailure]:
        """Yield problems ``start .. n_problems-1`` in index order.

        Args:
            seed: the seed (see the module docstring).
            start: the first index.
            skip: problem ids not to build (a resumed run's finished ones).

        Yields:
            :class:`~objm.types.MatchingProblem`, or :class:`~objm.types.ProblemFailure`
            for a problem whose image or mask is missing or unreadable.
        """
        done = set(skip or ())
        for i in range(max(0, int(start)), self.n_problems):
            if self.problem_id(i) not in done:
                yield self.problem(i, seed)

    def problem(self, index: int, seed: int) -> MatchingProblem | ProblemFailure:
        """Problem ``index`` alone (random access).

        Args:
            index: ``0 <= index < n_problems``.
            seed: the seed.

        Returns:
            The problem, or a :class:`~objm.types.ProblemFailure` naming the unreadable file.
        """
        if not 0 <= index < self.n_problems:
            raise IndexError(f"problem index {index} out of range 0..{self.n_problems - 1}")
        cand = self.candidates[int(self._order(seed)[index])]
        rng = np.random.default_rng([PROBLEM_VERSION, int(seed) & 0xFFFFFFFFFFFFFFFF,
                                     DIFFICULTIES.index(self.difficulty), index])
        a, b = self.scenes[cand.first], self.scenes[cand.second]
        if cand.frames is not None:
            fa, fb = cand.frames
        else:
            pairs = valid_frame_pairs(a, b, self._visible)
            fa, fb = pairs[int(rng.integers(len(pairs)))]
        sides = [(a, fa), (b, fb)]
        if rng.random() < 0.5:
            sides.reverse()
        pid = self.problem_id(index)
        try:
            source = self._crops(*sides[0], rng)
            target = self._crops(*sides[1], rng)
        except ImageFileError as exc:
            return ProblemFailure(id=pid, reason=exc.message, path=exc.path)
        meta: dict[str, Any] = {"difficulty": self.difficulty, "source": self._side_meta(*sides[0]),
                                "target": self._side_meta(*sides[1]),
                                "common_objects": sorted({c.label for c in source} & {c.label for c in target})}
        if a.id == b.id and a.centres is not None and a.axes is not None:
            i, j = a.frames.index(fa), a.frames.index(fb)
            cos = float(np.clip(a.axes[i] @ a.axes[j], -1.0, 1.0))
            meta["camera_distance_m"] = round(float(np.linalg.norm(a.centres[i] - a.centres[j])), 4)
            meta["view_angle_deg"] = round(float(np.degrees(np.arccos(cos))), 1)
        return MatchingProblem(id=pid, source=source, target=target, labels=self.classes,
                               match_by=self.match_by, meta=meta)

    def labelled_crops(self, seed: int) -> Iterator[Crop | ProblemFailure]:
        """Every visible object of every frame once, for ``objm classify`` (the paper's Table II).

        Walking frames directly reads each image once, where walking problems would read
        it once per pair it is in.

        Args:
            seed: unused (crops come scene by scene, frame by frame); part of the
                ``labelled_crops(seed)`` protocol.

        Yields:
            Crops, or a :class:`~objm.types.ProblemFailure` for a frame whose image or mask
            is unreadable (its id is ``apc:<scene>/frame-NNNNNN``).
        """
        for scene_id in sorted(self.scenes):
            scene = self.scenes[scene_id]
            for frame in scene.frames:
                if not self._visible[scene_id].get(frame):
                    continue
                try:
                    crops = self._crops(scene, frame, None)
                except ImageFileError as exc:
                    yield ProblemFailure(id=f"apc:{scene_id}/frame-{frame:06d}", reason=exc.message, path=exc.path)
                    continue
                yield from crops

    # ------------------------------------------------------------------ internals
    def _order(self, seed: int) -> np.ndarray:
        if seed not in self._orders:
            rng = np.random.default_rng([PROBLEM_VERSION, int(seed) & 0xFFFFFFFFFFFFFFFF,
                                         DIFFICULTIES.index(self.difficulty)])
            self._orders[seed] = rng.permutation(len(self.candidates))
        return self._orders[seed]

    @staticmethod
    def _side_meta(scene: ApcScene, frame: int) -> dict[str, Any]:
        return {"scene": scene.id, "frame": frame, "environment": scene.environment,
                "location": scene.location, "bin": scene.bin_id}

    def _crops(self, scene: ApcScene, frame: int, rng: np.random.Generator | None) -> list[Crop]:
        color = scene.path / COLOR_PATTERN.format(frame=frame)
        image = read_rgb(color)
        masks = object_masks(scene, frame, self.mask_pattern, self.mask_threshold, self.threshold_pattern)
        crops = []
        for obj, mask in masks.items():
            if mask.shape != image.shape[:2]:
                path = mask_path(scene, frame, self.mask_pattern, obj)
                raise ImageFileError(f"mask {path} is {mask.shape[1]}×{mask.shape[0]} but image {color} is "
                                     f"{image.shape[1]}×{image.shape[0]}", path)
            if int(mask.sum()) < self.min_area:
                continue  # occluded or out of view in this frame
            crops.append(crop_from_mask(image, mask, key=f"apc:{scene.id}/frame-{frame:06d}/{obj}{self._tag}",
                                        label=obj, instance=obj, padding=self.padding,
                                        background=self.background, min_area=self.min_area,
                                        square=self.square))
        if rng is None:  # file order (classification: no position to hide)
            return crops
        return [crops[k] for k in rng.permutation(len(crops))]

    # ------------------------------------------------------------------ download
    @classmethod
    def fetch(cls, root: str | os.PathLike | None = None, *, url: str = BENCHMARK_URL, sha256: str | None = None,
              md5: str | None = None, expected_size: int | None = None, progress: bool = True,
              keep_archive: bool = False, max_extract_bytes: int | str | None = None) -> dict[str, Any]:
        """Download and extract the published benchmark archive into ``root`` (``objm data fetch apc``).

        Rerunning resumes an interrupted download; a complete archive is not fetched again
        while it is kept.

        Args:
            root: where the data goes (``None`` = :func:`default_root`); then use
                ``dataset.root=ROOT``.
            url: the archive (a mirror may be given).
            sha256: expected SHA-256 of the archive (64 hex digits, as text), if known.
            md5: expected MD5 of the archive (32 hex digits), if known.
            expected_size: expected size in bytes, if known.
            progress: show a progress bar.
            keep_archive: keep the ``.zip`` after extracting it.
            max_extract_bytes: cap on the archive's uncompressed size (e.g. ``"200GiB"``);
                None: ``$OBJM_MAX_EXTRACT_BYTES`` or the default (:func:`objm.io.archive.max_extract_bytes`).

        Returns:
            A summary: ``scenes``, ``shelf_scenes``, ``tote_scenes`` found under ``root``.

        Raises:
            ConfigError: a malformed checksum, size or cap (before anything is downloaded).
            DataError: the download fails, or the archive holds no APC scenes.
        """
        from objm.io.download import download_file, extract_zip, validate_fetch_options

        checks = validate_fetch_options({"sha256": sha256, "md5": md5, "expected_size": expected_size,
                                         "max_extract_bytes": max_extract_bytes})
        root = Path(root).expanduser() if root not in (None, "") else default_root()
        root.mkdir(parents=True, exist_ok=True)
        name = Path(urlparse(url).path).name or "benchmark.zip"
        archive = download_file(url, root / name, sha256=checks["sha256"], md5=checks["md5"],
                                expected_size=checks["expected_size"], progress=progress)
        extract_zip(archive, root, max_bytes=checks["max_extract_bytes"])
        if not keep_archive:
            Path(archive).unlink(missing_ok=True)
        scenes = find_scenes(root)
        if not scenes:
            raise DataError(f"{url} extracted into {root} holds no APC scene (no folder with a cam.info.txt)",
                            hint="check the url, or pass a mirror: objm data fetch apc --root DIR url=URL")
        envs = Counter(s.environment for s in scenes)
        return {"scenes": len(scenes), "shelf_scenes": envs["shelf"], "tote_scenes": envs["tote"]}
