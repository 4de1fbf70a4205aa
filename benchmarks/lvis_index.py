"""Benchmark the LVIS prepare step on an LVIS-sized synthetic annotation file.

    python benchmarks/lvis_index.py                 # 1.27M annotations, 100k images (~1 GB JSON)
    python benchmarks/lvis_index.py --scale 0.1     # a tenth of that, for a quick look
    python benchmarks/lvis_index.py --keep DIR      # keep (and reuse) the synthetic file in DIR

(``run_all.py --quick`` runs it at scale 0.05; ``--full`` at scale 1.)

It writes ``lvis_v1_train.json`` in LVIS v1's format (polygon segmentations of ~42 points,
as long as LVIS train's average; Zipf-distributed categories, the shipped 40 class names
among the most frequent), then, each in a fresh process so peak memory is the step's own:

- first index: build the index from the JSON (what the first ``dataset=lvis`` run does);
- later load: load the written index (what every later run does).

It prints seconds and peak resident memory of each, and their ratios to the goals
(first index < 120 s and < 4 GB on 2 cores; later load < 5 s).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import Goal, Record, print_records

GOAL_FIRST_S, GOAL_FIRST_MB, GOAL_LOAD_S = 120.0, 4096.0, 5.0
N_ANNOTATIONS, N_IMAGES, N_CATEGORIES = 1_270_000, 100_000, 1203


def write_synthetic(path: Path, scale: float, seed: int = 0, image_sizes: "np.ndarray | None" = None) -> dict[str, int]:
    """Stream an LVIS-format file of ``scale`` x LVIS train's size to ``path``.

    Args:
        path: the file to write (atomically: a ``.tmp`` beside it, then renamed).
        scale: fraction of LVIS train's annotation and image counts.
        seed: the generator's seed.
        image_sizes: ``(n_images, 2)`` widths and heights, one row per image (image ``i`` is row
            ``(i - 1) % len``); None: every image 640×480 (this script's file, unchanged).

    Returns:
        The annotation and image counts.
    """
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "datasets"))
    from objm_datasets.lvis import default_classes

    rng = np.random.default_rng(seed)
    n_ann, n_img = int(N_ANNOTATIONS * scale), max(1000, int(N_IMAGES * scale))
    if image_sizes is not None:
        sizes = np.asarray(image_sizes, dtype=np.int64)[np.arange(n_img) % len(image_sizes)]
    else:
        sizes = None
    names = [f"synthetic_category_{k:04d}" for k in range(N_CATEGORIES)]
    ranks = np.linspace(5, 195, 40).astype(int)  # the shipped classes sit among the 200 most frequent
    for name, rank in zip(default_classes(), ranks):
        names[rank] = name
    # Zipf-like frequencies; the 40 classes get ~1,800 annotations each (LVIS train: after the area and
    # first-instance rules ~900 per class remain, ~36,000 in all).
    weights = 1.0 / np.arange(1, N_CATEGORIES + 1) ** 1.1
    weights[ranks] = 0.0
    weights *= (1.0 - 40 * 1800 / N_ANNOTATIONS) / weights.sum()
    weights[ranks] = 1800 / N_ANNOTATIONS
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w") as fh:
        fh.write('{"info": {"description": "objm synthetic LVIS-sized benchmark file"}, "annotations": [')
        block = 10_000
        for start in range(0, n_ann, block):
            m = min(block, n_ann - start)
            cats = rng.choice(N_CATEGORIES, size=m, p=weights) + 1
            imgs = rng.integers(0, n_img, size=m) + 1
            # Simple (star-shaped) polygons of 42 points around a centre, as object outlines are:
            # LVIS train's polygons average about that many points.
            radius = np.clip(np.exp(rng.normal(3.2, 0.8, size=m)), 3, 200)
            if sizes is None:
                width, height = 640, 480
            else:  # each polygon inside its own image
                width, height = sizes[imgs - 1, 0], sizes[imgs - 1, 1]
                radius = np.minimum(radius, np.minimum(width, height) / 2.5)
            cx, cy = rng.uniform(radius, width - radius), rng.uniform(radius, height - radius)
            angle = np.sort(rng.uniform(0, 2 * np.pi, size=(m, 42)), axis=1)
            r = radius[:, None] * rng.uniform(0.8, 1.2, size=(m, 42))
            xs, ys = np.round(cx[:, None] + r * np.cos(angle), 2), np.round(cy[:, None] + r * np.sin(angle), 2)
            area = 0.5 * np.abs((xs * np.roll(ys, -1, 1) - np.roll(xs, -1, 1) * ys).sum(1))
            polys = np.stack([xs, ys], axis=2).reshape(m, 84)
            for j in range(m):
                x, y = float(xs[j].min()), float(ys[j].min())
                ann = {"area": round(float(area[j]), 2), "id": start + j + 1, "segmentation": [polys[j].tolist()],
                       "image_id": int(imgs[j]), "category_id": int(cats[j]),
                       "bbox": [x, y, round(float(xs[j].max()) - x, 2), round(float(ys[j].max()) - y, 2)]}
                fh.write(("," if start + j else "") + json.dumps(ann))
        fh.write('], "images": [')
        for i in range(1, n_img + 1):
            img = {"date_captured": "2013-11-14 11:18:45", "neg_category_ids": [1, 2, 3],
                   "id": i, "license": 1, "height": 480 if sizes is None else int(sizes[i - 1, 1]),
                   "width": 640 if sizes is None else int(sizes[i - 1, 0]),
                   "flickr_url": f"http://farm1.staticflickr.com/{i}.jpg",
                   "coco_url": f"http://images.cocodataset.org/train2017/{i:012d}.jpg",
                   "not_exhaustive_category_ids": [4, 5]}
            fh.write(("," if i > 1 else "") + json.dumps(img))
        fh.write('], "licenses": [{"id": 1, "name": "Attribution License", "url": ""}], "categories": [')
        for k, name in enumerate(names):
            cat = {"frequency": "f", "synset": f"{name}.n.01", "synonyms": [name], "id": k + 1, "def": "synthetic",
                   "name": name, "image_count": int(1e6 * weights[k]), "instance_count": int(2e6 * weights[k])}
            fh.write(("," if k else "") + json.dumps(cat))
        fh.write("]}")
    os.replace(tmp, path)
    return {"annotations": n_ann, "images": n_img}


def _peak_mb() -> float:
    """Peak resident memory of this process in MB.

    ``VmHWM`` rather than ``ru_maxrss``: Linux keeps ``ru_maxrss`` across ``exec``, so a child
    started by a big parent would report the parent's peak.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux (bytes on macOS)


def _child(mode: str, path: str, index_dir: str) -> None:
    """Run one step in this (fresh) process; print its seconds and peak RSS as JSON."""
    from objm_datasets.lvis import default_classes
    from objm_datasets.lvis.index import load_or_build_index

    t = time.perf_counter()
    index, status, _ = load_or_build_index(path, default_classes(), 1024, index_dir=index_dir, show_progress=False)
    seconds = time.perf_counter() - t
    print(json.dumps({"mode": mode, "status": status, "seconds": seconds, "peak_mb": _peak_mb(),
                      "instances": len(index), "images": int(index.image_id.shape[0])}))


def _run_child(mode: str, path: Path, index_dir: Path) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", mode, str(path), str(index_dir)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", type=float, default=1.0, help="fraction of LVIS train's size (default 1)")
    parser.add_argument("--keep", type=Path, default=None, help="folder to keep (and reuse) the synthetic file in")
    parser.add_argument("--child", nargs=3, metavar=("MODE", "FILE", "INDEX_DIR"), help=argparse.SUPPRESS)
    return parser


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: scale 0.05; full: LVIS train's size)."""
    return measure(parser().parse_args(["--scale", "0.05"] if quick else []))


def main() -> None:
    args = parser().parse_args()
    if args.child:
        _child(*args.child)
        return
    print_records(measure(args))


def measure(args: argparse.Namespace) -> list[Record]:
    """Write (or reuse) the synthetic file, time both steps in fresh processes, print and return the records."""
    with tempfile.TemporaryDirectory(prefix="objm-lvis-bench-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"lvis_v1_train-synthetic-v2-{args.scale:g}.json"
        if not path.exists():
            t = time.perf_counter()
            counts = write_synthetic(path, args.scale)
            print(f"wrote {path} ({path.stat().st_size / 1e9:.2f} GB, {counts['annotations']:,} annotations, "
                  f"{counts['images']:,} images) in {time.perf_counter() - t:.0f} s")
        index_dir = Path(tmp) / "index"
        first = _run_child("first", path, index_dir)
        later = _run_child("later", path, index_dir)
        assert first["status"] == "built" and later["status"] == "loaded", (first, later)
        print(f"kept: {first['instances']:,} instances of 40 classes in {first['images']:,} images")
        print(f"first index: {first['seconds']:7.1f} s   peak {first['peak_mb']:7.0f} MB   "
              f"(goal {GOAL_FIRST_S:.0f} s, {GOAL_FIRST_MB:.0f} MB: ratio {first['seconds'] / GOAL_FIRST_S:.2f} time, "
              f"{first['peak_mb'] / GOAL_FIRST_MB:.2f} memory)")
        print(f"later load:  {later['seconds']:7.3f} s   peak {later['peak_mb']:7.0f} MB   "
              f"(goal {GOAL_LOAD_S:.0f} s: ratio {later['seconds'] / GOAL_LOAD_S:.4f})")
        if args.scale != 1.0:
            print(f"note: scale {args.scale:g}; the goals are for scale 1")
        size = path.stat().st_size
    notes = (f"synthetic LVIS train x{args.scale:g}: {size / 1e9:.2f} GB JSON, {first['instances']:,} kept instances, "
             f"fresh process" + ("" if args.scale == 1.0 else "; the goals are for scale 1"))
    return [
        Record("first index, time", first["seconds"], "s", Goal(f"< {GOAL_FIRST_S:g} s", GOAL_FIRST_S, "<"),
               ratio=first["seconds"] / GOAL_FIRST_S, ratio_of="time / goal", notes=notes),
        Record("first index, peak memory", first["peak_mb"], "MB", Goal(f"< {GOAL_FIRST_MB:g} MB", GOAL_FIRST_MB, "<"),
               ratio=first["peak_mb"] / GOAL_FIRST_MB, ratio_of="memory / goal", notes=notes),
        Record("later load, time", later["seconds"], "s", Goal(f"< {GOAL_LOAD_S:g} s", GOAL_LOAD_S, "<"),
               ratio=later["seconds"] / GOAL_LOAD_S, ratio_of="time / goal", notes=notes),
    ]


if __name__ == "__main__":
    main()
