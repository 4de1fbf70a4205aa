"""Any timm model's pooled features (e.g. DINOv2 ViTs), for backbones the paper did not try.

``model`` is a timm name with its pretrained tag (``vit_small_patch14_dinov2.lvd142m``;
without a tag, timm's default weights) or ``hf-hub:org/repo``. The checkpoint is
resolved by objm (local path → cache → download) and handed to timm as a local file,
so timm's own conversions apply and its strict load checks every parameter; the
classifier is then removed (``reset_classifier(0)``), leaving the pooled pre-logits
features. Preprocessing is timm's evaluation transform from the model's data config.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Callable

from objm.errors import ConfigError, DataError
from objm.weights.resolve import WeightsSpec
from objm.weights.sources import timm_full_name, timm_spec
from objm_plugins.extractors._torch_base import TorchExtractor, library_version_of

__all__ = ["TimmExtractor"]


class TimmExtractor(TorchExtractor):
    """Pooled features of a timm model, L2-normalised.

    Args:
        model: timm ``arch.tag`` or ``hf-hub:org/repo``.
        weights: a local checkpoint file, or a folder with one (plus timm's ``config.json``).
        allow_random_weights: random initialisation instead (tests and speed measurements only).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        batch_size: crops per forward pass.
        num_workers: DataLoader preprocessing worker processes; None = automatic (several on a GPU,
            in line on the CPU), 0 = in line.
        precision: ``auto`` (fp16 on CUDA), ``fp32``, ``fp16`` or ``bf16``.
        background: ``keep`` (the crop as cut) or ``mask`` (non-object pixels → mean colour).

    Raises:
        WeightsMissingError: the weights are not available (one line, exit code 2).
        ConfigError: an unknown model or an invalid option.
    """

    name = "timm"

    def __init__(self, model: str = "vit_small_patch14_dinov2.lvd142m", weights: str | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep") -> None:
        if not isinstance(model, str) or not model:
            raise ConfigError(f"model must be a timm model name, got {model!r}",
                              hint="e.g. model=vit_small_patch14_dinov2.lvd142m")
        if allow_random_weights and not model.startswith("hf-hub:"):
            import timm

            if not timm.is_model(model.split(".", 1)[0]):
                timm_full_name(model)  # raises the ConfigError with suggestions
            self._model_name = model
        else:
            self._model_name = timm_full_name(model)
        super().__init__(weights=weights, allow_random_weights=allow_random_weights, device=device,
                         batch_size=batch_size, num_workers=num_workers, precision=precision,
                         background=background, option="extractor.weights")

    @property
    def model_id(self) -> str:
        return self._model_name

    @classmethod
    def weights_identity_for(cls, model: str = "vit_small_patch14_dinov2.lvd142m", weights: str | None = None,
                             **_: Any) -> str:
        """The identity of the weights a config selects (``objm models list``)."""
        if weights:
            return f"timm:{model}/file:{Path(str(weights)).name}"
        return f"timm:{timm_full_name(model)}"

    def weights_spec(self) -> WeightsSpec:
        spec = timm_spec(self._model_name)
        if any(f.role == "config" for f in spec.files):
            return spec
        from objm.weights.resolve import WeightsFile

        # A local folder may bring timm's config.json (an architecture timm does not ship).
        return WeightsSpec(spec.identity, spec.family, spec.arch,
                           spec.files + (WeightsFile(role="config", filename="config.json", required=False),))

    def preprocess_signature(self) -> dict[str, Any]:
        return {**super().preprocess_signature(), "timm": library_version_of("timm")}  # from its metadata: no import

    def _build(self) -> tuple[Any, Callable[[Any], Any], Sequence[float]]:
        import timm
        from timm.data import create_transform, resolve_data_config

        checkpoint = self.resolved.checkpoint
        config_path = self.resolved.paths.get("config")
        name, kwargs = self._model_name, {}
        overlay: dict[str, Any] = {}
        if config_path is not None:  # the architecture from timm's config.json (hf-hub or a local folder)
            cfg = json.loads(Path(config_path).read_text())
            name = cfg.get("architecture") or name
            overlay = dict(cfg.get("pretrained_cfg") or {})
            kwargs = dict(cfg.get("model_args") or {})
            if cfg.get("num_classes") is not None:
                kwargs["num_classes"] = cfg["num_classes"]
        if name.startswith("hf-hub:"):
            raise DataError(f"timm model {name}: its config.json was not found", hint="run `objm models pull` for it")
        if checkpoint is None:
            model = timm.create_model(name, pretrained=False, **kwargs)
        else:
            try:
                # Default num_classes: timm's load stays strict (it relaxes only to drop a classifier).
                model = timm.create_model(name, pretrained=True, pretrained_cfg_overlay={**overlay,
                                                                                       "file": str(checkpoint)},
                                          **kwargs)
            except Exception as exc:  # mismatched checkpoint
                raise DataError(f"cannot load {checkpoint} into timm {name}: {type(exc).__name__}: "
                                f"{' '.join(str(exc).split())[:300]}",
                                hint="check that the model name matches the weights") from None
        model.reset_classifier(0)  # pooled pre-logits features
        data_cfg = resolve_data_config({}, model=model)
        return model, create_transform(**data_cfg, is_training=False), data_cfg["mean"]

    def _forward(self, model: Any, batch: Any) -> Any:
        return model(batch)
