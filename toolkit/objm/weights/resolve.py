"""Pretrained weights, as a user expects them: never silently random.

One *identity* string names any model's weights (see :mod:`objm.weights.store`).
:func:`resolve` finds the files in this order: an explicit local file or directory
(``matcher.weights=/path``) → the local caches (objm's own, then the Hugging Face and
torch hub caches other tools fill) → a download (:mod:`objm.weights.fetch`, announced on
stderr and preceded by a fast reachability probe, :mod:`objm.weights.network`), unless
offline (``OBJM_OFFLINE=1`` or ``HF_HUB_OFFLINE=1``: no network at all). Absent weights raise
:class:`WeightsMissingError`: one line, exit code 2, naming the weights, the pull
command and the local-path option.

Layering: ``store`` (specs, cache lookup, integrity) ← ``fetch`` (downloads) ←
``resolve`` (this module), so no cycle. The store's names are re-exported here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

from objm.errors import DataError
from objm.weights.fetch import download as _download
from objm.weights.fetch import offline_variable
from objm.weights.fetch import pull as _pull
from objm.weights.store import (CHECKPOINT_SUFFIXES, MIRROR_ENV, OFFLINE_ENV, ResolvedWeights, WeightsFile,
                                WeightsMissingError, WeightsSpec, check_integrity, file_fingerprint,
                                fingerprint_cached, is_offline, locate, locate_file, random_weights, weights_dir)

__all__ = [
    "OFFLINE_ENV",
    "MIRROR_ENV",
    "CHECKPOINT_SUFFIXES",
    "WeightsFile",
    "WeightsSpec",
    "ResolvedWeights",
    "WeightsMissingError",
    "is_offline",
    "weights_dir",
    "locate",
    "resolve",
    "pull",
    "check_integrity",
    "file_fingerprint",
    "fingerprint_cached",
    "locate_file",
    "random_weights",
    "describe_paths",
]


def _checkpoints_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in CHECKPOINT_SUFFIXES)


def _resolve_local(spec: WeightsSpec, local: Path, option: str) -> ResolvedWeights:
    local = Path(local).expanduser()
    if not local.exists():
        raise WeightsMissingError(spec.identity, f"{option}={local} does not exist", option=option)
    paths: dict[str, Path] = {}
    if local.is_file():
        if local.suffix not in CHECKPOINT_SUFFIXES:
            raise DataError(f"{option}={local}: not a checkpoint objm can load safely "
                            f"(expected one of {', '.join(CHECKPOINT_SUFFIXES)})")
        paths["checkpoint"] = local
    else:
        for wf in spec.files:
            names = (*wf.hf_filenames, wf.filename) if wf.role == "checkpoint" else (wf.filename,)
            found = next((local / n for n in names if (local / n).is_file()), None)
            if found is None and wf.role == "checkpoint":
                candidates = _checkpoints_in(local)
                if len(candidates) == 1:
                    found = candidates[0]
                elif len(candidates) > 1:
                    raise DataError(f"{option}={local} holds several checkpoints "
                                    f"({', '.join(p.name for p in candidates)}); name one file")
            if found is None and wf.required:
                raise WeightsMissingError(spec.identity, f"{option}={local} holds no {wf.role} file "
                                          f"(looked for {', '.join(names)})", option=option)
            if found is not None:
                paths[wf.role] = found
        if "checkpoint" not in paths:  # a spec without a checkpoint role: take the folder's only one
            candidates = _checkpoints_in(local)
            if len(candidates) != 1:
                raise WeightsMissingError(spec.identity, f"{option}={local} holds no single checkpoint file",
                                          option=option)
            paths["checkpoint"] = candidates[0]
    digest = file_fingerprint(paths["checkpoint"])
    identity = f"{spec.family}:{spec.arch}/file:{paths['checkpoint'].name}#{digest[:12]}"
    return ResolvedWeights(identity=identity, fingerprint=f"{identity}:{digest}", paths=paths, source="local")


# --- the public entry points -----------------------------------------------------------------


def resolve(spec: WeightsSpec, *, local: str | os.PathLike | None = None, download: bool | None = None,
            progress: bool = True, option: str = "matcher.weights") -> ResolvedWeights:
    """Find ``spec``'s weights: explicit path → local caches → download (unless offline).

    Args:
        spec: the weights wanted.
        local: an explicit file or directory (``matcher.weights=…``); it wins and is never
            replaced by a cached or downloaded copy.
        download: allow a download; None = unless :func:`is_offline`.
        progress: draw a progress bar while downloading.
        option: the config key of ``local``, named in error messages.

    Returns:
        The resolved weights.

    Raises:
        WeightsMissingError: not given, not cached, and not downloadable now (offline or
            the download failed); one line with the pull command and the local-path option.
        DataError: a local path that is not a loadable checkpoint, or a download that fails
            its integrity check.
    """
    if local not in (None, ""):
        return _resolve_local(spec, Path(str(local)), option)
    paths = locate(spec)
    if paths is not None:
        return ResolvedWeights(spec.identity, fingerprint_cached(spec, paths), paths, "cache")
    if download is None:
        download = not is_offline()
    if not download:
        if is_offline():
            raise WeightsMissingError(spec.identity, f"not in the local cache, and {offline_variable()} is set: "
                                      "no network was attempted", option=option, cause="offline")
        raise WeightsMissingError(spec.identity, "not in the local cache, and downloads are off for this lookup",
                                  option=option)
    paths = {wf.role: _download(spec, wf, progress=progress, option=option) for wf in spec.files if wf.required}
    return ResolvedWeights(spec.identity, fingerprint_cached(spec, paths), paths, "download")


def pull(spec: WeightsSpec, *, progress: bool = True) -> ResolvedWeights:
    """Download ``spec`` into objm's cache (``objm models pull``), checking integrity.

    See :func:`objm.weights.fetch.pull`.
    """
    return _pull(spec, progress=progress)


def describe_paths(paths: Iterable[Path]) -> str:
    """The folder that holds the files (for tables)."""
    folders = sorted({str(p.parent) for p in paths})
    return folders[0] if len(folders) == 1 else ", ".join(folders)
