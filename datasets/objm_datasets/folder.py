"""``folder``: a user's own image pairs, e.g. a real robot's goal and current images (Table III).

A lab reproduces the paper's real-robot table on its own objects by photographing
scenes, masking the objects, and listing which image is the source (current) and
which the target (goal) of each problem::

    ROOT/
    ├── pairs.yaml                   # the problems (or pairs.csv, see below)
    └── scenes/
        └── <scene_id>/              # one image of one scene, e.g. goal_03, current_03a
            ├── rgb.png              # required: 8-bit colour image (or rgb.jpg)
            ├── depth.png            # optional: 16-bit depth in millimetres (kept with the
            │                        #   data; the benchmark does not read it)
            ├── objects.yaml         # required: every object in the image, see below
            └── masks/<object_id>.png    # one mask per object: non-zero pixels = the object
                — or instead —
                instances.png            # one instance-label image: pixel = object id, 0 = background

``objects.yaml`` maps each object id to its class (``label``) and to the physical
object (``instance``); twins — two different mugs — share a label, not an instance::

    mug_a: {label: mug, instance: mug_red}
    mug_b: {label: mug, instance: mug_blue}
    bowl:  {label: bowl, instance: bowl_ikea}

With ``instances.png`` the ids are the pixel values: ``1: {label: mug, instance: mug_red}``.

``pairs.yaml`` (``match_by``: ``instance`` = same-instance problems, only the same
physical object is a correct match; ``label`` = cross-instance, any object of the
class is)::

    match_by: instance               # default of every pair (default: instance)
    classes: [mug, bowl, banana]     # optional: the K labels (default: every label used)
    pairs:
      - {source: current_01, target: goal_01}
      - {source: twins_current_01, target: twins_goal_01, match_by: label}

``pairs.csv`` is the same as a table: a header ``source,target[,match_by]``, one pair a row.

One problem per pair, in file order (``n_problems`` caps the count; ``n_way`` does not apply:
a problem holds the objects its two images show, so ``objm run`` records ``n_way: null`` and
``objects_per_problem: {min, max, mean}``); the crops are the objects with at least ``min_area`` mask pixels, shuffled by ``(seed, pair)`` so
that list order carries no hint. Missing or unreadable images and masks, images larger
than ``OBJM_MAX_IMAGE_PIXELS`` and scene folders that do not exist become
:class:`~objm.types.ProblemFailure` s (the run records them and goes on); malformed
files are one-line errors naming the file: a YAML file with a duplicate key, a scene
whose ``objects.yaml`` gives two objects the same ``instance``, a greyscale ``rgb.png``
(save it as 8-bit RGB).
"""

from __future__ import annotations

import csv
import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from objm.method.cropping import check_crop_options, crop_from_mask
from objm.errors import ConfigError, DataError
from objm.io.images import image_info
from objm.types import MATCH_BY, Crop, MatchingProblem, ProblemFailure
from objm.io.strict_yaml import load_yaml
from objm_datasets._files import ImageFileError, crop_tag, did_you_mean, read_raw, read_rgb

__all__ = ["FolderDataset", "FolderObject", "FolderPair"]

log = logging.getLogger("objm.folder")

_DEFAULT_PADDING = 0.1
_FORMAT_HINT = ("lay it out as ROOT/scenes/<scene>/{rgb.png, objects.yaml, masks/<object>.png} and "
                "ROOT/pairs.yaml (see conf/dataset/folder.yaml)")


@dataclass(frozen=True)
class FolderObject:
    """One object of a scene (an ``objects.yaml`` entry)."""

    id: str
    label: str
    instance: str


@dataclass(frozen=True)
class FolderPair:
    """One problem: ``source`` and ``target`` scene ids and how matches are decided."""

    source: str
    target: str
    match_by: str


class FolderDataset:
    """Matching problems from a documented folder of scenes and pairs (see the module docstring).

    Args:
        root: the folder holding ``scenes/`` and the pairs file.
        pairs: the pairs file, relative to ``root`` (default: ``pairs.yaml``, else ``pairs.csv``).
        match_by: default of pairs that name none, overriding the file's default
            (``instance`` or ``label``; ``None``: the file's, else ``instance``).
        classes: the K labels (``None``: the pairs file's ``classes``, else every label used).
        n_problems: the most problems (the first pairs of the file); ``None`` = all.
        min_area: objects with fewer mask pixels are left out of that image.
        padding: crop padding, a fraction of the object box's longer side.
        background: ``"keep"`` or an RGB triple filling non-object crop pixels.
        square: pad each crop box to a square (:func:`objm.method.cropping.crop_from_mask`).

    Raises:
        DataError: no or a missing root, a missing pairs file or ``scenes/`` folder, a YAML file
            with a duplicate key, a malformed ``objects.yaml`` (or one giving two objects the
            same instance), masks and ``objects.yaml`` that disagree, a greyscale ``rgb.png``,
            or a label not in ``classes`` — one line naming the file. A pair naming a scene
            folder that does not exist is no error: its problem is a
            :class:`~objm.types.ProblemFailure`.
        ConfigError: an invalid option.
    """

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        pairs: str | None = None,
        match_by: str | None = None,
        classes: Sequence[str] | None = None,
        n_problems: int | None = None,
        min_area: int = 64,
        padding: float = _DEFAULT_PADDING,
        background: str | Sequence[int] = "keep",
        square: bool = False,
    ) -> None:
        if root in (None, ""):
            # A data error, like a missing folder: the config is fine, the data is not given yet.
            raise DataError("dataset 'folder' needs a root folder of scenes and pairs",
                            hint="set dataset.root=DIR, laid out as conf/dataset/folder.yaml describes")
        if match_by is not None and match_by not in MATCH_BY:
            raise ConfigError(f"match_by={match_by!r} must be one of: {', '.join(MATCH_BY)}")
        if n_problems is not None and (isinstance(n_problems, bool) or not isinstance(n_problems, int)
                                       or n_problems < 0):
            raise ConfigError(f"n_problems={n_problems!r} must be an integer >= 0 or null (all pairs)")
        check_crop_options(padding=padding, background=background, min_area=min_area, square=square)
        self.square = bool(square)
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise DataError(f"folder dataset root {self.root} does not exist", hint=_FORMAT_HINT)
        self.min_area, self.padding = min_area, float(padding)
        self.background = background if background == "keep" else [int(v) for v in background]
        self._tag = crop_tag(self.padding, self.background, _DEFAULT_PADDING) + ("|square" if self.square else "")

        self.pairs_path = self._pairs_path(pairs)
        file_classes, self.pairs = self._read_pairs(self.pairs_path, match_by)
        self.objects: dict[str, list[FolderObject]] = {}
        self._masks: dict[str, str] = {}  # scene -> "masks" or "instances"
        for scene in dict.fromkeys(s for p in self.pairs for s in (p.source, p.target)):
            if scene in self._missing:
                log.warning("%s; its pairs are recorded as failures", self._missing[scene])
                continue
            self.objects[scene], self._masks[scene] = self._read_scene(scene)
            self._check_colour(scene)
        used = sorted({o.label for objs in self.objects.values() for o in objs})
        chosen = classes if classes is not None else file_classes
        if chosen is None:
            self.classes: list[str] = used
        else:
            if isinstance(chosen, str) or not all(isinstance(c, str) for c in chosen):
                raise ConfigError(f"classes must be a list of class names, got {chosen!r}")
            self.classes = list(dict.fromkeys(chosen))
            for scene, objs in self.objects.items():
                for o in objs:
                    if o.label not in self.classes:
                        raise DataError(f"{self._scene_dir(scene) / 'objects.yaml'}: object {o.id!r} has label "
                                        f"{o.label!r}, which is not in classes{did_you_mean(o.label, self.classes)}")
        self.n_problems = len(self.pairs) if n_problems is None else min(n_problems, len(self.pairs))

    # ------------------------------------------------------------------ reading the folder
    def _scene_dir(self, scene: str) -> Path:
        return self.root / "scenes" / scene

    def _pairs_path(self, pairs: str | None) -> Path:
        if pairs not in (None, ""):
            path = self.root / str(pairs)
            if not path.is_file():
                raise DataError(f"pairs file {path} does not exist", hint=_FORMAT_HINT)
            return path
        for name in ("pairs.yaml", "pairs.yml", "pairs.csv"):
            if (self.root / name).is_file():
                return self.root / name
        raise DataError(f"no pairs.yaml or pairs.csv in {self.root}", hint=_FORMAT_HINT)

    def _read_pairs(self, path: Path, match_by: str | None) -> tuple[list[str] | None, list[FolderPair]]:
        classes = None
        if path.suffix == ".csv":
            try:  # utf-8-sig: spreadsheet programs start a UTF-8 CSV with a byte-order mark
                with path.open(newline="", encoding="utf-8-sig") as fh:
                    lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
            except OSError as exc:
                raise DataError(f"cannot read {path}: {exc.strerror or exc}") from exc
            except UnicodeDecodeError:
                raise DataError(f"{path}: not UTF-8 text; save it as UTF-8 CSV") from None
            reader = csv.DictReader(lines, skipinitialspace=True)
            header = [f.strip() for f in reader.fieldnames or []]
            if not {"source", "target"} <= set(header):
                raise DataError(f"{path}: the first row must be the header source,target[,match_by]")
            repeated = sorted({f for f in header if header.count(f) > 1})
            if repeated:
                raise DataError(f"{path}: the header names column {repeated[0]!r} twice; keep one")
            entries: list[Any] = [{k.strip(): (v or "").strip() for k, v in r.items() if k} for r in reader]
            file_default = None
        else:
            data = load_yaml(path)  # a duplicate key is an error, never "last one wins"
            if isinstance(data, list):
                data = {"pairs": data}
            if not isinstance(data, dict) or not isinstance(data.get("pairs"), list):
                raise DataError(f"{path}: expected a mapping with a 'pairs:' list of {{source: …, target: …}}")
            entries, file_default, classes = data["pairs"], data.get("match_by"), data.get("classes")
            if file_default is not None and file_default not in MATCH_BY:
                raise DataError(f"{path}: match_by: {file_default!r} must be one of: {', '.join(MATCH_BY)}")
        default = match_by or file_default or "instance"
        scenes = sorted(p.name for p in (self.root / "scenes").iterdir() if p.is_dir()) \
            if (self.root / "scenes").is_dir() else []
        if entries and not (self.root / "scenes").is_dir():
            raise DataError(f"{path}: there is no scenes/ folder in {self.root}", hint=_FORMAT_HINT)
        pairs = []
        self._missing: dict[str, str] = {}  # scene -> why its problems fail
        for n, e in enumerate(entries, 1):
            if not isinstance(e, dict) or not isinstance(e.get("source"), (str, int)) \
                    or not isinstance(e.get("target"), (str, int)):
                raise DataError(f"{path}: pair {n} must have a source and a target scene, got {e!r}")
            src, tgt, how = str(e["source"]), str(e["target"]), e.get("match_by") or default
            if how not in MATCH_BY:
                raise DataError(f"{path}: pair {n}: match_by {how!r} must be one of: {', '.join(MATCH_BY)}")
            for scene in (src, tgt):
                if scene not in scenes:  # like a missing image: a recorded failure, the run goes on
                    self._missing.setdefault(scene, f"{path}: pair {n}: no scene folder {scene!r} in "
                                                    f"{self.root / 'scenes'}{did_you_mean(scene, scenes)}")
            if src == tgt:
                raise DataError(f"{path}: pair {n}: source and target are the same scene {src!r}")
            pairs.append(FolderPair(src, tgt, how))
        if not pairs:
            raise DataError(f"{path}: lists no pairs")
        return classes, pairs

    def _read_scene(self, scene: str) -> tuple[list[FolderObject], str]:
        folder = self._scene_dir(scene)
        path = folder / "objects.yaml"
        if not path.is_file():
            raise DataError(f"scene {scene!r} has no objects.yaml ({path})", hint=_FORMAT_HINT)
        data = load_yaml(path)  # a duplicate object id is an error, never "last one wins"
        if not isinstance(data, dict) or not data:
            raise DataError(f"{path}: expected a mapping object_id -> {{label: …, instance: …}}")
        objects = []
        for oid, entry in data.items():
            if not isinstance(entry, dict) or not all(isinstance(entry.get(k), (str, int)) and str(entry.get(k))
                                                      for k in ("label", "instance")):
                raise DataError(f"{path}: object {oid!r} needs a label and an instance, e.g. "
                                f"{{label: mug, instance: mug_red}}; got {entry!r}")
            objects.append(FolderObject(str(oid), str(entry["label"]), str(entry["instance"])))
        by_id: dict[str, FolderObject] = {}
        by_instance: dict[str, FolderObject] = {}
        for o in objects:
            if o.id in by_id:  # e.g. 1 and '1': two YAML keys, one object id
                raise DataError(f"{path}: object id {o.id!r} is given twice; keep one")
            if o.instance in by_instance:
                raise DataError(f"{path}: objects {by_instance[o.instance].id!r} and {o.id!r} are both instance "
                                f"{o.instance!r}; one physical object appears once in an image (twins share "
                                "a label, not an instance)")
            by_id[o.id], by_instance[o.instance] = o, o
        has_masks, has_labels = (folder / "masks").is_dir(), (folder / "instances.png").is_file()
        if has_masks and has_labels:
            raise DataError(f"scene {scene!r} has both masks/ and instances.png; keep one ({folder})")
        if has_labels:
            bad = [o.id for o in objects if not (o.id.isdigit() and 0 < int(o.id) < 65536)]
            if bad:
                raise DataError(f"{path}: with instances.png the object ids are its pixel values 1..65535; "
                                f"{bad[0]!r} is not one")
            return objects, "instances"
        if not has_masks:
            raise DataError(f"scene {scene!r} has neither masks/ nor instances.png ({folder})", hint=_FORMAT_HINT)
        files = {p.stem for p in (folder / "masks").iterdir() if p.suffix.lower() == ".png"}
        ids = [o.id for o in objects]
        extra = sorted(files - set(ids))
        if extra:
            raise DataError(f"{folder / 'masks' / (extra[0] + '.png')}: object {extra[0]!r} is not in {path}"
                            f"{did_you_mean(extra[0], ids)}")
        for oid in ids:
            if oid not in files:
                raise DataError(f"{path} lists object {oid!r} but {folder / 'masks' / (oid + '.png')} is missing")
        return objects, "masks"

    def _check_colour(self, scene: str) -> None:
        """Refuse a greyscale scene image (read from its header; a missing one fails later)."""
        path = self._rgb_path(scene)
        try:
            info = image_info(path) if path.is_file() else None
        except (OSError, DataError):
            info = None  # unreadable or too large: that problem is recorded as a failure
        if info is not None and info.grey:
            raise DataError(f"{path} is a greyscale image; the folder dataset needs colour: save it as 8-bit RGB")

    # ------------------------------------------------------------------ public API
    def __len__(self) -> int:
        return self.n_problems

    def problem_id(self, index: int) -> str:
        """The id of problem ``index`` (``"folder:0003/current_03->goal_03"``)."""
        p = self.pairs[index]
        return f"folder:{index:04d}/{p.source}->{p.target}"

    def problems(self, seed: int, *, skip: Iterable[str] | None = None) -> Iterator[MatchingProblem | ProblemFailure]:
        """Yield one problem per pair (the first ``n_problems``), in file order.

        Args:
            seed: shuffles the crop order of each side (problem ``i`` depends on (seed, ``i``)).
            skip: problem ids not to build.

        Yields:
            :class:`~objm.types.MatchingProblem`, or :class:`~objm.types.ProblemFailure`
            for a pair whose image or mask is missing or unreadable.
        """
        done = set(skip or ())
        for i in range(self.n_problems):
            if self.problem_id(i) not in done:
                yield self.problem(i, seed)

    def problem(self, index: int, seed: int) -> MatchingProblem | ProblemFailure:
        """Problem ``index`` alone.

        Returns:
            The problem, or a :class:`~objm.types.ProblemFailure` naming the unreadable file.
        """
        pair = self.pairs[index]
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, index])
        pid = self.problem_id(index)
        for scene in (pair.source, pair.target):
            if scene in self._missing:
                return ProblemFailure(id=pid, reason=self._missing[scene], path=str(self._scene_dir(scene)))
        try:
            source, target = self._crops(pair.source, rng), self._crops(pair.target, rng)
        except ImageFileError as exc:
            return ProblemFailure(id=pid, reason=exc.message, path=exc.path)
        meta = {"source": {"scene": pair.source}, "target": {"scene": pair.target}, "pair": index + 1}
        return MatchingProblem(id=pid, source=source, target=target, labels=self.classes,
                               match_by=pair.match_by, meta=meta)

    # ------------------------------------------------------------------ crops
    def _rgb_path(self, scene: str) -> Path:
        folder = self._scene_dir(scene)
        jpg = folder / "rgb.jpg"
        return jpg if jpg.is_file() and not (folder / "rgb.png").is_file() else folder / "rgb.png"

    def _masks_of(self, scene: str, objects: list[FolderObject]) -> dict[str, tuple[np.ndarray, Path]]:
        folder = self._scene_dir(scene)
        if self._masks[scene] == "masks":
            out = {}
            for o in objects:
                path = folder / "masks" / f"{o.id}.png"
                m = read_raw(path)
                out[o.id] = ((m.max(axis=2) if m.ndim == 3 else m) > 0, path)
            return out
        path = folder / "instances.png"
        label = read_raw(path)
        label = label[..., 0] if label.ndim == 3 else label
        known = {int(o.id) for o in objects}
        extra = sorted(set(np.unique(label).tolist()) - known - {0})
        if extra:
            raise DataError(f"{path}: pixel value {extra[0]} is no object of {folder / 'objects.yaml'}")
        return {o.id: (label == int(o.id), path) for o in objects}

    def _crops(self, scene: str, rng: np.random.Generator) -> list[Crop]:
        objects = self.objects[scene]
        rgb_path = self._rgb_path(scene)
        image = read_rgb(rgb_path)
        masks = self._masks_of(scene, objects)
        # Keys are embedding-cache keys: a digest of where the image is and when it was
        # written keeps another lab's "goal_01" (or a re-shot one) from reusing embeddings.
        st = rgb_path.stat()
        digest = hashlib.sha1(f"{self.root.resolve()}|{scene}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:8]
        crops = []
        for o in objects:
            mask, path = masks[o.id]
            if mask.shape != image.shape[:2]:
                raise ImageFileError(f"mask {path} is {mask.shape[1]}×{mask.shape[0]} but image {rgb_path} is "
                                     f"{image.shape[1]}×{image.shape[0]}", path)
            if int(mask.sum()) < self.min_area:
                continue  # not visible (enough) in this image
            crops.append(crop_from_mask(image, mask, key=f"folder:{scene}/{o.id}@{digest}{self._tag}",
                                        label=o.label, instance=o.instance, padding=self.padding,
                                        background=self.background, min_area=self.min_area,
                                        square=self.square))
        return [crops[k] for k in rng.permutation(len(crops))]
