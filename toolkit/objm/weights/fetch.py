"""Fetching weights files: Hugging Face downloads, URL downloads, ``objm models pull``.

Every download is checked before it is used (see :func:`objm.weights.store.check_integrity`);
errors a user can fix (no network, offline, a 404) become one-line
:class:`~objm.weights.store.WeightsMissingError` s.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from objm.errors import DataError
from objm.weights.store import (MIRROR_ENV, ResolvedWeights, WeightsFile, WeightsMissingError, WeightsSpec,
                                check_integrity, fingerprint_cached, is_offline, locate_file, weights_dir)

__all__ = ["download", "pull"]


def _download_hf(wf: WeightsFile, identity: str, *, progress: bool, force: bool) -> Path:
    hf_log = logging.getLogger("huggingface_hub")
    level = hf_log.level
    # Its retry warnings would print many lines; a failure becomes our one-line error instead.
    hf_log.setLevel(logging.ERROR)
    try:
        return _hf_try(wf, identity, progress=progress, force=force)
    finally:
        hf_log.setLevel(level)


def _hf_try(wf: WeightsFile, identity: str, *, progress: bool, force: bool) -> Path:
    from huggingface_hub import hf_hub_download

    last: Exception | None = None
    for name in wf.hf_filenames or (wf.filename,):
        try:
            found = hf_hub_download(
                wf.hf_repo, name, cache_dir=str(weights_dir("huggingface")), force_download=force,
                # Read at call time: huggingface_hub reads its endpoint once, at import.
                endpoint=os.environ.get("HF_ENDPOINT") or None, library_name="objm",
                **({} if progress else {"tqdm_class": _silent_tqdm_class()}),
            )
            return Path(found)
        except Exception as exc:  # EntryNotFound: try the next name; others are reported below
            last = exc
            if type(exc).__name__ not in ("EntryNotFoundError", "RemoteEntryNotFoundError"):
                break
    reason = " ".join(f"{type(last).__name__}: {last}".split())[:300]
    raise WeightsMissingError(identity, f"download from Hugging Face repo {wf.hf_repo} failed: {reason}")


def _silent_tqdm_class() -> type:
    from tqdm import tqdm

    class Silent(tqdm):
        def __init__(self, *args, **kwargs):
            kwargs["disable"] = True
            super().__init__(*args, **kwargs)

    return Silent


def _download_url(wf: WeightsFile, identity: str, *, progress: bool) -> Path:
    from objm.io.download import download_file

    mirror = os.environ.get(MIRROR_ENV)
    url = f"{mirror.rstrip('/')}/{wf.filename}" if mirror else wf.url
    if not url:
        raise WeightsMissingError(identity, f"no download location is known for {wf.filename}")
    dest = weights_dir("url") / wf.filename
    try:
        download_file(url, dest, sha256=wf.sha256, progress=progress)
    except DataError as exc:
        raise WeightsMissingError(identity, " ".join(str(exc).split())[:300]) from None
    problem = check_integrity(dest, wf)
    if problem is not None:
        dest.unlink(missing_ok=True)
        raise DataError(f"integrity check failed for {dest} downloaded from {url}: {problem}",
                        hint="the file was removed; rerun to download it again")
    return dest


def download(spec: WeightsSpec, wf: WeightsFile, *, progress: bool, force: bool = False) -> Path:
    """Fetch one file of ``spec`` into objm's cache and verify it.

    Args:
        spec: the weights it belongs to (named in errors).
        wf: the file.
        progress: draw a progress bar.
        force: download again even if a cached copy exists.

    Returns:
        The local path.

    Raises:
        WeightsMissingError: the download failed (no network, 404…).
        DataError: the bytes fail their integrity check.
    """
    if wf.hf_repo:
        path = _download_hf(wf, spec.identity, progress=progress, force=force)
        problem = check_integrity(path, wf)
        if problem is not None and not force:  # a corrupt cached copy: fetch it once more
            path = _download_hf(wf, spec.identity, progress=progress, force=True)
            problem = check_integrity(path, wf)
        if problem is not None:
            raise DataError(f"integrity check failed for {path} from {wf.hf_repo}: {problem}")
        return path
    return _download_url(wf, spec.identity, progress=progress)


def pull(spec: WeightsSpec, *, progress: bool = True) -> ResolvedWeights:
    """Download ``spec`` into objm's cache (``objm models pull``), checking integrity.

    Cached files are verified (full hash) rather than trusted; a corrupt one is fetched again.

    Args:
        spec: the weights to fetch.
        progress: draw a progress bar.

    Returns:
        The resolved weights (``source`` is ``cache`` when nothing had to be fetched).

    Raises:
        WeightsMissingError: offline, or the download failed.
        DataError: the downloaded bytes fail their integrity check.
    """
    paths: dict[str, Path] = {}
    fetched = False
    for wf in spec.files:
        if not wf.required:
            continue
        found = locate_file(wf)
        if found is not None and check_integrity(found, wf) is None:
            paths[wf.role] = found
            continue
        if is_offline():
            raise WeightsMissingError(spec.identity, "offline (OBJM_OFFLINE/HF_HUB_OFFLINE set) and "
                                      + ("the cached copy is corrupt" if found else "not in the local cache"))
        if found is not None and not wf.hf_repo and found.parent == weights_dir("url"):
            found.unlink()  # corrupt: download_file would keep a file that exists
        paths[wf.role] = download(spec, wf, progress=progress, force=found is not None)
        fetched = True
    return ResolvedWeights(spec.identity, fingerprint_cached(spec, paths), paths,
                           "download" if fetched else "cache")
