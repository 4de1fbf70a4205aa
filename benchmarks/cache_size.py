"""The embedding cache's size per crop in float32 and float16 storage, and the assignments each gives.

Issue 17 §4: cached spatial features are 173 KB (AlexNet-S) and 401 KB (ResNet50-S) a crop in
float32, so a 36,000-crop LVIS row is 6–14 GB of cache. ``matcher.cache_dtype=float16`` stores
half the bytes; this prints, for each of the paper's model-backed matchers (random weights,
``allow_random_weights``; the sizes depend only on the feature shapes), on a sim dataset's crops:

- bytes on disk per crop (every file of the cache's namespace, keys and headers included) in
  each storage type, their ratio (goal <= 0.55) and what a 36,000-crop LVIS row would take;
- the Hungarian assignments of the sim problems from the features *read back* from each cache
  (a second matcher over the filled cache: what a rerun computes with): the fraction of problems
  whose assignment is identical (goal: 1.0), and both accuracies.

Spatial features are stored as computed: AlexNet-S and ResNet50-S compare flattened maps, so a
pooled cache would change their cosine (ResNet50-G's features are already pooled, 2,048 values).

Usage::

    python benchmarks/cache_size.py                          # 20 problems, every paper matcher
    python benchmarks/cache_size.py --problems 4 --matchers alexnet_s clip_semfeat
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from _common import Goal, Record, hungarian_assignments, machine, print_records, sim_problems, use_temporary_cache

#: The paper's model-backed matchers (CLIP-Discrete and the fused matcher store CLIP's image features too).
MATCHERS = ("alexnet_s", "resnet50_s", "resnet50_g", "clip_visual", "clip_semfeat")
LVIS_ROW_CROPS = 36_000
SIZE_GOAL = 0.55


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--problems", type=int, default=20, help="sim problems (n_way=8)")
    p.add_argument("--matchers", nargs="+", default=list(MATCHERS))
    p.add_argument("--device", default="cpu")
    return p


#: ``run(quick=True)``: 4 problems (64 crops).
QUICK = ["--problems", "4"]


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: fewer problems)."""
    return measure(parser().parse_args(QUICK if quick else []))


def _cached(name: str, dtype: str, device: str) -> Any:
    from objm.registry import create_plugin

    return create_plugin("matcher", name, allow_random_weights=True, device=device, cache_dtype=dtype)


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""
    problems = sim_problems(args.problems)  # before the temporary cache: renders from the usual one
    crops = list({c.key: c for p in problems for c in (*p.source, *p.target)}.values())
    print(f"# cache size: float32 vs float16 storage, {len(problems)} sim problems (n_way=8, {len(crops)} crops), "
          f"random weights, Hungarian on the features read back")
    print(f"# {machine()}")
    records: list[Record] = []
    for name in args.matchers:
        size, result, dim = {}, {}, 0
        for dtype in ("float32", "float16"):
            use_temporary_cache(f"size-{name}-{dtype}")
            cold = _cached(name, dtype, args.device)
            cold.prepare(crops)  # embeds every crop into the cache
            folder: Path = cold._images.cache.path
            size[dtype] = sum(f.stat().st_size for f in folder.iterdir() if f.is_file()) / len(crops)
            warm = _cached(name, dtype, args.device)  # a rerun: every feature read back from disk
            warm.prepare(crops)
            assert warm.stats()["crops_embedded"] == 0, warm.stats()
            dim = int(warm.features(crops[:1]).shape[1])
            result[dtype] = hungarian_assignments(warm, problems)
        (a32, c32, v32), (a16, c16, v16) = result["float32"], result["float16"]
        same = float(np.mean([np.array_equal(a, b) for a, b in zip(a32, a16)]))
        ratio = size["float16"] / size["float32"]
        print(f"{name:13s} d={dim:7d}  float32 {size['float32'] / 1e3:8.1f} KB/crop  float16 "
              f"{size['float16'] / 1e3:8.1f} KB/crop  ratio {ratio:.3f}  LVIS row ({LVIS_ROW_CROPS:,} crops) "
              f"{size['float32'] * LVIS_ROW_CROPS / 1e9:5.2f} → {size['float16'] * LVIS_ROW_CROPS / 1e9:5.2f} GB   "
              f"identical assignments {same:.0%}; accuracy {c32}/{v32} vs {c16}/{v16}")
        notes = f"d={dim}, {len(crops)} sim crops, random weights"
        records.append(Record(name=f"{name}: cache bytes a crop, float16", figure=size["float16"] / 1e3, unit="KB",
                              goal=Goal(f"float16 / float32 <= {SIZE_GOAL}", SIZE_GOAL, "<=", "ratio"), ratio=ratio,
                              ratio_of="float16 / float32 bytes on disk",
                              notes=f"float32 {size['float32'] / 1e3:.1f} KB; LVIS row "
                                    f"{size['float16'] * LVIS_ROW_CROPS / 1e9:.2f} GB vs "
                                    f"{size['float32'] * LVIS_ROW_CROPS / 1e9:.2f} GB; {notes}"))
        records.append(Record(name=f"{name}: problems assigned identically from float16 and float32 caches",
                              figure=same, unit="fraction", goal=Goal("identical assignments = 1.0", 1.0, ">="),
                              notes=f"accuracy {c32}/{v32} (float32) vs {c16}/{v16} (float16); {len(problems)} "
                                    f"problems; {notes}"))
    return records


def main() -> None:
    records = measure(parser().parse_args())
    print_records(records)


if __name__ == "__main__":
    main()
