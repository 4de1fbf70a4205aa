"""The model libraries' answers about their weights, remembered on disk.

Working out a :class:`~objm.weights.store.WeightsSpec` means asking open_clip, torchvision
or timm for their registry of pretrained weights — and importing one of them costs
seconds (each imports torch). The answer depends only on the question (a model and a
tag) and the library's version, so :func:`remembered` keeps it in the weights store,
``<cache>/weights/specs.json``, keyed by both; ``objm models list`` then lists every
model-backed plugin, and whether its weights are cached, without importing any model
library. The installed version is read from the package metadata (no import), so
upgrading a library asks it again.

Each entry carries a sha256 of its value, checked before use: an entry that fails (an
edited or damaged file) is asked again and replaced, never served. Errors (an unknown
model or tag) are never remembered.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
from dataclasses import asdict
from importlib import metadata
from typing import Any, Callable, TypeVar

from objm.weights.store import WeightsFile, WeightsSpec, weights_dir

__all__ = ["MEMO_FILE", "remembered", "library_version", "is_remembered"]

log = logging.getLogger("objm.weights")

#: The memo's file name inside the weights store.
MEMO_FILE = "specs.json"
_FORMAT = 1

T = TypeVar("T", WeightsSpec, str)

_lock = threading.Lock()


def library_version(distribution: str) -> str | None:
    """The installed version of a distribution (``open_clip_torch``), from its metadata; None if absent."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def _check(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def _encode(value: WeightsSpec | str) -> Any:
    if isinstance(value, str):
        return {"str": value}
    data = asdict(value)
    return {"spec": data}


def _decode(data: Any) -> WeightsSpec | str:
    if "str" in data:
        if not isinstance(data["str"], str):
            raise ValueError("not a string")
        return data["str"]
    spec = dict(data["spec"])
    files = tuple(WeightsFile(**{**f, "hf_filenames": tuple(f.get("hf_filenames") or ())}) for f in spec.pop("files"))
    return WeightsSpec(**spec, files=files)


def _load() -> dict[str, Any]:
    try:
        data = json.loads((weights_dir() / MEMO_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("format") != _FORMAT or not isinstance(data.get("entries"), dict):
        return {}
    return data["entries"]


def _key(question: tuple[str, ...], distribution: str, version: str) -> str:
    return "|".join((*question, f"{distribution}=={version}"))


def _lookup(key: str) -> WeightsSpec | str | None:
    entry = _load().get(key)
    if entry is None:
        return None
    try:
        if not isinstance(entry, dict) or entry.get("check") != _check(entry.get("value")):
            raise ValueError("checksum mismatch")
        return _decode(entry["value"])
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("weights lookup %s in %s failed its check (%s): asking the library again",
                    key, weights_dir() / MEMO_FILE, exc)
        return None


def _store(key: str, value: WeightsSpec | str) -> None:
    from objm.io.atomic import atomic_write_json

    with _lock:
        entries = _load()
        encoded = _encode(value)
        entries[key] = {"value": encoded, "check": _check(encoded)}
        try:
            atomic_write_json(weights_dir() / MEMO_FILE, {"format": _FORMAT, "entries": entries})
        except OSError:  # a read-only cache only costs asking the library next time
            pass


def is_remembered(question: tuple[str, ...], distribution: str) -> bool:
    """Whether :func:`remembered` would answer ``question`` without importing the library."""
    version = library_version(distribution)
    return version is not None and _lookup(_key(question, distribution, version)) is not None


def remembered(question: tuple[str, ...], distribution: str, ask: Callable[[], T]) -> T:
    """The library's answer to ``question``: from the memo, else ``ask()`` (then remembered).

    Args:
        question: what is asked, e.g. ``("open_clip", "ViT-B-32", "openai")``.
        distribution: the library's distribution name, whose version keys the answer.
        ask: computes the answer (imports the library); its errors propagate, unremembered.

    Returns:
        A :class:`WeightsSpec` or a string, as ``ask`` returns.
    """
    version = library_version(distribution)
    if version is None:  # not installed: let `ask` fail as it does
        return ask()
    key = _key(question, distribution, version)
    found = _lookup(key)
    if found is not None:
        return found  # type: ignore[return-value]
    value = ask()
    _store(key, value)
    return value
