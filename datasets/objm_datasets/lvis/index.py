"""The LVIS prepare step: index the annotation JSON once, keep a compact ``.npz`` on disk.

Building an index streams the annotation file (:mod:`objm_datasets.lvis.json`), keeping
four numbers and a byte span per annotation; applies the protocol's rules to the selected
classes; then re-reads only the kept annotations to turn their segmentations (polygons,
or RLE — compressed or not) into compressed RLE with pycocotools. The result — a few MB
for the paper's ~36,000 instances — is written next to the annotation file (or, if that
folder is read-only, in ``cache_dir("lvis", "index")``) under a name keyed by the file's
size and mtime, the class list, ``min_area`` and :data:`INDEX_VERSION`: a later run loads
it in milliseconds and never parses the JSON again.

Rules (paper, Sec. IV): an annotation is kept when its category is a selected class and its
``area`` (the mask area LVIS records, in pixels) is at least ``min_area``; of the kept
annotations of one class in one image only the *first instance* — the one with the lowest
annotation id — stays. A segmentation that decodes to an empty mask counts as failing the
area rule (so the next instance of that image, if any, is its first).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import logging
import re
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from objm.errors import ConfigError, DataError
from objm.io.atomic import atomic_open
from objm.paths import cache_dir
from objm_datasets.lvis.json import fix_text, read_span, stream_top_level

__all__ = ["INDEX_VERSION", "LvisIndex", "build_index", "load_or_build_index", "index_paths", "resolve_classes"]

log = logging.getLogger("objm.lvis")

#: Bump when the index's content or rules change (old index files are then ignored).
INDEX_VERSION = 1
_SAFE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass
class LvisIndex:
    """The kept instances of the selected classes, in compact arrays.

    Crops are sorted by class (in ``classes`` order), then annotation id.

    Attributes:
        classes: the selected LVIS category names (the dataset's K labels).
        class_of: (N,) class position of each crop.
        ann_id: (N,) LVIS annotation id of each crop.
        image_idx: (N,) row of each crop's image in the image arrays.
        area: (N,) annotation area (pixels).
        rle_offsets: (N+1,) start of each crop's compressed RLE counts in ``rle_bytes``.
        rle_bytes: packed compressed RLE counts (pycocotools' string form).
        image_id: (M,) COCO image ids.
        image_file: (M,) image path relative to the root, e.g. ``train2017/000000391895.jpg``.
        image_hw: (M, 2) image height and width from the annotation file.
        meta: provenance and counts (source file, rules, per-class counts).
    """

    classes: list[str]
    class_of: np.ndarray
    ann_id: np.ndarray
    image_idx: np.ndarray
    area: np.ndarray
    rle_offsets: np.ndarray
    rle_bytes: np.ndarray
    image_id: np.ndarray
    image_file: np.ndarray
    image_hw: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    by_class: list[np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        bounds = np.searchsorted(self.class_of, np.arange(len(self.classes) + 1))
        self.by_class = [np.arange(bounds[k], bounds[k + 1]) for k in range(len(self.classes))]

    def __len__(self) -> int:
        return int(self.ann_id.shape[0])

    def rle(self, crop: int) -> dict[str, Any]:
        """The pycocotools RLE of crop row ``crop`` (decode with ``pycocotools.mask.decode``)."""
        raw = self.rle_bytes[self.rle_offsets[crop]:self.rle_offsets[crop + 1]].tobytes()
        h, w = self.image_hw[self.image_idx[crop]]
        return {"size": [int(h), int(w)], "counts": raw}

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything as named arrays (what the ``.npz`` holds)."""
        return {
            "classes": np.array(self.classes, dtype=str), "class_of": self.class_of, "ann_id": self.ann_id,
            "image_idx": self.image_idx, "area": self.area, "rle_offsets": self.rle_offsets,
            "rle_bytes": self.rle_bytes, "image_id": self.image_id, "image_file": self.image_file,
            "image_hw": self.image_hw, "meta": np.array(json.dumps(self.meta)),
        }


def _suggest(name: str, categories: list[dict[str, Any]]) -> str:
    names = [c["name"] for c in categories]
    for c in categories:  # a synonym is not the name, but it tells which name is meant
        if name in c["synonyms"] and name != c["name"]:
            return f"; '{name}' is a synonym of {c['name']!r}"
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def resolve_classes(classes: Sequence[str], categories: list[dict[str, Any]], path: Path) -> list[int]:
    """Category ids of exact LVIS category names.

    Args:
        classes: LVIS category names (``name`` field, e.g. ``orange_(fruit)``).
        categories: the file's categories (``id``, ``name``, ``synonyms``).
        path: the annotation file, for messages.

    Returns:
        The ids, in ``classes`` order.

    Raises:
        ConfigError: one line naming the first unknown (or repeated) name and close matches.
    """
    by_name = {c["name"]: c["id"] for c in categories}
    seen: set[str] = set()
    ids = []
    for name in classes:
        if name in seen:
            raise ConfigError(f"LVIS class {name!r} is listed twice in dataset.classes")
        seen.add(name)
        if name not in by_name:
            raise ConfigError(f"unknown LVIS class {name!r}: not a category name in {path}{_suggest(name, categories)}")
        ids.append(by_name[name])
    return ids


def _image_file(info: dict[str, Any], path: Path) -> str:
    """Where an image lives under the root: ``<folder>/<file>`` from its ``coco_url``.

    LVIS val images come from COCO train2017 *and* val2017, so the folder is read from the
    URL (``http://images.cocodataset.org/train2017/000000391895.jpg``), not from the split.
    """
    url = info.get("coco_url")
    if isinstance(url, str) and url.count("/") >= 2:
        url = fix_text(url)
        folder, name = url.rstrip("/").split("/")[-2:]
        parts = [folder, name]
    elif isinstance(info.get("file_name"), str):  # COCO-style files without coco_url
        parts = fix_text(info["file_name"]).replace("\\", "/").split("/")
    else:
        raise DataError(f"{path}: image {info.get('id')!r} has neither 'coco_url' nor 'file_name'")
    if not all(_SAFE_NAME.match(p) and p not in (".", "..") for p in parts):
        raise DataError(f"{path}: image {info.get('id')!r} has an unsafe file name {'/'.join(parts)!r}")
    return "/".join(parts)


def _to_rle(seg: Any, h: int, w: int, ann: int, path: Path) -> dict[str, Any] | None:
    """Compressed RLE of an LVIS segmentation, or None when it describes no pixel."""
    from pycocotools import mask as mask_utils

    try:
        if isinstance(seg, list):  # polygons: [[x0, y0, x1, y1, ...], ...]
            polys = [[float(v) for v in p] for p in seg if isinstance(p, list) and len(p) >= 6 and len(p) % 2 == 0]
            if not polys:
                return None
            rle = mask_utils.merge(mask_utils.frPyObjects(polys, h, w))
        elif isinstance(seg, dict) and "counts" in seg and "size" in seg:
            if [int(v) for v in seg["size"]] != [h, w]:
                return None  # a mask of another image size cannot be this image's object
            if isinstance(seg["counts"], list):  # uncompressed RLE
                rle = mask_utils.frPyObjects(seg, h, w)
            else:
                counts = seg["counts"].encode("ascii") if isinstance(seg["counts"], str) else seg["counts"]
                rle = {"size": [h, w], "counts": bytes(counts)}
        else:
            raise TypeError("neither polygons nor RLE")
        return rle if int(mask_utils.area(rle)) > 0 else None
    except (TypeError, ValueError, KeyError, UnicodeEncodeError) as exc:
        raise DataError(f"{path}: annotation {ann} has an invalid segmentation ({exc})") from None


def build_index(path: str | Path, classes: Sequence[str], min_area: float, *, show_progress: bool = True) -> LvisIndex:
    """Index an LVIS annotation file for ``classes`` (see the module docstring for the rules).

    Args:
        path: ``lvis_v1_<split>.json``.
        classes: exact LVIS category names.
        min_area: the least annotation ``area`` kept (pixels; the paper: 32² = 1024).
        show_progress: draw a progress bar while the file is read.

    Returns:
        The :class:`LvisIndex`.

    Raises:
        DataError: naming the file, if it is malformed or not an LVIS annotation file.
        ConfigError: naming the class, if a class is not one of its categories.
    """
    from objm.console import progress

    path = Path(path)
    t0 = time.perf_counter()
    ids, imgs, cats, areas, starts, ends = (array("q"), array("q"), array("q"), array("d"), array("q"), array("q"))
    image_info: dict[int, dict[str, Any]] = {}
    categories: list[dict[str, Any]] = []
    size = path.stat().st_size
    bar = progress(transient=True)
    task = bar.add_task(f"indexing {path.name}", total=size)

    def handle(key: str, el: Any, start: int, end: int) -> None:
        if not isinstance(el, dict):
            raise DataError(f"{path}: an element of '{key}' is not an object (at byte {start})")
        try:
            if key == "annotations":
                # Read every field before appending any, so the arrays stay aligned.
                values = el["id"], el["image_id"], el["category_id"], float(el["area"])
                ids.append(values[0])
                imgs.append(values[1])
                cats.append(values[2])
                areas.append(values[3])
                starts.append(start)
                ends.append(end)
                if len(ids) % 20000 == 0:
                    bar.update(task, completed=end)
            elif key == "images":
                # Only what the index needs: LVIS image records also carry long per-image lists.
                image_info[int(el["id"])] = {"id": el["id"], "height": int(el["height"]), "width": int(el["width"]),
                                             "coco_url": el.get("coco_url"), "file_name": el.get("file_name")}
            else:
                categories.append({"id": int(el["id"]), "name": fix_text(el["name"]),
                                   "synonyms": [fix_text(s) for s in el.get("synonyms", [])],
                                   "image_count": el.get("image_count")})
        except KeyError as exc:
            raise DataError(f"{path}: an element of '{key}' (at byte {start}) has no {exc} field") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise DataError(f"{path}: an element of '{key}' (at byte {start}) has a bad value ({exc})") from None

    with bar if show_progress else _Null():
        rest = stream_top_level(path, {"annotations", "images", "categories"}, handle)
    for key in ("annotations", "images", "categories"):
        if key not in rest:
            raise DataError(f"{path}: not an LVIS annotation file (no '{key}' list)")
    class_ids = resolve_classes(list(classes), categories, path)
    ann, img, cat, area = (np.frombuffer(a, dtype=np.int64 if a.typecode == "q" else np.float64)
                           for a in (ids, imgs, cats, areas))
    start_arr, end_arr = np.frombuffer(starts, np.int64), np.frombuffer(ends, np.int64)
    pos_of = {cid: k for k, cid in enumerate(class_ids)}
    candidates = np.flatnonzero(np.isin(cat, class_ids) & (area >= float(min_area)))
    rles: dict[int, dict[str, Any]] = {}
    invalid = 0
    with open(path, "rb") as fh:
        while True:
            order = candidates[np.lexsort((ann[candidates], cat[candidates], img[candidates]))]
            first = np.ones(order.size, dtype=bool)
            first[1:] = (img[order][1:] != img[order][:-1]) | (cat[order][1:] != cat[order][:-1])
            kept = order[first]
            bad = []
            for row in sorted(int(r) for r in kept if int(r) not in rles):  # file order: sequential reads
                el = read_span(fh, int(start_arr[row]), int(end_arr[row]), path)
                info = image_info.get(int(img[row]))
                if info is None:
                    raise DataError(f"{path}: annotation {int(ann[row])} refers to image {int(img[row])}, "
                                    "which is not in 'images'")
                h, w = int(info["height"]), int(info["width"])
                rle = _to_rle(el.get("segmentation"), h, w, int(ann[row]), path)
                if rle is None:
                    bad.append(row)
                else:
                    rles[row] = rle
            if not bad:
                break
            invalid += len(bad)  # the next instance of that image and class becomes its first
            candidates = np.setdiff1d(candidates, np.array(bad, dtype=np.int64))
    kept = kept[np.lexsort((ann[kept], [pos_of[int(c)] for c in cat[kept]]))]
    uniq_imgs = sorted({int(i) for i in img[kept]})
    img_row = {iid: k for k, iid in enumerate(uniq_imgs)}
    counts = [rles[int(r)]["counts"] for r in kept]
    offsets = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum([len(c) for c in counts], out=offsets[1:])
    index = LvisIndex(
        classes=list(classes),
        class_of=np.array([pos_of[int(c)] for c in cat[kept]], dtype=np.int16),
        ann_id=ann[kept].copy(),
        image_idx=np.array([img_row[int(i)] for i in img[kept]], dtype=np.int32),
        area=area[kept].astype(np.float32),
        rle_offsets=offsets,
        rle_bytes=np.frombuffer(b"".join(counts), dtype=np.uint8).copy(),
        image_id=np.array(uniq_imgs, dtype=np.int64),
        image_file=np.array([_image_file(image_info[i], path) for i in uniq_imgs], dtype=str),
        image_hw=np.array([[int(image_info[i]["height"]), int(image_info[i]["width"])] for i in uniq_imgs],
                          dtype=np.int32).reshape(-1, 2),
        meta={},
    )
    index.meta = _meta(path, classes, min_area, index, categories, class_ids, len(ids), len(image_info),
                       invalid, time.perf_counter() - t0)
    return index


def _meta(path: Path, classes: Sequence[str], min_area: float, index: LvisIndex, categories: list[dict[str, Any]],
          class_ids: list[int], n_ann: int, n_img: int, invalid: int, seconds: float) -> dict[str, Any]:
    counted = [c for c in categories if isinstance(c.get("image_count"), int)]
    rank = {c["id"]: r + 1 for r, c in enumerate(sorted(counted, key=lambda c: (-c["image_count"], c["id"])))}
    st = path.stat()
    return {
        "version": INDEX_VERSION, "source": str(path.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns,
        "classes": list(classes), "min_area": min_area, "annotations_in_file": n_ann, "images_in_file": n_img,
        "instances": len(index), "images": int(index.image_id.shape[0]), "invalid_segmentations": invalid,
        "per_class": {name: int(len(rows)) for name, rows in zip(index.classes, index.by_class)},
        "image_count_rank": {name: rank.get(cid) for name, cid in zip(classes, class_ids)},
        "build_seconds": round(seconds, 3),
    }


class _Null:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> None:
        return None


def _key(path: Path, classes: Sequence[str], min_area: float) -> str:
    st = path.stat()
    payload = json.dumps({"v": INDEX_VERSION, "size": st.st_size, "mtime_ns": st.st_mtime_ns,
                          "classes": list(classes), "min_area": float(min_area)})
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def index_paths(path: str | Path, classes: Sequence[str], min_area: float, index_dir: str | Path | None = None) -> list[Path]:
    """Where the index of ``path`` for these rules is looked for, in order (the first writable one is used).

    Args:
        path: the annotation file.
        classes: the class list.
        min_area: the area rule.
        index_dir: an explicit folder (then the only place).

    Returns:
        Candidate ``.npz`` paths: next to the data (``<folder>/.objm-index/``), then the cache.
    """
    path = Path(path)
    key = _key(path, classes, min_area)
    name = f"{path.stem}-{key}.npz"
    if index_dir is not None:
        return [Path(index_dir) / name]
    where = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]  # two roots never share a cache entry
    return [path.parent / ".objm-index" / name, cache_dir("lvis", "index") / f"{path.stem}-{where}-{key}.npz"]


def _load(file: Path) -> LvisIndex:
    with np.load(file, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(str(data.pop("meta")))
    classes = [str(c) for c in data.pop("classes")]
    return LvisIndex(classes=classes, meta=meta, **data)


def load_or_build_index(path: str | Path, classes: Sequence[str], min_area: float, *,
                        index_dir: str | Path | None = None, show_progress: bool = True) -> tuple[LvisIndex, str, Path | None]:
    """The index of ``path`` for these rules: loaded if one was written before, else built and written.

    Args:
        path: the annotation file.
        classes: exact LVIS category names.
        min_area: the area rule.
        index_dir: where to keep the index (default: next to the data, else the cache).
        show_progress: progress bar while building.

    Returns:
        ``(index, "loaded" | "built", file)``; ``file`` is None when no place was writable.
    """
    path = Path(path)
    candidates = index_paths(path, classes, min_area, index_dir)
    for file in candidates:
        if file.is_file():
            try:
                index = _load(file)
                if index.meta.get("version") == INDEX_VERSION and index.classes == list(classes):
                    return index, "loaded", file
            except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError) as exc:
                log.warning("ignoring unreadable LVIS index %s (%s); rebuilding it", file, exc)
    index = build_index(path, classes, min_area, show_progress=show_progress)
    for file in candidates:
        try:
            with atomic_open(file, "wb") as fh:
                np.savez(fh, **index.arrays())
            return index, "built", file
        except OSError as exc:  # a read-only data folder: try the cache instead
            log.info("cannot write the LVIS index to %s (%s)", file, exc)
    log.warning("no writable place for the LVIS index; it will be built again next time")
    return index, "built", None
