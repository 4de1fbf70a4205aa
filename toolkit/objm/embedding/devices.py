"""Where models run: ``device=auto|cpu|cuda|cuda:N|mps`` and the precision that goes with it.

torch is imported inside the functions, never at module import: ``objm --help`` and
the weight-free plugins must not pay for it. :func:`device_type` and :func:`dtype_name` answer
with names, and import torch only where the answer depends on it (a machine that may hold a GPU,
or a GPU asked for by name): a model-backed plugin whose work is all in the embedding cache then
never imports torch (about 2 s and 500 MB).
"""

from __future__ import annotations

import glob
import sys
from typing import Any

from objm.errors import ConfigError

__all__ = ["PRECISIONS", "DTYPE_NAMES", "resolve_device", "resolve_dtype", "describe_device", "device_type",
           "dtype_name", "accelerator_possible", "native_bf16", "BF16_FLAGS"]

#: Accepted values of a model-backed plugin's ``precision``.
PRECISIONS = ("auto", "fp32", "fp16", "bf16")
#: The torch dtype (its name in ``torch``) of each explicit precision.
DTYPE_NAMES = {"fp32": "float32", "fp16": "float16", "bf16": "bfloat16"}
#: Device nodes of GPU drivers torch can use: NVIDIA, AMD ROCm (also ``torch.cuda``), WSL's GPU bridge.
_GPU_NODES = ("/dev/nvidia[0-9]*", "/dev/kfd", "/dev/dxg")


def _check_name(name: str) -> str:
    name = str(name or "auto").strip().lower()
    base, _, index = name.partition(":")
    if base not in ("auto", "cpu", "cuda", "mps") or (index and (base != "cuda" or not index.isdigit())):
        raise ConfigError(f"device must be auto, cpu, cuda, cuda:N or mps, got {name!r}", hint="e.g. device=cpu")
    return name


def accelerator_possible() -> bool:
    """Whether torch could find a GPU here (False only when that is certain, without importing torch).

    On Linux a CUDA or ROCm device needs its driver's device node (``/dev/nvidia0``, ``/dev/kfd``,
    ``/dev/dxg`` under WSL), and MPS exists only on macOS; elsewhere the answer is "possibly".
    """
    if not sys.platform.startswith("linux"):
        return True
    return any(glob.glob(pattern) for pattern in _GPU_NODES)


#: CPU flags (Linux ``/proc/cpuinfo``) of native bfloat16 arithmetic: x86's AVX512-BF16 and AMX, Arm's BF16.
BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "bf16"})


def native_bf16(cpuinfo: str | None = None) -> bool | None:
    """Whether this CPU computes in bfloat16 natively (None: cannot tell).

    Without it (an x86 CPU with AVX2 only, say), torch emulates bfloat16 and a model runs
    several times *slower* than in float32 — 0.12–0.15× measured on an AMD EPYC with AVX2
    (``benchmarks/precision_agreement.py``) — where AMX makes it about 4× faster.

    Args:
        cpuinfo: the text of ``/proc/cpuinfo`` (read when None; tests pass their own).

    Returns:
        True or False from the CPU's flags on Linux; None elsewhere, or when they cannot be read.
    """
    if cpuinfo is None:
        if not sys.platform.startswith("linux"):
            return None
        try:
            with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
                cpuinfo = fh.read()
        except OSError:
            return None
    flags: set[str] = set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip().lower() in ("flags", "features"):  # x86, Arm
            flags.update(value.split())
    if not flags:
        return None
    return bool(flags & BF16_FLAGS)


def device_type(name: str = "auto") -> str:
    """The type (``cpu``, ``cuda``, ``mps``) of the device a config names, as :func:`resolve_device` decides it.

    ``cpu``, and ``auto`` on a machine that can hold no GPU (:func:`accelerator_possible`), are
    answered without importing torch; anything else asks :func:`resolve_device` (and fails as it does).

    Raises:
        ConfigError: an invalid name, or a device that is not available here.
    """
    name = _check_name(name)
    if name == "cpu" or (name == "auto" and not accelerator_possible()):
        return "cpu"
    return resolve_device(name).type


def dtype_name(device: str, precision: str = "auto") -> str:
    """The name of the floating-point type (``float32``, ``float16``, ``bfloat16``) a model runs in.

    :func:`resolve_dtype` without torch: the same rules, on a device type (:func:`device_type`).

    Raises:
        ConfigError: ``precision`` is not one of :data:`PRECISIONS`, or fp16 on the CPU.
    """
    precision = str(precision or "auto").lower()
    if precision not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}",
                          hint="e.g. precision=auto")
    if precision == "auto":
        return "float16" if device == "cuda" else "float32"
    if precision == "fp16" and device == "cpu":
        raise ConfigError("precision=fp16 is not supported on the CPU", hint="use precision=auto, fp32 or bf16")
    return DTYPE_NAMES[precision]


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

    return getattr(torch, dtype_name(device.type, precision))


def describe_device(device: Any) -> str:
    """A short human description: ``cuda:0 (NVIDIA H100)``, ``cpu``."""
    import torch

    if device.type == "cuda":
        index = device.index if device.index is not None else torch.cuda.current_device()
        return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
    return str(device)
