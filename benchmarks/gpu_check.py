"""The GPU paths, in one prepared run: CLIP, UOIS and GG-CNN on CUDA in fp32 and fp16, checked and timed.

    python benchmarks/gpu_check.py                # CUDA if visible; else the same code, tiny, on the CPU
    python benchmarks/gpu_check.py --device cpu   # the CPU fallback (what the test runs)

On a CUDA device (issue 17, goal 7), with random weights of the real models' sizes:

- CLIP: objm's :class:`ClipExtractor` (``model=ViT-B-32 pretrained=openai``, as
  ``conf/matcher/clip_semfeat.yaml``) with ``device=cuda`` and ``precision=fp16`` beside
  ``precision=fp32``: the fp16 embeddings must agree with fp32 (cosine >= 0.999 for every
  crop); crops/s of both, beside bare open_clip on the same GPU (the same model and
  weights, fp16), as medians over alternating repeats;
- UOIS-Net-3D: :class:`UOISSegmenter` (``precision=fp16`` and ``fp32``) on a synthetic
  640×480 table-top depth image: the whole ``run`` (DSN, mean shift, RRN), timed, and the
  DSN's fp16 output against fp32 (cosine);
- GG-CNN: :class:`GGCNNGrasper` on ``device=cuda``; objm has no precision option for it,
  so fp16 is measured by this script under ``torch.autocast`` (said so in its records),
  beside fp32, with the quality maps' agreement.

Without a CUDA device it prints ``no CUDA device: GPU figures unmeasured`` and runs the same
code on the CPU in a tiny configuration (``objm-tiny-clip``, narrow UOIS networks, small
images; bf16 stands in for fp16, which objm refuses on a CPU), so the script itself is
tested; those figures say nothing about a GPU. ``run_all.py`` reports the benchmark as
skipped there. Exit status 1 when an agreement check (cosine) fails or a path raises;
speed goals are reported, not checked (a loaded machine misses them).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from _common import Goal, Record, Skip, alternating_medians, crop_pool, machine, median, print_records, \
    use_temporary_cache

GOAL_COSINE = 0.999
NO_CUDA = "no CUDA device: GPU figures unmeasured"


class _Camera:
    """A pinhole camera as UOIS reads it: intrinsics ``K`` and the far plane."""

    def __init__(self, width: int, height: int) -> None:
        f = 0.9 * width
        self.K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], dtype=np.float64)
        self.far = 10.0


def table_scene(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """RGB and metric depth of a table (0.9 m away) with a few boxes on it."""
    rng = np.random.default_rng(seed)
    depth = np.full((height, width), 0.9, np.float32)
    rgb = np.clip(rng.normal(120, 10, (height, width, 3)), 0, 255).astype(np.uint8)
    for _ in range(6):
        w, h = (int(v) for v in rng.integers(max(2, width // 12), max(3, width // 5), 2))
        x, y = int(rng.integers(0, width - w)), int(rng.integers(0, height - h))
        depth[y:y + h, x:x + w] = 0.9 - rng.uniform(0.03, 0.12)
        rgb[y:y + h, x:x + w] = rng.integers(0, 256, 3)
    return rgb, depth


def _cosines(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, np.float64).reshape(len(a), -1), np.asarray(b, np.float64).reshape(len(b), -1)
    return (a * b).sum(1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)


def _section(records: list[Record], name: str, fn: Callable[[], list[Record]]) -> None:
    """Run one part; a part that raises becomes a failed record (the others still run)."""
    try:
        records.extend(fn())
    except Exception as exc:  # reported, and the exit status says so
        message = " ".join(str(exc).split())[:300]
        print(f"{name}: FAILED: {type(exc).__name__}: {message}")
        records.append(Record(name, None, status="failed", reason=f"{type(exc).__name__}: {message}"))


def check(device_name: str, tiny: bool, repeats: int) -> list[Record]:
    """Run every GPU path on ``device_name`` (``tiny``: the small CPU configuration); print and return records."""
    import torch

    from objm.embedding.devices import describe_device, resolve_device

    device = resolve_device(device_name)
    half = "fp16" if device.type == "cuda" else "bf16"
    half_dtype = torch.float16 if half == "fp16" else torch.bfloat16
    sync = torch.cuda.synchronize if device.type == "cuda" else None
    where = describe_device(device) + (" (tiny CPU configuration: not GPU figures)" if tiny else "")
    print(f"# GPU check on {where}; half precision = {half}; {repeats} alternating repeats, median")
    print(f"# {machine()}")
    records: list[Record] = []

    def timed(sides: dict[str, Callable[[], Any]]) -> dict[str, float]:
        return {k: median(v) for k, v in alternating_medians(sides, repeats, sync=sync).items()}

    # ---------------------------------------------------------------- CLIP
    def clip() -> list[Record]:
        import open_clip

        from objm_plugins.extractors._torch_base import crop_to_pil, quiet_library_logs
        from objm_plugins.extractors.clip import ClipExtractor

        if tiny:
            from tiny_models import register_tiny_clip

            model, tag, batch, n = register_tiny_clip(Path(tempfile.mkdtemp())), None, 16, 32
        else:
            model, tag, batch, n = "ViT-B-32", "openai", 256, 1024
        use_temporary_cache("gpu-check")
        crops = [c for per in crop_pool(16, -(-n // 16)) for c in per][:n]
        kw = dict(model=model, pretrained=tag, allow_random_weights=True, device=str(device), batch_size=batch)
        ext32, ext16 = ClipExtractor(precision="fp32", **kw), ClipExtractor(precision=half, **kw)
        e32, e16 = ext32.encode_images(crops), ext16.encode_images(crops)
        cos = float(_cosines(e16, e32).min())
        print(f"CLIP {half} vs fp32 embeddings: min cosine {cos:.6f} over {n} crops (goal >= {GOAL_COSINE})")
        with quiet_library_logs():
            bare, _, preprocess = open_clip.create_model_and_transforms(
                model, pretrained=None, force_quick_gelu=tag == "openai")
        bare.load_state_dict(ext32.model.state_dict())
        bare = bare.eval().to(device=device, dtype=half_dtype)

        def bare_embed() -> None:
            with torch.inference_mode():
                for a in range(0, n, batch):
                    x = torch.stack([preprocess(crop_to_pil(c)) for c in crops[a:a + batch]])
                    bare.encode_image(x.to(device, dtype=half_dtype)).float().cpu()

        t = timed({f"bare open_clip {half}": bare_embed, f"objm {half}": lambda: ext16.encode_images(crops),
                   "objm fp32": lambda: ext32.encode_images(crops)})
        rate = {k: n / v for k, v in t.items()}
        for k, v in rate.items():
            print(f"CLIP {k:22s} {v:9.1f} crops/s")
        notes = f"{model}/{tag or 'none'} random weights, batch {batch}, {n} crops, {where}"
        return [
            Record(f"CLIP {half} vs fp32, min cosine", cos, "", Goal(f">= {GOAL_COSINE}", GOAL_COSINE, ">="),
                   notes=notes),
            Record(f"CLIP objm extractor, {half}", rate[f"objm {half}"], "crops/s",
                   Goal("objm / bare >= 0.8", 0.8, ">=", "ratio"),
                   ratio=rate[f"objm {half}"] / rate[f"bare open_clip {half}"],
                   ratio_of=f"objm / bare open_clip {half}", notes=notes),
            Record(f"CLIP bare open_clip, {half}", rate[f"bare open_clip {half}"], "crops/s", notes=notes),
            Record("CLIP objm extractor, fp32", rate["objm fp32"], "crops/s",
                   ratio=rate[f"objm {half}"] / rate["objm fp32"], ratio_of=f"{half} / fp32 throughput", notes=notes),
        ]

    # ---------------------------------------------------------------- UOIS
    def uois() -> list[Record]:
        from objm_plugins.segmenters.uois import UOISSegmenter, camera_xyz
        from objm_plugins.segmenters.uois_networks import build_dsn, build_rrn

        width, height, fd = (64, 48, 8) if tiny else (640, 480, 64)
        rgb, depth = table_scene(width, height)
        camera = _Camera(width, height)
        torch.manual_seed(0)
        dsn, rrn = build_dsn(fd), build_rrn(fd)
        state = (dsn.state_dict(), rrn.state_dict())
        segs = {}
        for p in ("fp32", half):
            d, r = build_dsn(fd), build_rrn(fd)
            d.load_state_dict(state[0])
            r.load_state_dict(state[1])
            segs[p] = UOISSegmenter.with_networks(d, r, device=str(device), precision=p)
        xyz = torch.from_numpy(camera_xyz(depth, camera)).to(device)
        with torch.no_grad():
            out32, out16 = (torch.cat([o.flatten() for o in segs[p]._dsn(xyz)]).cpu().numpy()[None]
                            for p in ("fp32", half))
        cos = float(_cosines(out16, out32)[0])
        t = timed({f"run, {p}": (lambda p=p: segs[p].run(rgb, depth, camera)) for p in ("fp32", half)})
        result = segs[half].run(rgb, depth, camera)
        print(f"UOIS run(), one {width}x{height} image: fp32 {t['run, fp32']:.3f} s, {half} {t[f'run, {half}']:.3f} s; "
              f"DSN {half} vs fp32 output cosine {cos:.6f}; {int(result.refined.max())} masks (random weights)")
        notes = f"UOISSegmenter.run, {width}x{height} synthetic table, feature width {fd}, random weights, {where}"
        return [Record(f"UOIS run, {half}", t[f"run, {half}"], "s", ratio=t["run, fp32"] / t[f"run, {half}"],
                       ratio_of=f"fp32 / {half} time", notes=notes),
                Record("UOIS run, fp32", t["run, fp32"], "s", notes=notes),
                Record(f"UOIS DSN {half} vs fp32, output cosine", cos, "", notes=notes)]

    # ---------------------------------------------------------------- GG-CNN
    def ggcnn() -> list[Record]:
        from objm_robots.grasping.ggcnn import CROP, GGCNNGrasper, build_ggcnn

        torch.manual_seed(0)
        with tempfile.TemporaryDirectory() as tmp:
            weights = Path(tmp) / "ggcnn_random_statedict.pt"
            torch.save(build_ggcnn().state_dict(), weights)
            grasper = GGCNNGrasper(weights, device=str(device), max_width=0.08)
        depth = table_scene(CROP, CROP)[1].astype(np.float64)

        def autocast_predict() -> tuple[np.ndarray, ...]:
            with torch.autocast(device_type=device.type, dtype=half_dtype):
                return grasper.predict(depth)

        q32, q16 = grasper.predict(depth)[0], autocast_predict()[0]
        cos = float(_cosines(q16[None], q32[None])[0])
        t = timed({"fp32": lambda: grasper.predict(depth), half: autocast_predict})
        print(f"GG-CNN predict, {CROP}x{CROP}: fp32 {1000 * t['fp32']:.1f} ms, {half} (torch.autocast) "
              f"{1000 * t[half]:.1f} ms; quality map cosine {cos:.6f}")
        notes = f"GGCNNGrasper.predict on {CROP}x{CROP} depth, random weights, {where}; {half} via torch.autocast " \
                f"in this script (objm has no precision option for GG-CNN)"
        return [Record(f"GG-CNN predict, {half} (autocast)", 1000 * t[half], "ms", ratio=t["fp32"] / t[half],
                       ratio_of=f"fp32 / {half} time", notes=notes),
                Record("GG-CNN predict, fp32", 1000 * t["fp32"], "ms", notes=notes),
                Record(f"GG-CNN {half} vs fp32, quality map cosine", cos, "", notes=notes)]

    _section(records, "CLIP", clip)
    _section(records, "UOIS", uois)
    _section(records, "GG-CNN", ggcnn)
    return records


def run(quick: bool) -> list[Record]:
    """The records on CUDA (``--quick``: 3 repeats, else 5); without a CUDA device, :class:`Skip`."""
    import torch

    if not torch.cuda.is_available():
        raise Skip(NO_CUDA)
    return check("cuda", tiny=False, repeats=3 if quick else 5)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto", help="auto (CUDA if visible, else the tiny CPU run), cuda, cuda:N, cpu")
    p.add_argument("--repeats", type=int, default=5, help="alternating repeats; the median is reported")
    args = p.parse_args()
    import torch

    cuda = args.device.startswith("cuda") or (args.device == "auto" and torch.cuda.is_available())
    if not cuda:
        print(NO_CUDA)
    t = time.perf_counter()
    records = check(args.device if cuda else "cpu", tiny=not cuda, repeats=args.repeats if cuda else 2)
    print_records(records)
    failed = [r for r in records if r.status == "failed"]
    checks = [r for r in records if r.goal is not None and r.goal.threshold == GOAL_COSINE]
    unmet = [r for r in checks if r.met() is not True]
    print(f"GPU check: {3 - len(failed)} of 3 paths ran; {len(checks) - len(unmet)} of {len(checks)} agreement "
          f"checks met (cosine >= {GOAL_COSINE}); speed goals are reported, not checked "
          f"({time.perf_counter() - t:.0f} s)" + ("" if cuda else f"; {NO_CUDA}"))
    return 1 if failed or unmet else 0


if __name__ == "__main__":
    raise SystemExit(main())
