"""objm's image-embedding throughput vs the bare open_clip forward pass, at batch 16, 64 and 256.

The model is the one runs use: ``conf/matcher/clip_semfeat.yaml``'s ``model=ViT-B-32
pretrained=openai`` — open_clip's QuickGELU ViT-B-32 with the openai tag's preprocessing —
built by objm's :class:`ClipExtractor` with ``allow_random_weights`` (the tag's
architecture and preprocessing, random weights: speed does not depend on the weights'
values). The bare side is the same architecture built by open_clip itself
(``force_quick_gelu``), loaded with the extractor's weights, so both sides compute the
same embeddings (checked: cosine printed).

Measured side by side, at each batch size, on the same crops, device and precision, as
medians over alternating repeats (A B C, C B A, …; after a warm-up):

- bare open_clip: what a user would write — ``preprocess(PIL image)`` per crop, stack,
  ``model.encode_image`` under ``torch.inference_mode``;
- objm extractor: ``ClipExtractor.encode_images`` (crop → PIL, the same preprocess,
  DataLoader batching and workers, device/precision, normalisation, numpy output);
- objm matcher, cold cache: ``ClipSemFeatMatcher.prepare`` with an empty embedding cache
  (hashing, cache lookups and writes on top of the extractor).

Goals: extractor / bare >= 0.8; matcher (cold cache) / bare >= 0.9 (issue 17 asks 0.9 of
the whole cold ``objm run``, preprocessing overlapped with the forward).

Usage::

    python benchmarks/embedding_throughput.py                          # ViT-B-32 (openai tag), 16/64/256
    python benchmarks/embedding_throughput.py --batch-sizes 64 --repeats 3
    python benchmarks/embedding_throughput.py --model objm-tiny-clip --pretrained none   # seconds on a CPU
"""

from __future__ import annotations

import argparse
from typing import Any

from _common import Goal, Record, alternating_medians, crop_pool, machine, median, print_records, use_temporary_cache

GOAL_EXTRACTOR, GOAL_MATCHER = 0.8, 0.9


def parser() -> argparse.ArgumentParser:
    """The command line (``run`` builds its arguments with it too)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="ViT-B-32", help="open_clip architecture (random weights)")
    p.add_argument("--pretrained", default="openai",
                   help="pretrained tag whose architecture flags and preprocessing apply (no weights are loaded); "
                        "'none' for none")
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[16, 64, 256])
    p.add_argument("--crops", type=int, default=256, help="crops per measurement (at least --min-batches batches)")
    p.add_argument("--min-batches", type=int, default=2, help="each measurement covers at least this many batches")
    p.add_argument("--matcher-at", type=int, nargs="*", default=None,
                   help="batch sizes at which the cold-cache matcher is timed too (default: all; none: never)")
    p.add_argument("--device", default="auto")
    p.add_argument("--precision", default="auto", help="auto (fp16 on CUDA, else fp32), fp32, fp16, bf16")
    p.add_argument("--repeats", type=int, default=5, help="alternating repeats; the median is reported")
    return p


#: Arguments of ``run(quick=True)``: one batch per size, three repeats, the matcher at batch 64 only.
QUICK = ["--crops", "0", "--min-batches", "1", "--repeats", "3", "--matcher-at", "64"]


def run(quick: bool) -> list[Record]:
    """The records of one measurement (``--quick``: fewer crops and repeats; the same model and batch sizes)."""
    return measure(parser().parse_args(QUICK if quick else []))


def _quick_gelu_layers(model: Any) -> Any:
    """QuickGELU modules in ``model`` (the openai tag's activation)."""
    return sum(type(m).__name__ == "QuickGELU" for m in model.modules())


def measure(args: argparse.Namespace) -> list[Record]:
    """Measure, print the detail lines, and return the records."""
    import open_clip
    import torch

    from objm_plugins.extractors._torch_base import crop_to_pil, quiet_library_logs
    from objm_plugins.extractors.clip import ClipExtractor, _tag_cfg
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    pretrained = None if str(args.pretrained).lower() in ("none", "null", "") else args.pretrained
    if args.model == "objm-tiny-clip":
        import tempfile
        from pathlib import Path

        from tiny_models import register_tiny_clip

        register_tiny_clip(Path(tempfile.mkdtemp()))
    use_temporary_cache("throughput")
    sizes = sorted(set(args.batch_sizes))
    n_max = max(max(args.crops, args.min_batches * bs) for bs in sizes)
    all_crops = [c for per_class in crop_pool(16, max(1, -(-n_max // 16))) for c in per_class][:n_max]

    ours = ClipExtractor(model=args.model, pretrained=pretrained, allow_random_weights=True, device=args.device,
                         batch_size=sizes[0], precision=args.precision)
    device, dtype = ours.device, ours.dtype
    tag = _tag_cfg(args.model, pretrained)
    pp = {f"image_{k}": tag[k] for k in ("mean", "std", "interpolation", "resize_mode") if k in tag}
    with quiet_library_logs():  # open_clip's "initialized randomly" line: the weights are loaded next
        bare, _, preprocess = open_clip.create_model_and_transforms(
            args.model, pretrained=None, force_quick_gelu=bool(tag.get("quick_gelu")), **pp)
    bare.load_state_dict(ours.model.state_dict())  # the same weights: the same embeddings
    bare = bare.eval().to(device=device, dtype=dtype)
    sync = torch.cuda.synchronize if device.type == "cuda" else None

    def bare_embed(crops: list) -> Any:
        out = []
        with torch.inference_mode():
            for a in range(0, len(crops), state["batch"]):
                batch = torch.stack([preprocess(crop_to_pil(c)) for c in crops[a:a + state["batch"]]])
                out.append(torch.nn.functional.normalize(bare.encode_image(batch.to(device, dtype=dtype)).float(),
                                                         dim=-1).cpu())
        return torch.cat(out).numpy()

    def matcher_embed(crops: list) -> None:
        use_temporary_cache("throughput-cold")  # every repeat starts cold: all crops embedded
        m = ClipSemFeatMatcher.from_extractor(ours)
        m.prepare(crops)
        assert m.stats()["crops_embedded"] == len(crops)

    state = {"batch": sizes[0]}
    probe = all_crops[:8]
    cosine = float((bare_embed(probe) * ours.encode_images(probe)).sum(1).min())
    matcher_at = sizes if args.matcher_at is None else sorted(set(args.matcher_at) & set(sizes))
    print(f"# embedding throughput: {args.model} (pretrained tag {pretrained or 'none'}: "
          f"{_quick_gelu_layers(ours.model)} QuickGELU layers; random weights), {device} "
          f"{str(dtype).replace('torch.', '')}, {args.repeats} alternating repeats, median")
    print(f"# {machine()}")
    print(f"# same model on both sides: cosine objm vs bare >= {cosine:.6f}")
    records: list[Record] = []
    first = True
    for bs in sizes:
        crops = all_crops[:max(args.crops, args.min_batches * bs)]
        state["batch"] = ours.batch_size = bs  # one model for every batch size
        sides = {"bare open_clip": lambda: bare_embed(crops), "objm extractor": lambda: ours.encode_images(crops)}
        if bs in matcher_at:
            sides["objm matcher, cold cache"] = lambda: matcher_embed(crops)
        # Warm-up once (model build, allocator, cuDNN autotuning), then per size only on a GPU.
        times = alternating_medians(sides, args.repeats, warmup=first or device.type == "cuda", sync=sync)
        first = False
        base = median(times["bare open_clip"])
        notes = f"{args.model}/{pretrained or 'none'} random weights, {len(crops)} crops, {device} " \
                f"{str(dtype).replace('torch.', '')}, median of {args.repeats}"
        for name, ts in times.items():
            t = median(ts)
            rate, ratio = len(crops) / t, base / t
            spread = f"{len(crops) / max(ts):.1f}–{len(crops) / min(ts):.1f}"
            print(f"batch {bs:4d}  {name:26s} {rate:9.1f} crops/s (repeats {spread})   ratio vs bare {ratio:5.2f}")
            goal = None if name == "bare open_clip" else \
                Goal(f"objm / bare >= {GOAL_EXTRACTOR}", GOAL_EXTRACTOR, ">=", "ratio") if name == "objm extractor" \
                else Goal(f"objm / bare >= {GOAL_MATCHER}", GOAL_MATCHER, ">=", "ratio")
            records.append(Record(name=f"{name}, batch {bs}", figure=rate, unit="crops/s", goal=goal,
                                  ratio=None if goal is None else ratio,
                                  ratio_of="" if goal is None else "objm / bare open_clip throughput", notes=notes))
        print(f"RATIO batch {bs}: objm/bare throughput = {base / median(times['objm extractor']):.2f} "
              f"(goal >= {GOAL_EXTRACTOR})")
    return records


def main() -> None:
    records = measure(parser().parse_args())
    print_records(records)


if __name__ == "__main__":
    main()
