"""ImageNet CNN features of the paper's visual baselines (torchvision models).

- ``alexnet_conv3``: AlexNet-S, the flattened activations of Labbé et al. (2020): in
  torchvision terms ``features[:9]``, the output of the 4th convolution before its ReLU,
  256×13×13 = 43,264 values for a 224×224 input.
- ``resnet50_spatial``: ResNet50-S, ``layer4``'s output before the final pool,
  2048×7×7 = 100,352 values.
- ``resnet50_global``: ResNet50-G, after the global average pool, 2048 values.

Weights are torchvision's ImageNet checkpoints (``IMAGENET1K_V1`` by default: the
weights ``pretrained=True`` gave when the paper was written), loaded strictly with
``torch.load(weights_only=True)``; preprocessing is the weights' own evaluation transform
(resize 256, centre crop 224, ImageNet mean/std).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Callable

from objm.weights.resolve import WeightsSpec
from objm.weights.sources import torchvision_spec
from objm_plugins.extractors._torch_base import TorchExtractor, library_version_of

__all__ = ["TorchvisionBackbone", "AlexNetConv3Extractor", "ResNet50SpatialExtractor", "ResNet50GlobalExtractor"]


class TorchvisionBackbone(TorchExtractor):
    """A torchvision classifier cut at a named layer (subclasses choose model and tap).

    Args:
        pretrained: torchvision weights tag (``IMAGENET1K_V1``).
        weights: a local checkpoint file (a torchvision state dict); wins over the cache.
        allow_random_weights: random initialisation instead (tests and speed measurements only).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        batch_size: crops per forward pass.
        num_workers: DataLoader preprocessing worker processes; None = automatic (several on a GPU,
            in line on the CPU), 0 = in line.
        precision: ``auto`` (fp16 on CUDA), ``fp32``, ``fp16`` or ``bf16``.
        background: ``keep`` (the crop as cut) or ``mask`` (non-object pixels → mean colour).

    Raises:
        WeightsMissingError: the weights are not available (one line, exit code 2).
        ConfigError: an unknown tag or an invalid option.
    """

    #: torchvision model name.
    arch = "alexnet"
    #: The layer the features are read from (documentation and cache signature).
    tap = ""

    def __init__(self, pretrained: str = "IMAGENET1K_V1", weights: str | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep") -> None:
        self.pretrained = pretrained
        torchvision_spec(self.arch, pretrained)  # validates the tag, whose transform random weights use too
        super().__init__(weights=weights, allow_random_weights=allow_random_weights, device=device,
                         batch_size=batch_size, num_workers=num_workers, precision=precision,
                         background=background, option="extractor.weights")

    @property
    def model_id(self) -> str:
        return f"{self.arch}/{self.tap}"

    @classmethod
    def weights_identity_for(cls, pretrained: str = "IMAGENET1K_V1", weights: str | None = None, **_: Any) -> str:
        """The identity of the weights a config selects (``objm models list``)."""
        if weights:
            from pathlib import Path

            return f"torchvision:{cls.arch}/file:{Path(str(weights)).name}"
        return f"torchvision:{cls.arch}/{pretrained}"

    def weights_spec(self) -> WeightsSpec:
        return torchvision_spec(self.arch, self.pretrained)

    def preprocess_signature(self) -> dict[str, Any]:
        return {**super().preprocess_signature(), "tap": self.tap, "pretrained": self.pretrained,
                "torchvision": library_version_of("torchvision")}  # from its metadata: no import

    def _network(self) -> Any:
        """The torchvision model, randomly initialised."""
        from torchvision.models import get_model

        return get_model(self.arch, weights=None)

    def _build(self) -> tuple[Any, Callable[[Any], Any], Sequence[float]]:
        from torchvision.models import get_model_weights

        net = self._network()
        checkpoint = self.resolved.checkpoint
        if checkpoint is not None:
            # strict: every parameter must come from the file with its shape, none may be left random.
            self.load_checked(net, checkpoint)
        transform = get_model_weights(self.arch)[self.pretrained].transforms()
        return self._cut(net), transform, transform.mean

    def _cut(self, net: Any) -> Any:
        """The part of ``net`` up to the tap."""
        raise NotImplementedError

    def _forward(self, model: Any, batch: Any) -> Any:
        return model(batch)


class AlexNetConv3Extractor(TorchvisionBackbone):
    """AlexNet-S: flattened ``features[:9]`` of ImageNet AlexNet (256×13×13 at 224 px)."""

    name = "alexnet_conv3"
    arch = "alexnet"
    tap = "features[:9]"

    def _cut(self, net: Any) -> Any:
        return net.features[:9]


class ResNet50SpatialExtractor(TorchvisionBackbone):
    """ResNet50-S: flattened ``layer4`` output, before the final pool (2048×7×7 at 224 px)."""

    name = "resnet50_spatial"
    arch = "resnet50"
    tap = "layer4"

    def _cut(self, net: Any) -> Any:
        import torch

        return torch.nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool,
                                   net.layer1, net.layer2, net.layer3, net.layer4)


class ResNet50GlobalExtractor(ResNet50SpatialExtractor):
    """ResNet50-G: ``layer4`` after the global average pool (2048)."""

    name = "resnet50_global"
    tap = "avgpool"

    def _cut(self, net: Any) -> Any:
        import torch

        return torch.nn.Sequential(super()._cut(net), net.avgpool, torch.nn.Flatten(1))
