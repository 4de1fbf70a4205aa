"""Weights specs and objm's weights store: what a model's files are, where cached ones lie.

The spec/store half of :mod:`objm.weights.resolve` (which adds the local-path and
download steps through :mod:`objm.weights.fetch`); both modules export these names.

One *identity* string names any model's weights (the string ``results.json`` records,
``objm models list`` shows and ``objm models pull`` takes):

- ``open_clip:ViT-B-32/openai`` (an open_clip architecture and pretrained tag),
  ``open_clip:hf-hub:laion/CLIP-ViT-B-32-laion2B-s34B-b79K``;
- ``torchvision:alexnet/IMAGENET1K_V1``, ``torchvision:resnet50/IMAGENET1K_V1``;
- ``timm:vit_small_patch14_dinov2.lvd142m``, ``timm:hf-hub:timm/resnet50.a1_in1k``;
- ``random`` when a run asked for random initialisation.

:func:`resolve` finds the files in this order: an explicit local file or directory
(``matcher.weights=/path``) → the local caches (objm's own, then the Hugging Face and
torch hub caches other tools fill) → a download, unless offline (``OBJM_OFFLINE=1`` or
``HF_HUB_OFFLINE=1``). Absent weights raise :class:`WeightsMissingError`: one line,
exit code 2, naming the weights, the pull command and the local-path option.

Downloads are checked: files from Hugging Face against the sha256 their blob is named
by (git-blob sha1 for small non-LFS files), torchvision/open_clip URLs against the hash
(prefix) their file name embeds. This module does not import torch; loading a
checkpoint (``torch.load(weights_only=True)`` or safetensors) is the extractors' job.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from objm.errors import ObjmError
from objm.paths import cache_dir, cache_root

__all__ = [
    "OFFLINE_ENV",
    "MIRROR_ENV",
    "WeightsFile",
    "WeightsSpec",
    "ResolvedWeights",
    "WeightsMissingError",
    "is_offline",
    "weights_dir",
    "locate",
    "check_integrity",
    "file_fingerprint",
    "fingerprint_cached",
    "locate_file",
    "random_weights",
]

#: Environment variables that forbid downloads (any of 1/true/yes/on).
OFFLINE_ENV = ("OBJM_OFFLINE", "HF_HUB_OFFLINE")
#: Base URL that replaces the host of URL-hosted weights (a lab mirror, or a test server):
#: ``$OBJM_WEIGHTS_MIRROR/<file name>``.
MIRROR_ENV = "OBJM_WEIGHTS_MIRROR"
#: Checkpoint file suffixes objm loads (safetensors, or tensors-only torch pickles).
CHECKPOINT_SUFFIXES = (".safetensors", ".pth", ".pt", ".bin")


class WeightsMissingError(ObjmError):
    """A model's pretrained weights are neither given, cached, nor downloadable now.

    Args:
        identity: the weights (``open_clip:ViT-B-32/openai``).
        reason: why, in a few words (shown in brackets; ``objm models pull`` shows only this).
        option: the config key of a local copy, named in the hint.
        cause: ``offline`` (``OBJM_OFFLINE``/``HF_HUB_OFFLINE`` set: no network was attempted),
            ``unreachable`` (the host did not answer), or None (anything else).
        hint: replaces the default hint (a local copy, or the pull command — run where
            there is internet, its weights cache copied here).
    """

    exit_code = 2

    def __init__(self, identity: str, reason: str, *, option: str = "matcher.weights", cause: str | None = None,
                 hint: str | None = None) -> None:
        super().__init__(
            f"pretrained weights {identity} are not available ({reason})",
            hint=hint or (f"use a local copy with {option}=/path/to/file, or download them with "
                          f"`objm models pull {identity}` (without internet here: run it on a machine with "
                          f"internet and copy its weights cache folder to {cache_root() / 'weights'})"),
        )
        self.identity = identity
        self.reason = reason
        self.cause = cause


@dataclass(frozen=True)
class WeightsFile:
    """One file that a model's weights consist of.

    Attributes:
        role: ``checkpoint`` (the tensors) or ``config`` (an architecture description).
        filename: the file's name, as cached and as looked for in a local directory.
        hf_repo: Hugging Face repository that hosts it, or None.
        hf_filenames: names to try in ``hf_repo``, preferred first (safetensors before pickles).
        url: plain URL that hosts it (used when ``hf_repo`` is None).
        sha256: its full sha256, where published.
        sha256_prefix: the leading hex digits of its sha256 that the file name embeds
            (torchvision's ``alexnet-owt-7be5be79.pth``).
        required: a local directory must hold it (a config may be optional there).
    """

    role: str
    filename: str
    hf_repo: str | None = None
    hf_filenames: tuple[str, ...] = ()
    url: str | None = None
    sha256: str | None = None
    sha256_prefix: str | None = None
    required: bool = True


@dataclass(frozen=True)
class WeightsSpec:
    """Where a model's pretrained weights come from.

    Attributes:
        identity: the one string that names them (see the module docstring).
        family: ``open_clip``, ``torchvision`` or ``timm``.
        arch: the architecture name within the family (used to name local files' identity).
        files: the files to fetch.
        approx_size_mb: published size where known (shown before a download).
    """

    identity: str
    family: str
    arch: str
    files: tuple[WeightsFile, ...]
    approx_size_mb: float | None = None


@dataclass(frozen=True)
class ResolvedWeights:
    """Weights found on disk.

    Attributes:
        identity: what ``results.json`` records (``random`` for random initialisation).
        fingerprint: identity plus what pins the exact bytes (a hash, an HF commit); the
            embedding cache keys on it, so new weights never meet stale embeddings.
        paths: role → local file.
        source: ``local`` (an explicit path), ``cache``, ``download`` or ``random``.
    """

    identity: str
    fingerprint: str
    paths: dict[str, Path] = field(default_factory=dict)
    source: str = "cache"

    @property
    def checkpoint(self) -> Path | None:
        """The checkpoint file (None for random weights)."""
        return self.paths.get("checkpoint")

    @property
    def size(self) -> int:
        """Total bytes of the files."""
        return sum(p.stat().st_size for p in self.paths.values() if p.is_file())


def random_weights(seed: int = 0) -> ResolvedWeights:
    """The stand-in for weights when a run explicitly allows random initialisation.

    Args:
        seed: the torch seed the model is initialised with (recorded in the fingerprint,
            so cached embeddings of random models stay valid across runs).
    """
    return ResolvedWeights(identity="random", fingerprint=f"random:seed={seed}", source="random")


def is_offline() -> bool:
    """Whether downloads are forbidden (``OBJM_OFFLINE`` or ``HF_HUB_OFFLINE`` set truthy)."""
    return any(os.environ.get(v, "").strip().lower() in ("1", "true", "yes", "on") for v in OFFLINE_ENV)


def weights_dir(*parts: str) -> Path:
    """objm's weights cache (``<cache>/weights``, see :func:`objm.paths.cache_dir`)."""
    return cache_dir("weights", *parts)


def _hf_cache_dirs() -> list[Path]:
    """Hugging Face caches to look in: objm's own, then the user's (read at call time)."""
    user = os.environ.get("HF_HUB_CACHE") or os.path.join(
        os.environ.get("HF_HOME") or os.path.join(os.environ.get("XDG_CACHE_HOME") or "~/.cache", "huggingface"),
        "hub")
    return [weights_dir("huggingface"), Path(user).expanduser()]


def _url_cache_dirs() -> list[Path]:
    """Folders that may hold URL-downloaded checkpoints: objm's, then torch hub's."""
    torch_home = os.environ.get("TORCH_HOME") or os.path.join(os.environ.get("XDG_CACHE_HOME") or "~/.cache", "torch")
    return [weights_dir("url"), Path(torch_home).expanduser() / "hub" / "checkpoints"]


# --- integrity -------------------------------------------------------------------------------


def _digest(path: Path, algorithm: str = "sha256", prefix: bytes = b"") -> str:
    h = hashlib.new(algorithm)
    h.update(prefix)
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_integrity(path: Path, wf: WeightsFile) -> str | None:
    """What is wrong with a weights file (None: it verifies, or nothing to verify against).

    Args:
        path: the local file (a Hugging Face cache path may be a link to its blob).
        wf: what it should be.

    Returns:
        A short description of the mismatch, or None.
    """
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return "missing or empty"
    if wf.sha256 or wf.sha256_prefix:
        got = _digest(path)
        want = (wf.sha256 or wf.sha256_prefix or "").lower()
        return None if got.startswith(want) else f"sha256 {got[:16]}…, expected {want[:16]}…"
    # Hugging Face cache: snapshots/<commit>/<file> links to blobs/<etag>; an LFS file's etag
    # is its sha256, a small git file's is its git-blob sha1. Either verifies the bytes.
    blob = Path(os.path.realpath(path))
    if blob.parent.name == "blobs":
        if len(blob.name) == 64:
            got = _digest(path)
        elif len(blob.name) == 40:
            got = _digest(path, "sha1", f"blob {path.stat().st_size}\0".encode())
        else:
            return None
        return None if got == blob.name else f"content hash {got[:16]}… differs from its blob name {blob.name[:16]}…"
    return None


_FINGERPRINTS = "fingerprints.json"


def file_fingerprint(path: str | os.PathLike) -> str:
    """sha256 of a local file, remembered by (path, size, mtime) so big files hash once.

    Args:
        path: the file.

    Returns:
        The lowercase hex digest.
    """
    from objm.io.atomic import atomic_write_json

    path = Path(path).resolve()
    st = path.stat()
    memo_path = weights_dir() / _FINGERPRINTS
    try:
        memo = json.loads(memo_path.read_text())
    except (OSError, ValueError):
        memo = {}
    entry = memo.get(str(path))
    if isinstance(entry, dict) and entry.get("size") == st.st_size and entry.get("mtime_ns") == st.st_mtime_ns:
        return str(entry["sha256"])
    digest = _digest(path)
    memo[str(path)] = {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": digest}
    try:
        atomic_write_json(memo_path, memo)
    except OSError:  # a read-only cache only costs a rehash next time
        pass
    return digest


# --- lookup ----------------------------------------------------------------------------------


def _hf_cached(folder: Path, repo: str, filename: str, revision: str = "main") -> Path | None:
    """``filename`` of model ``repo`` in a Hugging Face cache folder, or None (no network, no import).

    The hub cache's documented layout, read as ``huggingface_hub.try_to_load_from_cache``
    reads it: ``models--<org>--<name>/refs/<revision>`` holds the commit, and
    ``snapshots/<commit>/<filename>`` is the file (a link into ``blobs/``). Reading it by
    hand spares ``objm models list`` importing huggingface_hub and its HTTP stack.
    """
    base = folder / f"models--{repo.replace('/', '--')}"
    if not base.is_dir() or not filename or ".." in Path(filename).parts or os.path.isabs(filename):
        return None
    ref = base / "refs" / revision
    try:
        commit = ref.read_text(encoding="utf-8").strip() if ref.is_file() else revision
    except (OSError, UnicodeDecodeError):
        return None
    if not commit or "/" in commit or commit in (".", ".."):
        return None
    candidate = base / "snapshots" / commit / filename
    return candidate if candidate.is_file() else None


def _hf_lookup(wf: WeightsFile) -> Path | None:
    assert wf.hf_repo
    for folder in _hf_cache_dirs():
        for name in wf.hf_filenames or (wf.filename,):
            try:
                found = _hf_cached(folder, wf.hf_repo, name)
            except OSError:  # an unreadable foreign cache is not our error: look elsewhere
                found = None
            if found is not None:
                return found
    return None


def locate_file(wf: WeightsFile) -> Path | None:
    if wf.hf_repo:
        return _hf_lookup(wf)
    for folder in _url_cache_dirs():
        candidate = folder / wf.filename
        if candidate.is_file() and candidate.stat().st_size > 0:
            return candidate
    return None


def locate(spec: WeightsSpec) -> dict[str, Path] | None:
    """The cached files of ``spec`` (no network), or None if any required file is absent.

    Args:
        spec: what to look for.

    Returns:
        role → path, or None.
    """
    paths: dict[str, Path] = {}
    for wf in spec.files:
        found = locate_file(wf) if (wf.hf_repo or wf.url) else None
        if found is None:
            if wf.required:
                return None
            continue  # optional files (a local folder's own config) are not cached or downloaded
        paths[wf.role] = found
    return paths


def fingerprint_cached(spec: WeightsSpec, paths: dict[str, Path]) -> str:
    """identity + what pins the bytes: published hash, HF commit, or size (all cheap)."""
    marks = []
    for wf in spec.files:
        path = paths.get(wf.role)
        if path is None:
            continue
        if wf.sha256 or wf.sha256_prefix:
            marks.append((wf.sha256 or wf.sha256_prefix or "")[:16])
        elif path.parent.parent.name == "snapshots":
            marks.append(path.parent.name[:16])  # the HF commit
        else:
            marks.append(str(path.stat().st_size))
    return f"{spec.identity}#{'+'.join(marks)}"


# --- explicit local paths ----------------------------------------------------------------------
