"""The header every command's results carry: what ran, on what, where, when, and how long.

``objm run``, ``objm classify``, ``objm prompts tune`` and ``objm rearrange`` all build it
here, so their ``results.json`` (the tuning report) tell runs apart in the same words:

========================  ==================================================================
``schema_version``        :data:`objm.runs.rundir.RESULTS_SCHEMA_VERSION`
``command``               ``run``, ``classify``, ``prompts tune``, ``rearrange``
``status``                ``complete``
``config_hash``           ties the file to the config that computed it (:mod:`objm.runs.resume`)
``seed``, ``device``      the knobs (``device`` where the command has one)
``choices``               the config group choices (``matcher: colour_hist`` …)
``weights``               the model's weights identity, ``none`` for model-free matchers
``timings_s``             seconds per stage (where the command times stages here)
``run_dir``, ``created``  the run directory (absolute) and the local time of writing
``provenance``            versions, git revision, Python, platform, and the ``pid`` and
                          ``host`` of the worker that ran the job (parallel launchers, clusters)
========================  ==================================================================
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from objm.protocols import ModelBacked
from objm.runs.provenance import provenance
from objm.runs.rundir import RESULTS_SCHEMA_VERSION

__all__ = ["results_header", "weights_identity", "run_provenance", "timestamp"]


def weights_identity(model: Any) -> str:
    """The weights a plugin computes with (:class:`~objm.protocols.ModelBacked`), ``"none"`` when it has none."""
    return (model.weights_identity if isinstance(model, ModelBacked) else None) or "none"


def run_provenance() -> dict[str, Any]:
    """:func:`objm.runs.provenance.provenance` plus the ``pid`` and ``host`` of this worker."""
    return {**provenance(), "pid": os.getpid(), "host": socket.gethostname()}


def timestamp() -> str:
    """The local time as results record it (``2024-05-01T12:00:00+0200``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def results_header(command: str, *, seed: int, model: Any = None, choices: Mapping[str, str] | None = None,
                   config_hash: str | None = None, run_dir: str | os.PathLike[str] | None = None,
                   device: str | None = None, timings: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The header of a command's results (the keys in the module docstring).

    Args:
        command: the command's name as results record it.
        seed: the run's seed.
        model: the plugin whose weights identity is recorded (the matcher).
        choices: config group choices.
        config_hash: the run's config hash (:meth:`objm.runs.rundir.RunDir.seal_for`); omitted when None.
        run_dir: the run directory; omitted when None.
        device: the ``device`` knob; omitted when None (commands without one).
        timings: seconds per stage, already rounded; omitted when None (the command adds its own).

    Returns:
        A new dict; merge the command's own fields into it.
    """
    header: dict[str, Any] = {"schema_version": RESULTS_SCHEMA_VERSION, "command": command, "status": "complete"}
    if config_hash is not None:
        header["config_hash"] = config_hash
    header["seed"] = seed
    if device is not None:
        header["device"] = device
    header.update(choices=dict(choices or {}), weights=weights_identity(model))
    if timings is not None:
        header["timings_s"] = dict(timings)
    if run_dir is not None:
        header["run_dir"] = str(Path(run_dir).resolve())
    header.update(created=timestamp(), provenance=run_provenance())
    return header
