"""objm's image-embedding throughput vs the bare open_clip forward pass (goal: ratio >= 0.8).

Both sides embed the same crops, with the same model, batch size, device and precision,
measured side by side in one run (best of ``--repeats``, after a warm-up):

- bare open_clip: what a user would write — ``preprocess(PIL image)`` per crop, stack,
  ``model.encode_image`` under ``torch.inference_mode``;
- objm: ``ClipExtractor.encode_images`` (crop → PIL, the same preprocess, DataLoader
  batching and workers, device/half precision, normalisation, numpy output);
- objm through the matcher with a cold embedding cache (``prepare``: hashing, cache
  lookups and writes on top), reported as a second ratio.

Usage::

    python benchmarks/embedding_throughput.py                     # ViT-B-32, 256 crops
    python benchmarks/embedding_throughput.py --model objm-tiny-clip --crops 128   # seconds on a CPU
"""

from __future__ import annotations

import argparse
import time

from _common import crop_pool, machine, use_temporary_cache


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="ViT-B-32", help="open_clip architecture (random weights)")
    parser.add_argument("--crops", type=int, default=256)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    import open_clip
    import torch

    from objm.embedding.devices import resolve_device, resolve_dtype
    from objm_plugins.extractors._torch_base import crop_to_pil
    from objm_plugins.extractors.clip import ClipExtractor
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    if args.model == "objm-tiny-clip":
        from pathlib import Path
        import tempfile

        from tiny_models import register_tiny_clip

        register_tiny_clip(Path(tempfile.mkdtemp()))
    use_temporary_cache("throughput")
    crops = [c for per_class in crop_pool(16, max(1, args.crops // 16)) for c in per_class][: args.crops]
    device = resolve_device(args.device)
    dtype = resolve_dtype(device, "auto")

    ours = ClipExtractor(model=args.model, pretrained=None, allow_random_weights=True, device=args.device,
                         batch_size=args.batch_size)
    bare, _, preprocess = open_clip.create_model_and_transforms(args.model, pretrained=None)
    bare = bare.eval().to(device=device, dtype=dtype)

    def run_bare() -> None:
        with torch.inference_mode():
            for a in range(0, len(crops), args.batch_size):
                batch = torch.stack([preprocess(crop_to_pil(c)) for c in crops[a:a + args.batch_size]])
                bare.encode_image(batch.to(device, dtype=dtype)).float().cpu()

    def run_ours() -> None:
        ours.encode_images(crops)

    def run_matcher() -> None:
        use_temporary_cache("throughput-cold")  # every repeat starts cold: all crops embedded
        m = ClipSemFeatMatcher.from_extractor(ours)
        m.prepare(crops)
        assert m.stats()["crops_embedded"] == len(crops)

    sides = (("bare open_clip", run_bare), ("objm extractor", run_ours), ("objm matcher, cold cache", run_matcher))
    for _, fn in sides:
        fn()  # warm-up: model build, cuDNN autotuning, allocator
    # Interleaved repeats, best of each: load from other processes hits all sides alike.
    timings: dict[str, float] = {name: float("inf") for name, _ in sides}
    for _ in range(args.repeats):
        for name, fn in sides:
            if device.type == "cuda":
                torch.cuda.synchronize()
            t = time.perf_counter()
            fn()
            if device.type == "cuda":
                torch.cuda.synchronize()
            timings[name] = min(timings[name], time.perf_counter() - t)

    print(f"# embedding throughput: {args.model}, {len(crops)} crops, batch {args.batch_size}, "
          f"{device} {str(dtype).replace('torch.', '')}, random weights")
    print(f"# {machine()}")
    base = len(crops) / timings["bare open_clip"]
    for name, seconds in timings.items():
        rate = len(crops) / seconds
        print(f"{name:28s} {rate:9.1f} crops/s   ratio vs bare {rate / base:5.2f}")
    ratio = timings["bare open_clip"] / timings["objm extractor"]
    print(f"RATIO objm/bare throughput = {ratio:.2f} (goal >= 0.8)")


if __name__ == "__main__":
    main()
