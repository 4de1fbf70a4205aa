"""objm's cold embedding pipeline against the bare open_clip forward pass, at batch 16, 64 and 256.

Issue 17 §2: a cold ``objm run matcher=clip_semfeat`` should embed crops at >= 0.9x the rate
of open_clip's forward pass alone, on the same crops: preprocessing overlapped with the forward,
batches full, the labels' text embedded once.

The model is the one runs use: ``conf/matcher/clip_semfeat.yaml``'s ``ViT-B-32`` with the
``openai`` tag (QuickGELU, the tag's preprocessing), random weights
(``matcher.allow_random_weights=true``: speed does not depend on the weights' values). The crops
are a sim dataset's (``n_way=8``; renders come from objm's render cache, rendered once if absent).

Measured side by side at each batch size, on the same crops, as medians over alternating repeats
(A B C, C B A, …):

- bare open_clip forward: the open_clip model's ``encode_image`` and the normalisation, on the
  crops *already preprocessed* into batches, so the ratio charges objm with all of its
  preprocessing. It is the very model object objm runs (built by ``open_clip.create_model``;
  checked against a model open_clip builds on its own: same modules, cosine printed): two copies
  of the weights in memory ran at different speeds on a loaded machine, which would time the
  copies, not the pipelines;
- objm matcher, cold cache: ``ClipSemFeatMatcher.prepare(crops)`` — the call ``objm run`` makes
  per chunk — with an empty embedding cache each repeat and a progress display watching (as
  ``objm run`` has one): hashing, cache reads and writes, crop → PIL → the tag's transform (in
  line on the CPU, objm's default there), full batches, the forward, the labels' text features;
- objm matcher, one preprocessing worker (``num_workers=1``): the same, with the preprocessing in
  a DataLoader worker process overlapping the forward — what overlap buys on this machine
  (``--workers-at``; on a CPU whose cores the forward already fills: nothing).

``--run-problems N`` adds one in-process ``objm run matcher=clip_semfeat n_problems=N plots=false``
on a cold embedding cache: crops embedded per second of the whole command (start-up, model build,
problems, text, matching included), beside the bare rate at batch 64.

Usage::

    python benchmarks/embedding_pipeline.py                    # 16/64/256, 512 crops, 5 repeats, + a 100-problem run
    python benchmarks/embedding_pipeline.py --batch-sizes 64 --crops 128 --repeats 3 --run-problems 0
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import (Goal, Record, alternating_medians, machine, median, print_records, sim_problems,
                     use_temporary_cache)

GOAL = 0.9
MODEL, PRETRAINED = "ViT-B-32", "openai"  # conf/matcher/clip_semfeat.yaml


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[16, 64, 256])
    p.add_argument("--crops", type=int, default=512,
                   help="crops per measurement (at least two batches of the largest size, so that there is "
                        "something to overlap)")
    p.add_argument("--repeats", type=int, default=5, help="alternating repeats; the median is reported")
    p.add_argument("--workers-at", type=int, nargs="*", default=[64],
                   help="batch sizes at which the one-worker side (num_workers=1) is timed too")
    p.add_argument("--run-problems", type=int, default=100,
                   help="problems of the end-to-end objm run (0: no run)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--precision", default="auto", help="auto (fp16 on CUDA, else fp32), fp32, fp16, bf16")
    return p


#: ``run(quick=True)``: 128 crops (two batches of 64), 3 repeats; batch 256 on 512 crops; no end-to-end run.
QUICK = ["--crops", "128", "--repeats", "3", "--run-problems", "0"]


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: fewer crops and repeats, no end-to-end run)."""
    return measure(parser().parse_args(QUICK if quick else []))


def sim_crops(n_crops: int, n_way: int = 8) -> list[Any]:
    """At least ``n_crops`` unique crops of sim problems (renders from objm's render cache)."""
    crops: dict[str, Any] = {}
    n_problems = -(-n_crops // (2 * n_way)) + 2
    for problem in sim_problems(n_problems, n_way):
        for c in (*problem.source, *problem.target):
            crops.setdefault(c.key, c)
    if len(crops) < n_crops:
        raise RuntimeError(f"the sim problems gave {len(crops)} crops, fewer than {n_crops}")
    return list(crops.values())[:n_crops]


def _bare_model(ours: Any) -> Any:
    """open_clip's own model of the same architecture, with the extractor's weights."""
    import open_clip

    from objm_plugins.extractors._torch_base import quiet_library_logs
    from objm_plugins.extractors.clip import _tag_cfg

    tag = _tag_cfg(MODEL, PRETRAINED)
    with quiet_library_logs():  # open_clip's "initialized randomly" line: the weights are loaded next
        bare = open_clip.create_model(MODEL, None, force_quick_gelu=bool(tag.get("quick_gelu")))
    bare.load_state_dict(ours.model.state_dict())
    return bare.eval().to(device=ours.device, dtype=ours.dtype)


def end_to_end(n_problems: int, batch_size: int, device: str, precision: str,
               renders: Path) -> tuple[float, dict[str, Any]]:
    """Crops/s of one in-process ``objm run`` on a cold embedding cache, its scenes from the render cache.

    Args:
        renders: the cache root whose ``sim/`` (rendered scenes) the run reads; its embeddings are not used.
    """
    from objm.cli import main
    from objm_datasets.sim import SimDataset

    for _ in SimDataset(n_problems=n_problems).problems(0):  # render what is missing, untimed
        pass
    cold = use_temporary_cache("pipeline-run")
    if (renders / "sim").is_dir():
        (cold / "sim").symlink_to(renders / "sim", target_is_directory=True)
    run_dir = Path(tempfile.mkdtemp(prefix="objm-bench-pipeline-run-"))
    args = ["run", "matcher=clip_semfeat", "matcher.allow_random_weights=true", f"n_problems={n_problems}",
            f"matcher.batch_size={batch_size}", f"matcher.precision={precision}", f"device={device}", "plots=false",
            f"hydra.run.dir={run_dir}"]
    env = {"OBJM_PROGRESS": "plain"}  # objm run's progress as it shows in a log (stage lines on stderr)
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = main(args)
        elapsed = time.perf_counter() - t
    finally:
        for k, v in old.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    if code != 0:
        raise RuntimeError(f"objm {' '.join(args)} exited {code}")
    results = json.loads((run_dir / "results.json").read_text())
    assert results["cache_hits"] == 0, "the run's embedding cache was not cold"
    return results["crops_embedded"] / elapsed, {"elapsed_s": elapsed, **results["matcher_stats"]}


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""
    import torch

    from objm.runs import progress
    from objm_plugins.extractors._torch_base import crop_to_pil
    from objm_plugins.extractors.clip import ClipExtractor
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    from objm.paths import cache_root

    sizes = sorted(set(args.batch_sizes))
    n_max = max(max(args.crops, 2 * bs) for bs in sizes)
    renders = cache_root()
    all_crops = sim_crops(n_max)  # before the temporary cache: renders come from (and go to) the usual one
    use_temporary_cache("pipeline")
    ours = ClipExtractor(model=MODEL, pretrained=PRETRAINED, allow_random_weights=True, device=args.device,
                         batch_size=sizes[0], precision=args.precision)
    worker = ClipExtractor(model=MODEL, pretrained=PRETRAINED, allow_random_weights=True, device=args.device,
                           batch_size=sizes[0], precision=args.precision, num_workers=1)
    worker._model, worker._transform, worker._fill = ours.model, ours._transform, ours._fill  # one model
    worker._tokenizer = ours._tokenizer
    device, dtype = ours.device, ours.dtype
    bare = _bare_model(ours)  # open_clip's own build: checked equal below, then the model objm runs is timed
    assert str(bare) == str(ours.model), "open_clip builds another architecture than objm's extractor"
    transform = ours._transform
    sync = torch.cuda.synchronize if device.type == "cuda" else None

    def preprocessed(crops: list, bs: int) -> list:
        return [torch.stack([transform(crop_to_pil(c)) for c in crops[a:a + bs]]).to(device, dtype=dtype)
                for a in range(0, len(crops), bs)]

    def bare_forward(batches: list, model: Any = None) -> Any:
        model = ours.model if model is None else model
        with torch.inference_mode():
            return torch.cat([torch.nn.functional.normalize(model.encode_image(b).float(), dim=-1).cpu()
                              for b in batches]).numpy()

    def objm_cold(extractor: Any, crops: list) -> None:
        use_temporary_cache("pipeline-cold")  # every repeat starts cold: every crop embedded
        m = ClipSemFeatMatcher.from_extractor(extractor)
        with progress.Stages(sink=progress.RecordingSink(), summarise=False):  # watched, as in objm run
            m.prepare(crops)
        stats = m.stats()
        assert stats["crops_embedded"] == len(crops) and stats["cache_hits"] == 0, stats

    probe = all_crops[:8]
    cosine = float((bare_forward(preprocessed(probe, 8), bare) * ours.encode_images(probe)).sum(1).min())
    del bare
    preprocessed(all_crops[:16], 16)  # warm-up
    t = time.perf_counter()
    preprocessed(all_crops[:64], 64)
    pre_ms = 1000 * (time.perf_counter() - t) / 64
    print(f"# embedding pipeline: {MODEL}/{PRETRAINED} (QuickGELU, the tag's preprocessing; random weights), "
          f"{device} {str(dtype).replace('torch.', '')}, sim crops, {args.repeats} alternating repeats, median")
    print(f"# {machine()}")
    print(f"# same model on both sides: cosine objm vs bare >= {cosine:.6f}; preprocessing alone "
          f"{pre_ms:.1f} ms a crop (in line, one thread)")
    labels = sorted({c.label for c in all_crops if c.label})
    use_temporary_cache("pipeline-text")
    t = time.perf_counter()
    ClipSemFeatMatcher.from_extractor(ours, cache=False).label_features(labels)  # what each cold side computes once
    text_s = time.perf_counter() - t
    print(f"# of the objm sides' time: the label set's text features, once a run: {text_s:.2f} s ({len(labels)} labels)")
    records: list[Record] = []
    bare_rates: dict[int, float] = {}
    for bs in sizes:
        crops = all_crops[:max(args.crops, 2 * bs)]
        ours.batch_size = worker.batch_size = bs  # one model for every batch size
        batches = preprocessed(crops, bs)
        sides = {"bare open_clip forward": lambda: bare_forward(batches),
                 "objm matcher, cold cache": lambda: objm_cold(ours, crops)}
        if bs in (args.workers_at or []):
            sides["objm matcher, 1 preprocessing worker"] = lambda: objm_cold(worker, crops)
        times = alternating_medians(sides, args.repeats, warmup=not records or device.type == "cuda", sync=sync)
        base = median(times["bare open_clip forward"])
        bare_rates[bs] = len(crops) / base
        notes = (f"{MODEL}/{PRETRAINED} random weights, {len(crops)} sim crops, {device} "
                 f"{str(dtype).replace('torch.', '')}, median of {args.repeats}")
        for name, ts in times.items():
            tm = median(ts)
            rate, ratio = len(crops) / tm, base / tm
            spread = f"{len(crops) / max(ts):.1f}–{len(crops) / min(ts):.1f}"
            print(f"batch {bs:4d}  {name:36s} {rate:8.2f} crops/s (repeats {spread})   ratio vs bare forward "
                  f"{ratio:5.3f}")
            goal = Goal(f"objm / bare forward >= {GOAL}", GOAL, ">=", "ratio") if name == "objm matcher, cold cache" \
                else None
            text = "" if name.startswith("bare") else \
                f"; of which {text_s:.2f} s ({text_s / tm:.1%}) the {len(labels)} labels' text features, once a run"
            records.append(Record(name=f"{name}, batch {bs}", figure=rate, unit="crops/s", goal=goal,
                                  ratio=None if name.startswith("bare") else ratio,
                                  ratio_of="" if name.startswith("bare") else "objm / bare open_clip forward",
                                  notes=notes + text))
        print(f"RATIO batch {bs}: objm cold / bare forward = {base / median(times['objm matcher, cold cache']):.3f} "
              f"(goal >= {GOAL})")
    if args.run_problems > 0:
        bs = 64 if 64 in sizes else sizes[0]
        os.environ["OBJM_CACHE_DIR"] = str(renders)
        rate, stats = end_to_end(args.run_problems, bs, args.device, args.precision, renders)
        base = bare_rates[bs]
        print(f"objm run, {args.run_problems} problems, cold: {rate:.2f} crops/s over the whole command "
              f"({stats['elapsed_s']:.1f} s: model load {stats.get('model_load_s')} s, embed {stats.get('embed_s')} s)"
              f"   ratio vs bare forward (batch {bs}) {rate / base:.3f}")
        records.append(Record(name=f"objm run matcher=clip_semfeat n_problems={args.run_problems}, cold cache",
                              figure=rate, unit="crops/s", goal=Goal(f"objm run / bare forward >= {GOAL}", GOAL, ">=",
                                                                     "ratio"),
                              ratio=rate / base, ratio_of=f"whole objm run / bare open_clip forward (batch {bs})",
                              notes=f"{stats['crops_embedded']} crops in {stats['elapsed_s']:.1f} s, start-up and "
                                    f"model load included, batch {bs}"))
    return records


def main() -> None:
    records = measure(parser().parse_args())
    print_records(records)


if __name__ == "__main__":
    main()
