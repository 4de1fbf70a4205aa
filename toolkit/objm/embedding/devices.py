"""Where models run: ``device=auto|cpu|cuda|cuda:N|mps`` and the precision that goes with it.

torch is imported inside the functions, never at module import: ``objm --help`` and
the weight-free plugins must not pay for it.
"""

from __future__ import annotations

from typing import Any

from objm.errors import ConfigError

__all__ = ["PRECISIONS", "resolve_device", "resolve_dtype", "describe_device"]

#: Accepted values of a model-backed plugin's ``precision``.
PRECISIONS = ("auto", "fp32", "fp16", "bf16")


def _check_name(name: str) -> str:
    name = str(name or "auto").strip().lower()
    base, _, index = name.partition(":")
    if base not in ("auto", "cpu", "cuda", "mps") or (index and (base != "cuda" or not index.isdigit())):
        raise ConfigError(f"device must be auto, cpu, cuda, cuda:N or mps, got {name!r}", hint="e.g. device=cpu")
    return name


def resolve_device(name: str = "auto") -> Any:
    """The torch device a config names.

    ``auto`` picks CUDA if a GPU is visible, else Apple's MPS, else the CPU. An explicit
    device that is not available is an error rather than a silent fallback: a run asked
    to use a GPU must not quietly take hours on the CPU.

    Args:
        name: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.

    Returns:
        A :class:`torch.device`.

    Raises:
        ConfigError: if the name is invalid or the device is not available here.
    """
    import torch

    name = _check_name(name)
    mps = getattr(torch.backends, "mps", None)
    has_mps = bool(mps is not None and mps.is_available())
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        return torch.device("mps" if has_mps else "cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device={name} but no CUDA GPU is available", hint="use device=auto or device=cpu")
        index = int(name.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise ConfigError(f"device={name} but only {torch.cuda.device_count()} CUDA device(s) are visible",
                              hint="use device=cuda:0 or device=auto")
    if name == "mps" and not has_mps:
        raise ConfigError("device=mps but Apple's MPS backend is not available", hint="use device=auto or device=cpu")
    return torch.device(name)


def resolve_dtype(device: Any, precision: str = "auto") -> Any:
    """The floating-point type a model runs in.

    ``auto`` is float16 on CUDA (twice the throughput of float32 on every recent GPU, and
    CLIP was trained in mixed precision) and float32 elsewhere: CPUs have no fast float16
    matmul, and MPS float16 kernels are incomplete for some layers.

    Args:
        device: a :class:`torch.device` (from :func:`resolve_device`).
        precision: ``auto``, ``fp32``, ``fp16`` or ``bf16``.

    Returns:
        A :class:`torch.dtype`.

    Raises:
        ConfigError: if ``precision`` is not one of :data:`PRECISIONS`, or half precision
            is asked for on the CPU.
    """
    import torch

    precision = str(precision or "auto").lower()
    if precision not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}",
                          hint="e.g. precision=auto")
    if precision == "auto":
        return torch.float16 if device.type == "cuda" else torch.float32
    if precision == "fp16" and device.type == "cpu":
        raise ConfigError("precision=fp16 is not supported on the CPU", hint="use precision=auto or precision=fp32")
    return {"fp32": torch.float32, "fp16": torch.float16, "bf16": torch.bfloat16}[precision]


def describe_device(device: Any) -> str:
    """A short human description: ``cuda:0 (NVIDIA H100)``, ``cpu``."""
    import torch

    if device.type == "cuda":
        index = device.index if device.index is not None else torch.cuda.current_device()
        return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
    return str(device)
