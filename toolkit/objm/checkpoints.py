"""Reading model checkpoints without running pickled code: the one loader every
model-backed plugin uses (extractors, the UOIS segmenter, GG-CNN grasps).

torch is imported inside :func:`load_state_dict`, never at module import.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from objm.errors import DataError

__all__ = ["UnreadableCheckpointError", "load_state_dict"]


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
