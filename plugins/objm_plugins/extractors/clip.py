"""CLIP image and text towers through open_clip: ``Φ_v`` and ``Φ_s`` of CLIP-SemFeat.

Any architecture/pretrained pair open_clip knows works (``model=ViT-B-32
pretrained=openai`` is the paper's), and so do ``model=hf-hub:org/repo`` ids and local
checkpoints (``weights=/path/file.safetensors``, or a folder holding
``open_clip_config.json`` plus a checkpoint, as open_clip's ``local-dir:`` expects).

Weights are loaded by objm, not by open_clip's factory: the architecture is built with
no weights, then the resolved checkpoint is loaded *strictly* (safetensors or
``torch.load(weights_only=True)``), so a missing or mismatched file is an error and
never open_clip's "initialized randomly" log line. A pretrained tag's QuickGELU flag and
preprocessing (mean, std, interpolation, resize mode) are applied as open_clip would.

Constructing the extractor imports no model library (open_clip costs seconds and hundreds of
MB): an architecture name is checked against the configs open_clip ships
(``open_clip/model_configs/*.json``, found without importing it), the weights through objm's
remembered specs; open_clip is imported only for a name it does not ship (an error with
suggestions, or an architecture registered at run time) and when the model is built, on the first
crop that is not in the embedding cache.
"""

from __future__ import annotations

import functools
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np

from objm.errors import ConfigError, DataError
from objm.weights.resolve import WeightsSpec, resolve
from objm.weights.sources import open_clip_spec
from objm_plugins.extractors._torch_base import TorchExtractor, library_version_of

__all__ = ["ClipExtractor"]

_LOCAL_DIR = "local-dir:"


@functools.lru_cache(maxsize=1)
def shipped_architectures() -> frozenset[str]:
    """The architecture names open_clip ships (its ``model_configs/*.json``), read without importing it.

    Returns:
        The names (empty when open_clip is not installed).
    """
    spec = importlib.util.find_spec("open_clip")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    return frozenset(p.stem for folder in folders for p in (Path(folder) / "model_configs").glob("*.json"))


def check_architecture(model: str, pretrained: str | None) -> None:
    """Fail unless open_clip knows the architecture ``model``, importing open_clip only when it must.

    A shipped name passes without an import; any other is asked of open_clip itself (already
    imported: free), which also knows architectures registered at run time
    (``open_clip.add_model_config``).

    Raises:
        ConfigError: an unknown name, with the closest known ones.
    """
    if model in shipped_architectures() and sys.modules.get("open_clip") is None:
        return
    import open_clip

    if model not in open_clip.list_models():
        open_clip_spec(model, pretrained)  # raises the ConfigError with suggestions


def encode_text_trimmed(model: Any, tokens: Any) -> Any:
    """open_clip's ``model.encode_text(tokens)``, run only up to the batch's last end-of-text token.

    A prompt is a few tokens padded to the context length (77): in a causal text tower pooled at
    its end-of-text token (openai-style CLIP: ``text_pool_type="argmax"``, a causal
    ``attn_mask``), no token attends to the padding after it, so the positions past the batch's
    last end-of-text token change nothing that is pooled and are not computed — the same
    features (bit-identical here: ``tests/unit/test_extractors.py``) at a fraction of the cost.
    Any other tower (another pooling, no or a non-causal mask, a custom text model) runs
    open_clip's own ``encode_text``.
    """
    import open_clip
    import torch

    mask = getattr(model, "attn_mask", None)
    plain = type(model)._encode_text is getattr(open_clip.model.CLIP, "_encode_text", None)
    if (not plain or getattr(model, "text_pool_type", None) != "argmax" or not isinstance(mask, torch.Tensor)
            or mask.dim() != 2 or tokens.dim() != 2 or tokens.shape[1] != mask.shape[0]
            or not torch.equal(torch.isinf(mask), torch.ones_like(mask, dtype=torch.bool).triu(1))):
        return model.encode_text(tokens)
    n = int(tokens.argmax(dim=-1).max()) + 1  # up to and including the last end-of-text token
    tokens = tokens[:, :n]
    cast = model.transformer.get_cast_dtype()
    x = model.token_embedding(tokens).to(cast) + model.positional_embedding[:n].to(cast)
    x = model.ln_final(model.transformer(x, attn_mask=mask[:n, :n]))
    x = x[torch.arange(x.shape[0], device=x.device), tokens.argmax(dim=-1)]  # open_clip's "argmax" pooling
    projection = model.text_projection
    if projection is None:
        return x
    return projection(x) if isinstance(projection, torch.nn.Linear) else x @ projection


def _tag_cfg(model: str, pretrained: str | None) -> dict[str, Any]:
    import open_clip

    if model.startswith(("hf-hub:", _LOCAL_DIR)) or not pretrained:
        return {}
    return dict(open_clip.get_pretrained_cfg(model, pretrained) or {})


class ClipExtractor(TorchExtractor):
    """CLIP (open_clip) image and text embeddings, L2-normalised.

    Args:
        model: an open_clip architecture (``ViT-B-32``), ``hf-hub:org/repo`` or
            ``local-dir:/path`` (a folder with ``open_clip_config.json`` and a checkpoint).
        pretrained: open_clip's pretrained tag (``openai``); ignored for ``hf-hub:``/``local-dir:``.
        weights: a local checkpoint file (for ``model``'s architecture) or folder; wins over the cache.
        allow_random_weights: random initialisation instead (tests and speed measurements only).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        batch_size: crops (or texts) per forward pass.
        num_workers: DataLoader preprocessing worker processes; None = automatic (several on a GPU,
            in line on the CPU), 0 = in line.
        precision: ``auto`` (fp16 on CUDA), ``fp32``, ``fp16`` or ``bf16``.
        background: ``keep`` (the crop as cut) or ``mask`` (non-object pixels → mean colour).

    Raises:
        WeightsMissingError: the weights are not available (one line, exit code 2).
        ConfigError: an unknown model or tag, or an invalid option.
    """

    name = "clip"

    def __init__(self, model: str = "ViT-B-32", pretrained: str | None = "openai", weights: str | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep") -> None:
        if not isinstance(model, str) or not model:
            raise ConfigError(f"model must be an open_clip model name, got {model!r}", hint="e.g. model=ViT-B-32")
        if model.startswith(_LOCAL_DIR):
            weights, model = weights or model[len(_LOCAL_DIR):], _LOCAL_DIR.rstrip(":")
        elif not model.startswith("hf-hub:"):
            check_architecture(model, pretrained)
        self._model_name = model
        self.pretrained = pretrained
        self._local = weights not in (None, "")
        self._tokenizer: Any = None
        self.texts_encoded = 0
        super().__init__(weights=weights, allow_random_weights=allow_random_weights, device=device,
                         batch_size=batch_size, num_workers=num_workers, precision=precision,
                         background=background, option="extractor.weights")

    @property
    def model_id(self) -> str:
        if self._model_name == "local-dir" or self._model_name.startswith("hf-hub:"):
            return self._model_name
        return f"{self._model_name}/{self.pretrained}" if self.pretrained else self._model_name

    @classmethod
    def weights_identity_for(cls, model: str = "ViT-B-32", pretrained: str | None = "openai",
                             weights: str | None = None, **_: Any) -> str:
        """The identity of the weights a config selects (``objm models list``), without loading anything."""
        if weights or str(model).startswith(_LOCAL_DIR):
            return f"open_clip:{model}/file:{Path(str(weights or model[len(_LOCAL_DIR):])).name}"
        return open_clip_spec(model, pretrained).identity

    def weights_spec(self) -> WeightsSpec:
        from objm.weights.resolve import WeightsFile

        local_files = (
            # A local folder may bring its own architecture config (required for local-dir:).
            WeightsFile(role="config", filename="open_clip_config.json", required=self._model_name == "local-dir"),
            WeightsFile(role="checkpoint", filename="open_clip_model.safetensors",
                        hf_filenames=("open_clip_model.safetensors", "open_clip_pytorch_model.bin",
                                      "open_clip_pytorch_model.pth", "model.safetensors", "pytorch_model.bin")),
        )
        if self._model_name == "local-dir" or (self._local and not self.pretrained):
            return WeightsSpec(identity=f"open_clip:{self._model_name}", family="open_clip",
                               arch=self._model_name, files=local_files)
        spec = open_clip_spec(self._model_name, self.pretrained)
        if self._model_name.startswith("hf-hub:") or not self._local:
            return spec
        return WeightsSpec(spec.identity, spec.family, spec.arch, local_files)

    def preprocess_signature(self) -> dict[str, Any]:
        # The installed version from the package metadata (what open_clip.__version__ says), no import.
        return {**super().preprocess_signature(), "open_clip": library_version_of("open_clip_torch", "open_clip")}

    # --- model ---------------------------------------------------------------------------------

    def _config_dir(self) -> Path | None:
        """Folder of the ``open_clip_config.json`` that defines the architecture, if any."""
        config = self.resolved.paths.get("config")
        if config is not None:
            return Path(config).parent
        if self._model_name.startswith("hf-hub:") or self._model_name == "local-dir":
            # Random weights of an architecture described only by its config file.
            spec = self.weights_spec()
            only_config = WeightsSpec(spec.identity, spec.family, spec.arch,
                                      tuple(f for f in spec.files if f.role == "config"))
            return Path(resolve(only_config, option="extractor.weights").paths["config"]).parent
        return None

    def _build(self) -> tuple[Any, Callable[[Any], Any], Sequence[float]]:
        import open_clip
        from open_clip.transform import PreprocessCfg, image_transform_v2

        config_dir = self._config_dir()
        common = dict(pretrained_image=False, pretrained_text=False, load_weights=False, device="cpu")
        if config_dir is not None:
            name = f"{_LOCAL_DIR}{config_dir}"
            model = open_clip.create_model(name, **common)
        else:
            tag = _tag_cfg(self._model_name, self.pretrained)
            pp = {k: tag[k] for k in ("mean", "std", "interpolation", "resize_mode") if k in tag}
            name = self._model_name
            model = open_clip.create_model(name, None, force_quick_gelu=bool(tag.get("quick_gelu")),
                                           force_preprocess_cfg=pp or None, **common)
        checkpoint = self.resolved.checkpoint
        if checkpoint is not None:
            try:
                incompatible = open_clip.load_checkpoint(model, str(checkpoint), strict=True, weights_only=True)
            except Exception as exc:  # a mismatched or unsafe checkpoint
                raise DataError(f"cannot load {checkpoint} into open_clip {self.model_id}: {type(exc).__name__}: "
                                f"{' '.join(str(exc).split())[:300]}",
                                hint="check that model/pretrained match the weights file") from None
            self.check_loaded(incompatible, checkpoint)
        self._tokenizer = open_clip.get_tokenizer(name)
        cfg = PreprocessCfg(**open_clip.get_model_preprocess_cfg(model))
        return model, image_transform_v2(cfg, is_train=False), cfg.mean

    def _forward(self, model: Any, batch: Any) -> Any:
        return model.encode_image(batch)

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray:
        """L2-normalised text features, ``F(Φ_s, Y)``.

        Args:
            texts: prompts.

        Returns:
            ``(len(texts), d)`` float32, unit-norm rows.
        """
        import torch

        if not texts:
            return np.zeros((0, 0), dtype=np.float32)
        model = self.model
        out = []
        with torch.inference_mode():
            for start in range(0, len(texts), self.batch_size):
                tokens = self._tokenizer(list(texts[start:start + self.batch_size])).to(self.device)
                feats = encode_text_trimmed(model, tokens).float()
                out.append(torch.nn.functional.normalize(feats, dim=-1).cpu())
        self.texts_encoded += len(texts)
        return torch.cat(out).numpy()
