"""Visual matchers: ``S = v_t v_sᵀ`` on an extractor's normalised features.

- ``visual``: any extractor (``matcher.extractor._name_=…``), e.g. a timm DINOv2 ViT;
- ``alexnet_s``, ``resnet50_s``, ``resnet50_g``, ``clip_visual``: the paper's baselines,
  each a fixed extractor (see :mod:`objm_plugins.extractors.torchvision_backbones` and
  :mod:`objm_plugins.extractors.clip`).

Every model-backed matcher is an :class:`objm.embedding.matcher.EmbeddingMatcher` (the core's
base, re-exported here with :func:`~objm.embedding.matcher.build_extractor`): it embeds through
the on-disk embedding cache, the benchmark calls ``prepare`` with each chunk's unique crops
(one batched pass over the cache misses), ``similarity`` then only looks features up, and
``similarity_many`` computes a whole chunk's matrices at once.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

# EmbeddingMatcher and build_extractor live in the core (objm.embedding.matcher); re-exported
# here so that ``from objm_plugins.matchers.visual import EmbeddingMatcher`` keeps working.
from objm.embedding.matcher import STEP_BYTES as _STEP_BYTES  # noqa: F401  (old private name)
from objm.embedding.matcher import EmbeddingMatcher, build_extractor
from objm.errors import ConfigError
from objm.method.similarity import visual_similarity
from objm.protocols import ModelBackedClass
from objm.types import Crop

__all__ = ["EmbeddingMatcher", "VisualMatcher", "AlexNetSMatcher", "ResNet50SMatcher", "ResNet50GMatcher",
           "ClipVisualMatcher", "build_extractor"]

log = logging.getLogger("objm.matcher")


class VisualMatcher(EmbeddingMatcher):
    """``S = v_t v_sᵀ`` with ``v`` the normalised features of any extractor.

    Args:
        extractor: an ``objm.extractors`` name, or a mapping with its ``_name_`` and settings
            (``{_name_: timm, model: vit_small_patch14_dinov2.lvd142m}``); None = that timm DINOv2.
        weights: a local checkpoint file or folder for the extractor; wins over the cache.
        allow_random_weights: random initialisation instead (tests and speed measurements only).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        batch_size: crops per forward pass.
        num_workers: DataLoader preprocessing worker processes; None = automatic (several on a GPU,
            in line on the CPU), 0 = in line.
        precision: ``auto`` (fp16 on CUDA), ``fp32``, ``fp16`` or ``bf16``.
        background: ``keep`` (the crop as cut) or ``mask`` (non-object pixels → mean colour).
        cache: embed through the on-disk embedding cache.
        cache_dtype: the cache's storage precision, ``float32`` or ``float16`` (half the disk).

    Spatial features (AlexNet-S, ResNet50-S) are cached as computed, never pooled: the matcher's
    cosine is over the flattened maps, which pooling would change.

    Raises:
        WeightsMissingError: the weights are not available (one line, exit code 2).
        ConfigError: an invalid option.
    """

    def __init__(self, extractor: str | dict[str, Any] | None = None, weights: str | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep",
                 cache: bool = True, cache_dtype: str = "float32") -> None:
        name, config = self._extractor_config(extractor)
        common = dict(weights=weights, allow_random_weights=allow_random_weights, device=device,
                      batch_size=batch_size, num_workers=num_workers, precision=precision, background=background)
        super().__init__(build_extractor(name, config, common), cache=cache, cache_dtype=cache_dtype)

    @staticmethod
    def _extractor_config(extractor: str | dict[str, Any] | None) -> tuple[str, dict[str, Any]]:
        if extractor is None:
            return "timm", {}
        if isinstance(extractor, str):
            return extractor, {}
        if isinstance(extractor, dict) and extractor.get("_name_"):
            return str(extractor["_name_"]), {k: v for k, v in extractor.items() if not str(k).startswith("_")}
        raise ConfigError(f"matcher.extractor must be an extractor name or a mapping with _name_, got {extractor!r}",
                          hint="e.g. matcher.extractor._name_=timm")

    @classmethod
    def weights_identity_for(cls, extractor: str | dict[str, Any] | None = None, weights: str | None = None,
                             **_: Any) -> str | None:
        """The identity of the weights a config selects (``objm models list``)."""
        from objm.registry import load_plugin

        name, config = cls._extractor_config(extractor)
        ext = load_plugin("extractor", name)
        return ext.weights_identity_for(weights=weights, **config) if isinstance(ext, ModelBackedClass) else None

    def similarity(self, source: Sequence[Crop], target: Sequence[Crop], labels: Sequence[str]) -> np.ndarray:
        """Cosine similarity of the crops' features.

        Args:
            source: crops of the current scene.
            target: crops of the goal scene.
            labels: unused (visual matchers need no labels).

        Returns:
            ``(len(target), len(source))`` float32.
        """
        return visual_similarity(self.features(source), self.features(target))


class _FixedVisualMatcher(VisualMatcher):
    """A visual matcher whose extractor is fixed (the paper's baselines)."""

    _extractor: tuple[str, str] = ("", "")  # (module, class) of the extractor

    def _init(self, config: dict[str, Any], common: dict[str, Any], cache: bool, cache_dtype: str = "float32") -> None:
        import importlib

        module, cls = self._extractor
        extractor_cls = getattr(importlib.import_module(module), cls)
        EmbeddingMatcher.__init__(self, build_extractor(extractor_cls, config, common), cache=cache,
                                  cache_dtype=cache_dtype)

    @classmethod
    def weights_identity_for(cls, **config: Any) -> str | None:
        import importlib

        module, name = cls._extractor
        return getattr(importlib.import_module(module), name).weights_identity_for(**config)


_TV = "objm_plugins.extractors.torchvision_backbones"


class _TorchvisionMatcher(_FixedVisualMatcher):
    def __init__(self, pretrained: str = "IMAGENET1K_V1", weights: str | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep",
                 cache: bool = True, cache_dtype: str = "float32") -> None:
        self._init({"pretrained": pretrained}, dict(
            weights=weights, allow_random_weights=allow_random_weights, device=device, batch_size=batch_size,
            num_workers=num_workers, precision=precision, background=background), cache, cache_dtype)


class AlexNetSMatcher(_TorchvisionMatcher):
    """AlexNet-S: cosine of flattened ImageNet AlexNet ``features[:9]`` (Labbé et al.); options as :class:`VisualMatcher`,
    with ``pretrained`` the torchvision weights tag."""

    _extractor = (_TV, "AlexNetConv3Extractor")


class ResNet50SMatcher(_TorchvisionMatcher):
    """ResNet50-S: cosine of ImageNet ResNet50 features before the final pool (2048×7×7)."""

    _extractor = (_TV, "ResNet50SpatialExtractor")


class ResNet50GMatcher(_TorchvisionMatcher):
    """ResNet50-G: cosine of ImageNet ResNet50 features after the global pool (2048)."""

    _extractor = (_TV, "ResNet50GlobalExtractor")


class ClipVisualMatcher(_FixedVisualMatcher):
    """CLIPVisual: cosine of CLIP image embeddings (image tower only).

    Args:
        model: open_clip architecture, ``hf-hub:org/repo`` or ``local-dir:/path``.
        pretrained: open_clip pretrained tag (the paper's: ``openai``).
        Others: as :class:`VisualMatcher`.
    """

    _extractor = ("objm_plugins.extractors.clip", "ClipExtractor")

    def __init__(self, model: str = "ViT-B-32", pretrained: str | None = "openai", weights: str | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep",
                 cache: bool = True, cache_dtype: str = "float32") -> None:
        self._init({"model": model, "pretrained": pretrained}, dict(
            weights=weights, allow_random_weights=allow_random_weights, device=device, batch_size=batch_size,
            num_workers=num_workers, precision=precision, background=background), cache, cache_dtype)
