"""Tiny, randomly initialised models and crops for tests of the model-backed plugins (no network).

- ``TINY_CLIP``: an open_clip architecture (1-layer ViT and text transformer, 32-d
  embeddings) registered with ``open_clip.add_model_config``, so ``model=objm-tiny-clip``
  works like any built-in name;
- :func:`tiny_clip_dir`: a folder as open_clip's ``local-dir:`` expects it
  (``open_clip_config.json`` + ``open_clip_model.safetensors``) holding a *saved* random
  model, to test that weights really load;
- :func:`make_crops`: small coloured crops with labels.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from objm.types import Crop

TINY_CLIP = "objm-tiny-clip"
TINY_CLIP_CFG = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 32, "layers": 1, "width": 64, "patch_size": 16, "head_width": 32},
    "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}
#: Command-line overrides that run a CLIP-backed matcher on ``TINY_CLIP`` (random weights, CPU).
TINY_CLIP_OVERRIDES = [f"matcher.model={TINY_CLIP}", "matcher.pretrained=null", "matcher.allow_random_weights=true",
                       "device=cpu"]
#: timm's own tiny test architectures (random init only; they have published weights but we never fetch them).
TINY_TIMM = "test_vit"

COLOURS = {"red": (220, 30, 30), "green": (30, 200, 40), "blue": (30, 40, 220), "yellow": (230, 220, 30),
           "cyan": (30, 210, 220), "magenta": (210, 40, 200)}


def register_tiny_clip(folder: Path) -> str:
    """Register ``TINY_CLIP`` with open_clip (idempotent); returns its name."""
    import open_clip

    if TINY_CLIP not in open_clip.list_models():
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{TINY_CLIP}.json"
        path.write_text(json.dumps(TINY_CLIP_CFG))
        open_clip.add_model_config(path)
    return TINY_CLIP


def tiny_clip_dir(folder: Path, seed: int = 123) -> tuple[Path, object]:
    """A ``local-dir:`` folder with a saved random tiny CLIP; returns (folder, the model)."""
    import open_clip
    import torch
    from safetensors.torch import save_file

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "open_clip_config.json").write_text(json.dumps({"model_cfg": TINY_CLIP_CFG, "preprocess_cfg": {}}))
    torch.manual_seed(seed)
    model = open_clip.create_model(f"local-dir:{folder}", load_weights=False, pretrained_text=False).eval()
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(folder / "open_clip_model.safetensors"))
    return folder, model


def make_crop(label: str, key: str, size: int = 20, seed: int = 0, mask_fraction: float = 1.0) -> Crop:
    """A noisy square of ``label``'s colour; ``mask_fraction`` < 1 masks only the left part."""
    rng = np.random.default_rng(seed)
    img = np.clip(np.array(COLOURS[label])[None, None, :] + rng.normal(0, 15, (size, size, 3)), 0, 255)
    mask = np.zeros((size, size), bool)
    mask[:, : max(1, int(round(size * mask_fraction)))] = True
    return Crop(image=img.astype(np.uint8), mask=mask, label=label, instance=f"{label}-{seed}", key=key)


def make_crops(labels: list[str], prefix: str = "t", seed: int = 0) -> list[Crop]:
    """One crop per label, keys ``{prefix}/{i}``."""
    return [make_crop(lab, f"{prefix}/{i}", seed=seed + i) for i, lab in enumerate(labels)]
