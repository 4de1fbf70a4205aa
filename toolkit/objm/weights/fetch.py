"""Fetching weights files: Hugging Face downloads, URL downloads, ``objm models pull``.

Before each file is requested, one line on stderr says which host is contacted and why,
and the host is probed with a short TCP connect (:func:`objm.weights.network.contact`):
with no route, the error comes in seconds rather than after the model library's retries.
Every download is checked before it is used (see :func:`objm.weights.store.check_integrity`);
errors a user can fix (no network, offline, a 404) become one-line
:class:`~objm.weights.store.WeightsMissingError` s.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from objm.errors import DataError
from objm.io.reachability import HostUnreachableError
from objm.weights.network import contact
from objm.weights.store import (MIRROR_ENV, ResolvedWeights, WeightsFile, WeightsMissingError, WeightsSpec,
                                check_integrity, fingerprint_cached, is_offline, locate_file, weights_dir)

__all__ = ["download", "pull", "offline_variable"]


def offline_variable() -> str:
    """The variable that makes objm offline now, as ``NAME=value`` (``OBJM_OFFLINE=1``)."""
    from objm.weights.store import OFFLINE_ENV

    name = next((v for v in OFFLINE_ENV if os.environ.get(v, "").strip().lower() in ("1", "true", "yes", "on")),
                OFFLINE_ENV[0])
    return f"{name}={os.environ.get(name, '1').strip() or '1'}"


#: Loggers quietened during a Hugging Face download: its retry warnings and the HTTP client's
#: request lines would print many lines; a failure becomes objm's one-line error instead.
_QUIET_LOGGERS = ("huggingface_hub", "httpx", "httpx2", "httpcore", "httpcore2")


def _download_hf(wf: WeightsFile, identity: str, *, progress: bool, force: bool) -> Path:
    loggers = [logging.getLogger(name) for name in _QUIET_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        return _hf_try(wf, identity, progress=progress, force=force)
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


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


def _download_url(wf: WeightsFile, identity: str, *, progress: bool, option: str) -> Path:
    from objm.io.download import download_file

    mirror = os.environ.get(MIRROR_ENV)
    url = f"{mirror.rstrip('/')}/{wf.filename}" if mirror else wf.url
    if not url:
        raise WeightsMissingError(identity, f"no download location is known for {wf.filename}", option=option)
    dest = weights_dir("url") / wf.filename
    try:
        download_file(url, dest, sha256=wf.sha256, progress=progress)
    except HostUnreachableError as exc:
        raise WeightsMissingError(identity, f"not in the local cache, and {exc.message}", option=option,
                                  cause="unreachable") from None
    except DataError as exc:
        raise WeightsMissingError(identity, " ".join(exc.message.split())[:300], option=option) from None
    problem = check_integrity(dest, wf)
    if problem is not None:
        dest.unlink(missing_ok=True)
        raise DataError(f"integrity check failed for {dest} downloaded from {url}: {problem}",
                        hint="the file was removed; rerun to download it again")
    return dest


def download(spec: WeightsSpec, wf: WeightsFile, *, progress: bool, force: bool = False,
             option: str = "matcher.weights") -> Path:
    """Fetch one file of ``spec`` into objm's cache and verify it.

    One line on stderr names the host and why it is contacted; the host is probed first
    (:func:`objm.weights.network.contact`), so no route fails in seconds.

    Args:
        spec: the weights it belongs to (named in errors).
        wf: the file.
        progress: draw a progress bar.
        force: download again even if a cached copy exists.
        option: the config key of a local copy, named in errors.

    Returns:
        The local path.

    Raises:
        WeightsMissingError: the host is unreachable (``cause="unreachable"``), or the
            download failed (404…).
        DataError: the bytes fail their integrity check.
    """
    contact(spec, wf, option=option)
    if wf.hf_repo:
        path = _download_hf(wf, spec.identity, progress=progress, force=force)
        problem = check_integrity(path, wf)
        if problem is not None and not force:  # a corrupt cached copy: fetch it once more
            path = _download_hf(wf, spec.identity, progress=progress, force=True)
            problem = check_integrity(path, wf)
        if problem is not None:
            raise DataError(f"integrity check failed for {path} from {wf.hf_repo}: {problem}")
        return path
    return _download_url(wf, spec.identity, progress=progress, option=option)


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
            where = "the cached copy is corrupt" if found else "not in the local cache"
            raise WeightsMissingError(spec.identity, f"{where}, and {offline_variable()} is set: "
                                      "no network was attempted", cause="offline")
        if found is not None and not wf.hf_repo and found.parent == weights_dir("url"):
            found.unlink()  # corrupt: download_file would keep a file that exists
        paths[wf.role] = download(spec, wf, progress=progress, force=found is not None)
        fetched = True
    return ResolvedWeights(spec.identity, fingerprint_cached(spec, paths), paths,
                           "download" if fetched else "cache")
