"""Reading model checkpoints without running pickled code: the one loader every
model-backed plugin uses (extractors, the UOIS segmenter, GG-CNN grasps).

:func:`load_into` puts a state dict into a module only after comparing it with the
module's own, key by key and shape by shape, so a wrong file is a one-line error that
names the file, the tensor and both shapes (never torch's many-line size-mismatch dump).

torch is imported inside the functions, never at module import.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from objm.errors import DataError

__all__ = ["UnreadableCheckpointError", "CheckpointMismatchError", "load_state_dict", "state_dict_mismatch",
           "load_into"]


class UnreadableCheckpointError(DataError):
    """A file that cannot be read as a tensors-only checkpoint.

    Attributes:
        reason: why, in a few words (``UnpicklingError: …``, ``it holds no tensors``), for
            callers that name the file by their own config key.
    """

    def __init__(self, message: str, *, reason: str, hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.reason = reason


def load_state_dict(path: str | os.PathLike) -> dict[str, Any]:
    """Tensors of a checkpoint, loaded without running pickled code.

    safetensors files are read with :mod:`safetensors`; anything else with
    ``torch.load(weights_only=True)``, which refuses pickled objects other than tensors
    and plain containers. A ``state_dict`` / ``model`` wrapper and DataParallel's
    ``module.`` prefixes are removed.

    Args:
        path: the checkpoint.

    Returns:
        name → tensor.

    Raises:
        UnreadableCheckpointError: the file cannot be read as a tensors-only checkpoint.
    """
    import torch

    path = Path(path)
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            data: Any = load_file(str(path), device="cpu")
        else:
            data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt file, or a pickle with code in it
        reason = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        raise UnreadableCheckpointError(f"cannot load checkpoint {path} safely: {reason}", reason=reason,
                                        hint="objm loads safetensors or tensors-only torch files; "
                                             "re-download it") from None
    for wrapper in ("state_dict", "model", "model_state_dict"):
        if isinstance(data, dict) and isinstance(data.get(wrapper), dict):
            data = data[wrapper]
            break
    if not isinstance(data, dict) or not data:
        raise UnreadableCheckpointError(f"checkpoint {path} holds no tensors", reason="it holds no tensors")
    if all(str(k).startswith("module.") for k in data):
        data = {k[len("module."):]: v for k, v in data.items()}
    return data


class CheckpointMismatchError(DataError):
    """A readable checkpoint whose tensors do not fit the network (names or shapes).

    Attributes:
        reason: the first differences, in one line (for callers that word their own message).
    """

    def __init__(self, message: str, *, reason: str, hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.reason = reason


def _shape(value: Any) -> tuple[int, ...] | None:
    shape = getattr(value, "shape", None)
    return None if shape is None else tuple(int(d) for d in shape)


def _names(keys: list[str], limit: int = 3) -> str:
    more = f" (+{len(keys) - limit} more)" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


def state_dict_mismatch(expected: dict[str, Any], found: dict[str, Any]) -> str | None:
    """How ``found`` (a checkpoint's tensors) differs from ``expected`` (a module's state dict).

    Args:
        expected: name → tensor the network holds (``module.state_dict()``).
        found: name → tensor the file holds.

    Returns:
        None if both have the same names and every tensor the same shape; else one line
        naming the first tensor of another shape (``tensor conv1.weight: expected shape
        (32, 1, 9, 9), found (16, 1, 9, 9)``), then missing and unexpected names.
    """
    parts = []
    wrong = [k for k in expected if k in found and _shape(found[k]) != _shape(expected[k])]
    if wrong:
        k = wrong[0]
        got = _shape(found[k])
        parts.append(f"tensor {k}: expected shape {_shape(expected[k])}, found "
                     f"{got if got is not None else type(found[k]).__name__}"
                     + (f" (+{len(wrong) - 1} more of other shapes)" if len(wrong) > 1 else ""))
    missing = [k for k in expected if k not in found]
    if missing:
        parts.append(f"missing {len(missing)} tensor(s): {_names(missing)}")
    unexpected = [str(k) for k in found if k not in expected]
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected: {_names(unexpected)}")
    return "; ".join(parts) or None


def load_into(module: Any, state: dict[str, Any] | str | os.PathLike, *, context: str,
              hint: str | None = None) -> Any:
    """Load a checkpoint into ``module`` after checking every name and shape (strictly).

    Args:
        module: the network (``torch.nn.Module``), built with the expected layout.
        state: name → tensor, or the path of a checkpoint (read with :func:`load_state_dict`).
        context: the start of the error message, naming the file and the network, e.g.
            ``"matcher.weights: /w/alexnet.safetensors does not fit alexnet"``.
        hint: how to fix it (appended to the message).

    Returns:
        ``module``, with the weights loaded.

    Raises:
        CheckpointMismatchError: a tensor has another shape, or names are missing or
            unexpected (one line: ``context: tensor NAME: expected shape …, found …``).
        UnreadableCheckpointError: ``state`` is a path that cannot be read.
    """
    if not isinstance(state, dict):
        state = load_state_dict(state)
    reason = state_dict_mismatch(module.state_dict(), state)
    if reason is not None:
        raise CheckpointMismatchError(f"{context}: {reason}", reason=reason, hint=hint)
    module.load_state_dict(state, strict=True)
    return module
