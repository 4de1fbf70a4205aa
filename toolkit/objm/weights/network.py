"""Contacting the hosts that serve weights: say who and why, then fail fast without a route.

Before a weights file is downloaded, :func:`contact` prints one line on stderr —
``contacting huggingface.co to fetch the weights open_clip:ViT-B-32/openai for matcher
clip_semfeat (repo timm/vit_base_patch32_clip_224.openai, file open_clip_model.safetensors)…`` —
and probes the host with one TCP connection (:func:`objm.io.reachability.probe`,
``$OBJM_CONNECT_TIMEOUT`` seconds, default 3). An unreachable host is a one-line
:class:`~objm.weights.store.WeightsMissingError` (``cause="unreachable"``) in seconds,
instead of the model library's own retries (``huggingface_hub`` waits about 23 s).

Who needs the weights (``matcher clip_semfeat``) is named by whoever builds the plugin,
with :func:`requested_by` (``objm.config.plugins.build_plugin`` does, for every plugin).
"""

from __future__ import annotations

import logging
import os
import urllib.parse
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Iterator

from objm.io.reachability import HostUnreachableError, announce, probe
from objm.weights.store import MIRROR_ENV, WeightsFile, WeightsMissingError, WeightsSpec

__all__ = ["HF_DEFAULT_ENDPOINT", "requested_by", "requester", "source_url", "contact"]

#: Where huggingface_hub downloads from unless ``HF_ENDPOINT`` names a mirror.
HF_DEFAULT_ENDPOINT = "https://huggingface.co"

log = logging.getLogger("objm.weights")

_requester: ContextVar[str | None] = ContextVar("objm_weights_requester", default=None)


@contextmanager
def requested_by(label: str) -> Iterator[None]:
    """Name who needs weights fetched inside the block (``matcher clip_semfeat``), for the contact line."""
    token = _requester.set(label)
    try:
        yield
    finally:
        _requester.reset(token)


def requester() -> str | None:
    """Who needs the weights now (see :func:`requested_by`), or None."""
    return _requester.get()


def source_url(wf: WeightsFile) -> str | None:
    """The URL a file will be requested from first: the Hugging Face endpoint, the mirror, or its URL."""
    if wf.hf_repo:
        return (os.environ.get("HF_ENDPOINT") or HF_DEFAULT_ENDPOINT).rstrip("/") + f"/{wf.hf_repo}"
    mirror = os.environ.get(MIRROR_ENV)
    if mirror:
        return f"{mirror.rstrip('/')}/{wf.filename}"
    return wf.url


def _purpose(spec: WeightsSpec, wf: WeightsFile) -> str:
    who = requester()
    size = f", ~{spec.approx_size_mb:.0f} MB" if spec.approx_size_mb else ""
    where = f"repo {wf.hf_repo}, file {wf.filename}" if wf.hf_repo else f"file {wf.filename}"
    return f"fetch the weights {spec.identity}{f' for {who}' if who else ''} ({where}{size})"


def contact(spec: WeightsSpec, wf: WeightsFile, *, option: str = "matcher.weights") -> None:
    """Announce the download of one file of ``spec`` on stderr, then check its host answers.

    Args:
        spec: the weights the file belongs to (named in the line and in errors).
        wf: the file about to be fetched.
        option: the config key of a local copy, named in the error.

    Raises:
        WeightsMissingError: the host (or its proxy) is unreachable (``cause="unreachable"``).
    """
    url = source_url(wf)
    if not url:
        return
    purpose = _purpose(spec, wf)
    announce(url, purpose)
    # The same line in a run's run.log; the console has it already (objm.runs.runlog.FILE_ONLY).
    log.info("contacting %s to %s", urllib.parse.urlsplit(url).hostname, purpose, extra={"objm_file_only": True})
    try:
        probe(url)
    except HostUnreachableError as exc:
        raise WeightsMissingError(spec.identity, f"not in the local cache, and {exc.message}", option=option,
                                  cause="unreachable") from None
