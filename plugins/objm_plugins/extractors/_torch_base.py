"""What every torch-backed extractor shares: weights, device, batching, preprocessing.

:class:`TorchExtractor` checks its weights *eagerly* in the constructor (a missing
checkpoint fails in seconds, before any data is touched) and builds the network
*lazily*, on the first crop it must embed: a run whose crops are all in the embedding
cache never loads the model at all.

Crops are embedded as the dataset cut them: the object's bounding box, background
pixels included (``background: keep``, the default and what the paper's matchers see).
``background: mask`` instead paints the pixels outside ``crop.mask`` with the model's
mean colour (zero after normalisation), so only the object's own pixels carry signal.
Each model then applies its own published evaluation transform (open_clip's
``preprocess``, torchvision's ``weights.transforms()``, timm's data config).

Inference runs in full batches of ``batch_size`` (only a call's last batch is smaller) under
:func:`torch.inference_mode`, on ``device`` (``auto``: cuda > mps > cpu) in ``precision``
(``auto``: float16 on CUDA; ``bf16`` runs the whole network in bfloat16, fast on CPUs with
AVX-512 BF16/AMX). Preprocessing: ``num_workers=N`` runs it in N DataLoader worker processes,
overlapped with the forward pass; ``null`` (automatic) does so on a GPU (several workers) and, on
the CPU, runs it in line between forwards, a batch at a time: the forward already keeps every
core busy there (preprocessing a sim crop costs ~1 ms beside ~40 ms of ViT-B-32 forward), and
overlapping it bought nothing (``benchmarks/embedding_pipeline.py``, ViT-B-32 at batch 64 on 2
cores: in line 0.92 of the bare forward, one worker process 0.91; a background thread, measured
before it was removed, 0.91 against 0.95 in line). Every way gives the same tensors, hence the
same embeddings.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import numpy as np

from objm.weights.checkpoints import load_into, load_state_dict
from objm.embedding.devices import device_type, dtype_name, native_bf16, resolve_device
from objm.errors import ConfigError, DataError
from objm.types import Crop
from objm.weights.resolve import ResolvedWeights, WeightsSpec, random_weights, resolve
from objm.weights.spec_memo import library_version

__all__ = ["BACKGROUNDS", "RANDOM_SEED", "TorchExtractor", "load_state_dict", "crop_to_pil", "quiet_library_logs",
           "library_version_of"]

log = logging.getLogger("objm.weights")

#: Accepted values of ``background``.
BACKGROUNDS = ("keep", "mask")
#: torch seed of random initialisation: a "random" model is the same model in every run,
#: so its cached embeddings stay valid.
RANDOM_SEED = 0


def library_version_of(distribution: str, module: str | None = None) -> str:
    """A library's version without its local suffix (``2.5.1+cpu`` → ``2.5.1``), from its metadata.

    The package metadata is read without importing the library; only a library installed
    without metadata (a source checkout) is imported to ask its ``__version__``.
    """
    version = library_version(distribution)
    if version is None:
        import importlib

        version = str(importlib.import_module(module or distribution).__version__)
    return version.split("+")[0]


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}", hint=f"e.g. {name}=64")
    return int(value)


def crop_to_pil(crop: Crop, background: str = "keep", fill: tuple[int, int, int] = (0, 0, 0)) -> Any:
    """A crop as a PIL RGB image, its background kept or painted over.

    Args:
        crop: the crop.
        background: ``keep`` (the box as cut) or ``mask`` (pixels outside the mask → ``fill``).
        fill: RGB colour of masked-out pixels.
    """
    from PIL import Image

    image = crop.image
    if background == "mask":
        image = image.copy()
        image[~crop.mask] = fill
    return Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8), mode="RGB")


@contextmanager
def quiet_library_logs() -> Iterator[None]:
    """Silence INFO/WARNING records while a model library builds a model.

    open_clip logs every construction step on the *root* logger (``logging.info``), and
    objm's run log shows INFO: that would bury the run's own output. objm checks the
    outcome itself (strict loads), so those records carry nothing a user needs.
    """
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(previous)


class _CropDataset:
    """Crops → preprocessed tensors (one by one in DataLoader workers, or a batch at a time in line)."""

    def __init__(self, crops: Sequence[Crop], transform: Callable[[Any], Any], background: str,
                 fill: tuple[int, int, int]) -> None:
        self.crops, self.transform, self.background, self.fill = list(crops), transform, background, fill

    def __len__(self) -> int:
        return len(self.crops)

    def __getitem__(self, i: int) -> Any:
        return self.transform(crop_to_pil(self.crops[i], self.background, self.fill))

    def batch(self, start: int, stop: int) -> Any:
        """Items ``start:stop`` stacked into one tensor (what the DataLoader's default collate makes)."""
        import torch

        return torch.stack([self[i] for i in range(start, stop)])


class TorchExtractor:
    """Base of the torch extractors: subclasses say which weights and how to build and run the model.

    Subclasses implement :meth:`weights_spec`, :meth:`_build` (→ model, transform, mean)
    and :meth:`_forward` (a preprocessed batch → ``(n, d)`` features), and may extend
    :meth:`preprocess_signature`.

    Args:
        weights: an explicit local checkpoint file or folder; wins over the cache.
        allow_random_weights: use random initialisation instead of pretrained weights
            (tests and speed measurements only): no lookup, no download, a warning, and
            ``weights_identity == "random"``.
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        batch_size: crops per forward pass.
        num_workers: DataLoader preprocessing worker processes; None = automatic (several on a GPU, in
            line on the CPU); 0 = in line, between forwards.
        precision: ``auto`` (fp16 on CUDA, else fp32), ``fp32``, ``fp16`` or ``bf16``.
        background: ``keep`` or ``mask`` (see the module docstring).
        option: the config key of ``weights``, named in error messages.

    Raises:
        WeightsMissingError: the weights are not available (exit code 2, one line).
        ConfigError: an invalid option.
    """

    #: Entry-point name (recorded in the embedding cache's signature).
    name = "torch"

    def __init__(self, *, weights: str | None = None, allow_random_weights: bool = False, device: str = "auto",
                 batch_size: int = 64, num_workers: int | None = None, precision: str = "auto",
                 background: str = "keep", option: str = "matcher.weights") -> None:
        if background not in BACKGROUNDS:
            raise ConfigError(f"background must be one of {', '.join(BACKGROUNDS)}, got {background!r}")
        self.batch_size = _positive_int(batch_size, "batch_size")
        if num_workers is not None and (isinstance(num_workers, bool) or not isinstance(num_workers, int)
                                        or num_workers < 0):
            raise ConfigError(f"num_workers must be a non-negative integer or null, got {num_workers!r}")
        self.background = background
        self.allow_random_weights = bool(allow_random_weights)
        # Weights first: the one check that needs no torch device and fails fastest.
        if self.allow_random_weights:
            self.resolved: ResolvedWeights = random_weights(RANDOM_SEED)
            log.warning("%s: random weights (allow_random_weights=true): results are not a pretrained "
                        "model's and are recorded as weights: random", self.model_id)
        else:
            self.resolved = resolve(self.weights_spec(), local=weights, option=option)
        # Names first (no torch import on a machine without a GPU: a run whose crops are all in the
        # embedding cache never imports torch); the torch device and dtype when the model needs them.
        self._device_name = device
        self.device_type = device_type(device)
        self.dtype_name = dtype_name(self.device_type, precision)
        self._device: Any = None
        self.num_workers = num_workers
        self._model: Any = None
        self._transform: Callable[[Any], Any] | None = None
        self._fill: tuple[int, int, int] = (0, 0, 0)
        self.load_seconds = 0.0
        self.images_encoded = 0

    # --- what subclasses provide ------------------------------------------------------------

    @property
    def model_id(self) -> str:
        """The architecture as the config names it (for messages and the cache signature)."""
        return self.name

    def weights_spec(self) -> WeightsSpec:
        """Where the pretrained weights come from."""
        raise NotImplementedError

    def _build(self) -> tuple[Any, Callable[[Any], Any], Sequence[float]]:
        """The model (weights loaded, or random), its eval transform, and its normalisation mean."""
        raise NotImplementedError

    def _forward(self, model: Any, batch: Any) -> Any:
        """Features of a preprocessed batch, ``(n, d)`` (flattened)."""
        raise NotImplementedError

    def preprocess_signature(self) -> dict[str, Any]:
        """What else changes the embeddings (subclasses add their transform's settings)."""
        return {"background": self.background}

    # --- shared machinery -------------------------------------------------------------------

    @property
    def weights_identity(self) -> str:
        """What ``results.json`` records as ``weights`` (``random`` for random initialisation)."""
        return self.resolved.identity

    @property
    def device(self) -> Any:
        """The :class:`torch.device` the model runs on (imports torch)."""
        if self._device is None:
            self._device = resolve_device("cpu" if self.device_type == "cpu" else self._device_name)
        return self._device

    @property
    def dtype(self) -> Any:
        """The :class:`torch.dtype` the model runs in (imports torch)."""
        import torch

        return getattr(torch, self.dtype_name)

    @property
    def signature(self) -> dict[str, Any]:
        """Everything the image embeddings depend on: the embedding cache's namespace.

        ``dtype`` is the precision the model computes in (``float32``, ``bfloat16``, ``float16``):
        features of another precision are other features, in another namespace.
        """
        return {"extractor": self.name, "model": self.model_id, "weights": self.resolved.fingerprint,
                "preprocess": self.preprocess_signature(), "dtype": self.dtype_name,
                "torch": library_version_of("torch")}

    @property
    def model(self) -> Any:
        """The network, built on first use (in eval mode, on the device, in the precision)."""
        if self._model is None:
            import torch

            t = time.perf_counter()
            with quiet_library_logs():
                if self.resolved.source == "random":
                    # The same random model in every run (cached embeddings stay valid) without
                    # disturbing the caller's random streams.
                    with torch.random.fork_rng(devices=[]):
                        torch.manual_seed(RANDOM_SEED)
                        model, transform, mean = self._build()
                else:
                    model, transform, mean = self._build()
            model = model.eval().to(device=self.device, dtype=self.dtype)
            if self.device.type == "cpu" and self.dtype_name == "bfloat16" and native_bf16() is False:
                log.warning("%s: precision=bf16 on a CPU without native bfloat16 (no AVX512-BF16, AMX or Arm BF16): "
                            "torch emulates it, several times slower than fp32; use precision=fp32 (the CPU's "
                            "default) here", self.model_id)
            if self.device.type == "cuda":
                torch.backends.cudnn.benchmark = True  # fixed input sizes: let cuDNN pick its fastest kernels
            self._model, self._transform = model, transform
            self._fill = tuple(int(round(255 * m)) for m in mean)  # type: ignore[assignment]
            self.load_seconds += time.perf_counter() - t
        return self._model

    def _workers(self, n: int) -> int:
        """DataLoader worker processes for ``n`` crops (0: preprocessing in this process)."""
        if n <= self.batch_size:
            return 0  # one batch: starting workers costs more than it saves
        if self.num_workers is not None:
            return self.num_workers
        return 0 if self.device_type == "cpu" else min(8, max(1, (os.cpu_count() or 2) - 1))

    def _loader(self, crops: Sequence[Crop]) -> Any:
        from torch.utils.data import DataLoader

        assert self._transform is not None
        workers = self._workers(len(crops))
        return DataLoader(_CropDataset(crops, self._transform, self.background, self._fill),
                          batch_size=self.batch_size, shuffle=False, num_workers=workers,
                          pin_memory=self.device.type == "cuda", persistent_workers=False,
                          prefetch_factor=4 if workers else None)

    def batches(self, crops: Sequence[Crop]) -> Iterator[Any]:
        """The crops preprocessed, in full batches of ``batch_size`` (the last one may be smaller).

        In DataLoader worker processes, or in line a batch at a time (see the module docstring);
        the model is built first (its transform is needed).
        """
        self.model  # noqa: B018 - builds the model and its transform
        if self._workers(len(crops)):
            return iter(self._loader(crops))
        assert self._transform is not None
        data = _CropDataset(crops, self._transform, self.background, self._fill)
        return (data.batch(a, min(a + self.batch_size, len(data))) for a in range(0, len(data), self.batch_size))

    def encode_images(self, crops: Sequence[Crop], on_batch: Callable[[int], None] | None = None) -> np.ndarray:
        """L2-normalised image features, ``F(f, X)``.

        Args:
            crops: the crops to embed.
            on_batch: called with the number of crops after each batch is embedded (progress);
                the model's build happens before the first batch.

        Returns:
            ``(len(crops), d)`` float32, unit-norm rows.
        """
        import torch

        if not crops:
            return np.zeros((0, 0), dtype=np.float32)
        model = self.model
        chunks = []
        with torch.inference_mode():
            for batch in self.batches(crops):
                batch = batch.to(self.device, dtype=self.dtype, non_blocking=True)
                feats = self._forward(model, batch).flatten(1).float()
                chunks.append(torch.nn.functional.normalize(feats, dim=-1).cpu())
                if on_batch is not None:
                    on_batch(len(feats))
        self.images_encoded += len(crops)
        return torch.cat(chunks).numpy()

    def load_checked(self, net: Any, checkpoint: Path) -> Any:
        """Load ``checkpoint`` into ``net`` after checking every tensor's name and shape.

        Raises:
            DataError: unreadable, or not this network's (one line naming the file, the
                first tensor of another shape with both shapes, missing and unexpected names).
        """
        return load_into(net, load_state_dict(checkpoint), context=f"checkpoint {checkpoint} does not fit "
                         f"{self.model_id}", hint="check the model name matches the weights")

    def check_loaded(self, incompatible: Any, checkpoint: Path | None) -> None:
        """Fail unless a strict load matched every parameter (open_clip only warns otherwise)."""
        missing = list(getattr(incompatible, "missing_keys", []) or [])
        unexpected = list(getattr(incompatible, "unexpected_keys", []) or [])
        if missing or unexpected:
            raise DataError(f"checkpoint {checkpoint} does not fit {self.model_id}: "
                            f"{len(missing)} missing key(s) (e.g. {missing[:2]}), "
                            f"{len(unexpected)} unexpected (e.g. {unexpected[:2]})",
                            hint="check the model name matches the weights")
