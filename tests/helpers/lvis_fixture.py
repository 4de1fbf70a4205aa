"""A tiny LVIS v1 dataset in the published format, for tests: annotation JSON + COCO image folders.

The layout is what ``objm data fetch lvis`` leaves: ``ROOT/lvis_v1_<split>.json`` and
``ROOT/<train2017|val2017>/<12-digit id>.jpg``, with images, annotations and categories
carrying LVIS v1's fields. Segmentations mix polygons (LVIS's own form), uncompressed RLE
and compressed RLE. Each object is painted in its class's colour so colour matchers work.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

H, W = 120, 160  # small images keep tests fast; objects of 40x40 = 1600 px pass min_area=1024


def _colour(k: int) -> tuple[int, int, int]:
    rng = np.random.default_rng(1000 + k)
    return tuple(int(v) for v in rng.integers(30, 230, size=3))


def _square(x: float, y: float, s: float) -> list[float]:
    return [x, y, x + s, y, x + s, y + s, x, y + s]


def make_lvis(root: Path, *, classes: list[str], split: str = "train", n_images: int = 30, extra_names=("person",),
              write_images: bool = True) -> dict[str, Any]:
    """Write an LVIS-format fixture; return the JSON content plus what the rules must keep.

    Every image holds four objects, one per quadrant, of classes ``(4i + j) % K``, so each class
    appears in ``4 n_images / K`` different images. On top of that, image 0 holds a second,
    later instance of its first class (the first-instance rule drops it), a small (< 32²)
    instance with a *lower* id of its second class (the area rule drops it, the big one stays),
    and image 1 an object of an unselected category.

    Args:
        root: the data folder (created).
        classes: the category names of the selected classes (ids 1..K).
        split: ``train`` or ``val``: the file name; val images alternate train2017/val2017 folders.
        n_images: number of images.
        extra_names: unselected categories also listed.
        write_images: write the JPEGs (off: only the JSON).

    Returns:
        ``{"json": path, "data": content, "dropped_small": ann id, "dropped_second": ann id}``.
    """
    import cv2
    from pycocotools import mask as mask_utils

    root.mkdir(parents=True, exist_ok=True)
    names = list(classes) + list(extra_names)
    categories = [{"id": k + 1, "name": n, "synonyms": [n], "def": f"a {n}", "synset": f"{n}.n.01",
                   "frequency": "f", "image_count": 1000 - k, "instance_count": 2000 - k}
                  for k, n in enumerate(names)]
    images, annotations = [], []
    next_id = [100]

    def add(img_id: int, cat: int, seg: Any, canvas: np.ndarray | None, low_id: int | None = None) -> int:
        if isinstance(seg, list):
            rle = mask_utils.merge(mask_utils.frPyObjects(seg, H, W))
        elif isinstance(seg["counts"], list):
            rle = mask_utils.frPyObjects(seg, H, W)
        else:
            rle = {"size": seg["size"], "counts": seg["counts"].encode()}
        m = mask_utils.decode(rle).astype(bool)
        if canvas is not None:
            canvas[m] = _colour(cat)
        ann_id = low_id if low_id is not None else next_id[0]
        next_id[0] += 7
        x, y, w, h = (float(v) for v in mask_utils.toBbox(rle))
        annotations.append({"id": ann_id, "image_id": img_id, "category_id": cat + 1, "segmentation": seg,
                            "area": float(mask_utils.area(rle)), "bbox": [x, y, w, h]})
        return ann_id

    extras: dict[str, int] = {}
    rng = np.random.default_rng(7)
    for i in range(n_images):
        img_id = 1000 + 13 * i
        folder = "val2017" if (split == "val" and i % 2) else "train2017"
        name = f"{img_id:012d}.jpg"
        images.append({"id": img_id, "height": H, "width": W, "license": 1, "date_captured": "2013-11-14 11:18:45",
                       "coco_url": f"http://images.cocodataset.org/{folder}/{name}",
                       "flickr_url": f"http://farm4.staticflickr.com/{img_id}.jpg",
                       "not_exhaustive_category_ids": [], "neg_category_ids": [len(names)]})
        canvas = rng.integers(0, 40, size=(H, W, 3)).astype(np.uint8)
        for j in range(4):
            k = (4 * i + j) % len(classes)
            x0, y0 = 80 * (j % 2) + 20, 60 * (j // 2) + 10
            kind = (i + j) % 3
            if kind == 0:  # a polygon (LVIS's own encoding), here a slightly irregular pentagon
                seg: Any = [[x0, y0, x0 + 40, y0, x0 + 42, y0 + 20, x0 + 40, y0 + 40, x0, y0 + 40]]
            else:
                m = np.zeros((H, W), dtype=np.uint8)
                m[y0:y0 + 40, x0:x0 + 40] = 1
                enc = mask_utils.encode(np.asfortranarray(m))
                if kind == 1:  # compressed RLE, counts as a string (JSON-safe)
                    seg = {"size": [H, W], "counts": enc["counts"].decode()}
                else:  # uncompressed RLE: counts as a list of run lengths, column-major
                    flat = m.flatten(order="F")
                    runs, cur, n = [], 0, 0
                    for v in flat:
                        if v != cur:
                            runs.append(n)
                            cur, n = v, 0
                        n += 1
                    runs.append(n)
                    seg = {"size": [H, W], "counts": [int(r) for r in runs]}
            first = add(img_id, k, seg, canvas)
            if i == 0 and j == 0:  # a later second instance of the same class in the same image
                extras["dropped_second"] = add(img_id, k, [_square(x0 + 2, y0 + 2, 36)], None)
                extras["kept_first"] = first
            if i == 0 and j == 1:  # a small instance with a lower id: the area rule drops it first
                extras["dropped_small"] = add(img_id, k, [_square(x0, y0, 20)], None, low_id=3)
                extras["kept_after_small"] = first
        if i == 1:
            add(img_id, len(classes), [_square(5, 5, 50)], canvas)  # unselected category
        if write_images:
            path = root / folder / name
            path.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(path), canvas[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    data = {"info": {"description": "objm test fixture in the LVIS v1 format", "version": "1.0"},
            "annotations": annotations, "images": images,
            "licenses": [{"id": 1, "name": "Attribution License", "url": "http://creativecommons.org/licenses/by/2.0/"}],
            "categories": categories}
    path = root / f"lvis_v1_{split}.json"
    path.write_text(json.dumps(data))
    return {"json": path, "data": data, **extras}


def expected_kept(data: dict[str, Any], classes: list[str], min_area: float = 1024) -> dict[tuple[int, str], int]:
    """A plain reference implementation of the rules: (image id, class) -> kept annotation id."""
    name_of = {c["id"]: c["name"] for c in data["categories"]}
    kept: dict[tuple[int, str], int] = {}
    for a in sorted(data["annotations"], key=lambda a: a["id"]):
        name = name_of[a["category_id"]]
        if name in classes and a["area"] >= min_area:
            kept.setdefault((a["image_id"], name), a["id"])
    return kept
