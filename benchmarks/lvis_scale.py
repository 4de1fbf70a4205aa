"""LVIS at full scale, beyond the index: 20,000 20-way problems, and every kept instance decoded and cropped.

    python benchmarks/lvis_scale.py                         # LVIS train's size: ~46,000 kept instances, all cropped
    python benchmarks/lvis_scale.py --scale 0.05 --crops 300   # a quick look (what run_all.py --quick runs)
    python benchmarks/lvis_scale.py --keep DIR              # keep (and reuse) the synthetic data in DIR

The data are synthetic, of LVIS's and COCO's sizes: ``--jpegs`` distinct JPEGs of COCO's
size distribution (the long side 640 px for most, 4:3 and 3:2 the commonest shapes, a
quarter portrait; quality 90, ~140 KB like COCO's), reused across the images an
LVIS-sized annotation file names (``lvis_index.write_synthetic`` with those images'
sizes; each image's file a symlink to one of them). On it, measured with objm's own code:

- problem generation: ``LvisDataset.plan`` for 20,000 20-way problems (which crops each
  problem is made of: what the pipeline draws before reading any image; goal < 10 s);
- decoding and cropping: ``LvisDataset.crop`` (OpenCV decode through
  ``objm.io.images.read_image``, the RLE mask through pycocotools, ``crop_from_mask``) of
  the kept instances in random order, with the crop cache off, in a
  ``torch.utils.data.DataLoader`` with ``num_workers=0`` and ``--workers``; beside it,
  bare decoding with the same library (``cv2.imdecode`` of the same files, same order,
  same loaders). Sides alternate chunk by chunk (chunks are the repeats; median rate);
- the crop cache (objm's default): the first pass cutting and writing each crop's PNG,
  then a second pass reading them back, on ``--cache-sample`` instances.

The index itself is ``benchmarks/lvis_index.py``'s (first index ~18 s / 228 MB, reload 0.05 s).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from _common import Goal, Record, alternating_medians, machine, median, print_records, use_temporary_cache

GOAL_PLAN_S, PLAN_PROBLEMS, PLAN_WAY = 10.0, 20_000, 20
_JPEG_VERSION = 1  # bump when the synthetic images change (kept folders are then rebuilt)


def coco_like_sizes(n: int, seed: int = 0) -> np.ndarray:
    """``(n, 2)`` widths and heights shaped like COCO's: long side 640 for most, 4:3 and 3:2 commonest, 1/4 portrait."""
    rng = np.random.default_rng(seed)
    long = np.where(rng.random(n) < 0.93, 640, rng.integers(300, 641, n))
    aspect = rng.choice([0.75, 2 / 3, 0.5625, 1.0, -1.0], size=n, p=[0.45, 0.35, 0.08, 0.05, 0.07])
    aspect = np.where(aspect < 0, rng.uniform(0.5, 1.0, n), aspect)
    short = np.round(long * aspect).astype(np.int64) + rng.integers(-2, 3, n) * (aspect < 1)
    portrait = rng.random(n) < 0.25
    return np.stack([np.where(portrait, short, long), np.where(portrait, long, short)], axis=1).astype(np.int64)


def synthetic_photo(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A photo-like BGR image: smooth colour field, filled ellipses, texture and sensor noise."""
    import cv2

    field = cv2.resize(rng.uniform(0, 255, (6, 8, 3)).astype(np.float32), (width, height),
                       interpolation=cv2.INTER_CUBIC)
    for _ in range(int(rng.integers(5, 15))):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        axes = (int(rng.integers(10, max(11, width // 3))), int(rng.integers(10, max(11, height // 3))))
        cv2.ellipse(field, centre, axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
    texture = cv2.resize(rng.normal(0, 1, (max(1, height // 3), max(1, width // 3), 3)).astype(np.float32),
                         (width, height)) * 16 + rng.normal(0, 12, (height, width, 3))
    return np.clip(field + texture, 0, 255).astype(np.uint8)


def write_jpegs(folder: Path, sizes: np.ndarray, seed: int = 0) -> list[Path]:
    """``len(sizes)`` distinct synthetic JPEGs (quality 90) in ``folder``; files already there are kept."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, (w, h) in enumerate(sizes):
        path = folder / f"{k:05d}_{w}x{h}.jpg"
        if not path.is_file():
            image = synthetic_photo(np.random.default_rng([seed, k]), int(w), int(h))
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
            if not ok:
                raise RuntimeError(f"OpenCV could not encode {path.name}")
            tmp = path.with_suffix(".tmp")
            tmp.write_bytes(data.tobytes())
            os.replace(tmp, path)
        paths.append(path)
    return paths


class _Rows:
    """A map-style dataset: ``fn(items[i])`` (what the DataLoader's workers run)."""

    def __init__(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> None:
        self.fn, self.items = fn, list(items)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> Any:
        return self.fn(self.items[i])


def _decode(path: str) -> np.ndarray:
    """Bare decoding, the same library as objm's: ``cv2.imdecode`` of the file's bytes."""
    import cv2

    return cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_COLOR)


def _through_loader(fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> int:
    """Run ``fn`` over ``items`` in a DataLoader with ``workers`` workers; the number of results."""
    from torch.utils.data import DataLoader

    loader = DataLoader(_Rows(fn, items), batch_size=None, shuffle=False, num_workers=workers,
                        prefetch_factor=4 if workers else None)
    n = 0
    for _ in loader:
        n += 1
    return n


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scale", type=float, default=1.0, help="fraction of LVIS train's size (default 1)")
    p.add_argument("--jpegs", type=int, default=300, help="distinct synthetic JPEGs, reused across images")
    p.add_argument("--problems", type=int, default=PLAN_PROBLEMS)
    p.add_argument("--n-way", type=int, default=PLAN_WAY)
    p.add_argument("--crops", type=int, default=0, help="kept instances to decode and crop (0: all)")
    p.add_argument("--chunks", type=int, default=5, help="alternating chunks (the repeats) of the crop sides")
    p.add_argument("--workers", type=int, default=2, help="DataLoader workers beside num_workers=0")
    p.add_argument("--cache-sample", type=int, default=2000, help="instances of the crop-cache passes")
    p.add_argument("--keep", type=Path, default=None, help="folder to keep (and reuse) the synthetic data in")
    p.add_argument("--seed", type=int, default=0)
    return p


#: Arguments of ``run(quick=True)``: a twentieth of LVIS, 300 crops in 3 chunks, 300 through the crop cache.
QUICK = ["--scale", "0.05", "--jpegs", "60", "--crops", "300", "--chunks", "3", "--cache-sample", "300"]


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: scale 0.05 and 300 crops; full: LVIS train, every instance)."""
    return measure(parser().parse_args(QUICK if quick else []))


def main() -> None:
    print_records(measure(parser().parse_args()))


def _prepare(folder: Path, args: argparse.Namespace) -> tuple[Path, Path, list[Path]]:
    """The JPEGs and the annotation file naming them; returns (data root, annotation file, JPEGs)."""
    from lvis_index import write_synthetic

    sizes = coco_like_sizes(args.jpegs, args.seed)
    jpegs = folder / f"jpegs-v{_JPEG_VERSION}-{args.jpegs}-{args.seed}"
    t = time.perf_counter()
    files = write_jpegs(jpegs, sizes, args.seed)
    root = folder / f"root-v{_JPEG_VERSION}-{args.scale:g}-{args.jpegs}-{args.seed}"
    root.mkdir(parents=True, exist_ok=True)
    ann = root / "lvis_v1_train.json"
    if not ann.is_file():
        counts = write_synthetic(ann, args.scale, seed=args.seed, image_sizes=sizes)
        print(f"wrote {ann} ({ann.stat().st_size / 1e9:.2f} GB, {counts['annotations']:,} annotations, "
              f"{counts['images']:,} images of {args.jpegs} distinct COCO-sized JPEGs) "
              f"in {time.perf_counter() - t:.0f} s")
    return root, ann, files


def _link_images(root: Path, index: Any, n_jpegs: int, jpegs: list[Path]) -> int:
    """A symlink per indexed image (``train2017/…jpg``) to its synthetic JPEG; returns how many were made."""
    made = 0
    for image_id, rel in zip(index.image_id, index.image_file):
        link = root / str(rel)
        if link.is_symlink() or link.exists():
            continue
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(jpegs[(int(image_id) - 1) % n_jpegs])
        made += 1
    return made


def measure(args: argparse.Namespace) -> list[Record]:
    """Build the data (or reuse ``--keep``'s), measure, print the detail lines, and return the records."""
    from objm_datasets.lvis.dataset import LvisDataset

    use_temporary_cache("lvis-scale")  # the crop cache starts empty
    with tempfile.TemporaryDirectory(prefix="objm-lvis-scale-") as tmp:
        folder = args.keep or Path(tmp)
        root, ann, jpegs = _prepare(folder, args)

        def dataset(crop_cache: bool = False) -> LvisDataset:
            return LvisDataset(root=root, annotations=ann, n_way=args.n_way, n_problems=args.problems,
                               index_dir=folder / "index", crop_cache=crop_cache, show_progress=False)

        t = time.perf_counter()
        ds = dataset()
        index_s = time.perf_counter() - t
        _link_images(root, ds.index, len(jpegs), jpegs)
        n_kept = len(ds.index)
        print(f"# LVIS at scale: synthetic LVIS train x{args.scale:g}, {n_kept:,} kept instances in "
              f"{ds.index.image_id.shape[0]:,} images ({args.jpegs} distinct COCO-sized JPEGs); "
              f"index {ds.index_status} in {index_s:.1f} s")
        print(f"# {machine()}")

        # Problem generation: what the pipeline draws before any image is read.
        plans: list[Any] = []

        def plan_all() -> None:
            plans[:] = [ds.plan(i, args.seed) for i in range(args.problems)]

        plan_s = median(alternating_medians({"plan": plan_all}, 3, warmup=False)["plan"])
        unique = len({r for p in plans for r in (*p.source, *p.target)})
        print(f"plan {args.problems:,} {args.n_way}-way problems: {plan_s:.2f} s (median of 3; goal < "
              f"{GOAL_PLAN_S:g} s)   {unique:,} distinct instances drawn")

        # Decoding and cropping, the kept instances in random order (problems touch them so).
        rng = np.random.default_rng(args.seed)
        rows = rng.permutation(n_kept)[: args.crops or n_kept].tolist()
        paths = [str(root / str(ds.index.image_file[int(ds.index.image_idx[r])])) for r in rows]
        chunks = max(1, min(args.chunks, len(rows)))
        bounds = np.linspace(0, len(rows), chunks + 1).astype(int)
        w = args.workers
        bare0, objm0 = "bare cv2.imdecode, 0 workers", "objm LvisDataset.crop, 0 workers"
        bare, objm = f"bare cv2.imdecode, {w} workers", f"objm LvisDataset.crop, {w} workers"
        rates: dict[str, list[float]] = {}
        at = {"chunk": 0}

        def side(name: str, fn: Callable[[Any], Any], items: Sequence[Any], workers: int) -> Callable[[], None]:
            def go() -> None:
                a, b = bounds[at["chunk"]], bounds[at["chunk"] + 1]
                t0 = time.perf_counter()
                n = _through_loader(fn, items[a:b], workers)
                rates.setdefault(name, []).append(n / (time.perf_counter() - t0))
            return go

        sides = {bare0: side(bare0, _decode, paths, 0), objm0: side(objm0, ds.crop, rows, 0),
                 bare: side(bare, _decode, paths, w), objm: side(objm, ds.crop, rows, w)}
        t_all = time.perf_counter()
        for k in range(chunks):  # each chunk is a repeat: every side crops it, in alternating order
            at["chunk"] = k
            for name in (list(sides) if k % 2 == 0 else list(sides)[::-1]):
                sides[name]()
        crop_wall = time.perf_counter() - t_all
        r = {name: median(v) for name, v in rates.items()}

        # objm's default: the crop cache (first pass cuts and writes PNGs, later runs read them).
        sample = rows[: min(args.cache_sample, len(rows))]
        cached = dataset(crop_cache=True)
        t = time.perf_counter()
        for row in sample:
            cached.crop(row)
        cold_rate = len(sample) / (time.perf_counter() - t)
        warm_ds = dataset(crop_cache=True)
        t = time.perf_counter()
        for row in sample:
            warm_ds.crop(row)
        warm_rate = len(sample) / (time.perf_counter() - t)
        assert warm_ds.crop_cache_hits == len(sample), warm_ds.stats()

    for name in (bare0, objm0, bare, objm):
        print(f"{name:38s} {r[name]:8.1f} /s")
    print(f"{'objm crop, cache first pass (cut+PNG)':38s} {cold_rate:8.1f} /s   ({len(sample)} instances, 0 workers)")
    print(f"{'objm crop, cache warm (PNG read)':38s} {warm_rate:8.1f} /s")
    all_s = n_kept / r[objm]
    print(f"every kept instance ({n_kept:,}) decoded and cropped with {w} workers: {all_s:.0f} s "
          f"({'measured' if len(rows) == n_kept else f'from {len(rows):,}'}; {len(rows):,} instances x 4 sides "
          f"took {crop_wall:.0f} s)")
    print(f"RATIO plan time / goal = {plan_s / GOAL_PLAN_S:.2f} (goal < 1); objm crop / bare decode = "
          f"{r[objm0] / r[bare0]:.2f} (0 workers), {r[objm] / r[bare]:.2f} ({w} workers); "
          f"{w} workers / 0 = {r[objm] / r[objm0]:.2f}x")

    scale_note = "" if args.scale == 1.0 else f"; scale {args.scale:g}: LVIS train is scale 1"
    crop_note = (f"{len(rows):,} of {n_kept:,} kept instances, random order, {chunks} alternating chunks, median; "
                 f"synthetic COCO-sized JPEGs{scale_note}")
    return [
        Record(f"plan {args.problems:,} {args.n_way}-way problems", plan_s, "s",
               Goal(f"< {GOAL_PLAN_S:g} s for {PLAN_PROBLEMS:,} {PLAN_WAY}-way problems", GOAL_PLAN_S, "<"),
               ratio=plan_s / GOAL_PLAN_S, ratio_of="time / goal",
               notes=f"LvisDataset.plan, no image read, {unique:,} distinct instances, median of 3{scale_note}"),
        Record(bare0, r[bare0], "images/s", notes=crop_note),
        Record(objm0, r[objm0], "crops/s", ratio=r[objm0] / r[bare0], ratio_of="objm crops/s / bare decodes/s",
               notes=crop_note),
        Record(bare, r[bare], "images/s", notes=crop_note),
        Record(objm, r[objm], "crops/s", ratio=r[objm] / r[bare], ratio_of="objm crops/s / bare decodes/s",
               notes=crop_note + f"; {r[objm] / r[objm0]:.2f}x the 0-worker rate"),
        Record("objm crop, crop cache first pass (cut + PNG write)", cold_rate, "crops/s",
               notes=f"{len(sample):,} instances, 0 workers"),
        Record("objm crop, crop cache warm (PNG read)", warm_rate, "crops/s",
               notes=f"{len(sample):,} instances, 0 workers"),
        Record(f"decode and crop every kept instance, {w} workers", all_s, "s",
               notes=f"{n_kept:,} kept instances" + ("" if len(rows) == n_kept else f", from the rate on {len(rows):,}")
               + scale_note),
    ]


if __name__ == "__main__":
    main()
