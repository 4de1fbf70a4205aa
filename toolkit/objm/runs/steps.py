"""Steps every command's task function shares: the resolved config, and opening the run directory."""

from __future__ import annotations

import logging
import os
from typing import Any

from omegaconf import DictConfig, OmegaConf

from objm.runs.rundir import PRESENTATION_KNOBS, RunDir

__all__ = ["resolved_config", "open_run_dir"]


def resolved_config(cfg: DictConfig) -> dict[str, Any]:
    """The composed config as plain data, interpolations resolved, without Hydra's own node.

    This is what ``config.yaml`` records and what a run's config hash is computed over.
    """
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    return resolved


def open_run_dir(run_dir: str | os.PathLike[str], resolved: dict[str, Any], overrides: list[str],
                 log: logging.Logger | None = None) -> tuple[RunDir, bool]:
    """Prepare the run directory for this config (:meth:`RunDir.prepare`, presentation knobs ignored).

    Args:
        run_dir: the directory.
        resolved: :func:`resolved_config`.
        overrides: the command-line overrides, recorded in ``overrides.yaml``.
        log: where to say that the run resumes (nothing said when None).

    Returns:
        ``(run directory, whether it resumes an earlier run of this config)``.
    """
    rd = RunDir(run_dir)
    resumed = rd.prepare(resolved, overrides, ignore=PRESENTATION_KNOBS)
    if resumed and log is not None:
        log.info("resuming %s", rd.path)
    return rd, resumed
