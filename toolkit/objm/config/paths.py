"""The ``paths`` node (``conf/paths``, ``conf/local``): where things go on this machine.

Paths decide where a run writes, never what it computes, so a command fills in every
value that refers to them and drops the node before the task sees its config: a run
directory's ``config.yaml`` (and what resume and ``objm report`` compare) never holds
them. objm's cache stays the environment's (``$OBJM_CACHE_DIR``); ``paths.cache_dir``
only mirrors it.
"""

from __future__ import annotations

import os
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict

from objm.config.hydra_errors import translate_hydra_error
from objm.errors import ConfigError

__all__ = ["check_paths", "fill_in_paths"]


def check_paths(cfg: DictConfig) -> None:
    """Refuse a ``paths.cache_dir`` that is not ``$OBJM_CACHE_DIR``: the cache is the environment's.

    Raises:
        ConfigError: ``paths.cache_dir`` was set (command line, ``conf/local``) to another folder.
    """
    paths = cfg.get("paths") if isinstance(cfg, DictConfig) else None
    if not isinstance(paths, DictConfig) or "cache_dir" not in paths:
        return
    try:
        wanted = paths.cache_dir
    except Exception as exc:
        raise translate_hydra_error(exc) from exc
    env = os.environ.get("OBJM_CACHE_DIR") or None
    if wanted is not None and str(wanted) != env:
        raise ConfigError(f"paths.cache_dir={wanted} is not the cache folder: objm's cache is chosen by the "
                          f"environment (OBJM_CACHE_DIR={env or 'unset'})",
                          hint=f"run with OBJM_CACHE_DIR={wanted} instead, and leave paths.cache_dir unset")


def fill_in_paths(cfg: DictConfig) -> DictConfig:
    """Drop the ``paths`` node (conf/paths) once every value that refers to it is filled in.

    Paths say where things go on this machine, not what a run computes: a run directory's
    ``config.yaml`` (and what resume and ``objm report`` compare) never holds them.
    """
    if not isinstance(cfg, DictConfig) or "paths" not in cfg:
        return cfg

    def walk(node: Any, keys: Any) -> None:
        for key in keys:
            if OmegaConf.is_interpolation(node, key):
                if "paths" in str(node._get_node(key)._value()):
                    node[key] = node[key]  # the value it names, no longer a reference
            else:
                child = node._get_node(key)
                if isinstance(child, DictConfig):
                    walk(child, list(child.keys()))
                elif isinstance(child, ListConfig):
                    walk(child, range(len(child)))

    try:
        walk(cfg, [k for k in cfg.keys() if k not in ("paths", "hydra")])
    except Exception as exc:
        raise translate_hydra_error(exc) from exc
    with open_dict(cfg):
        del cfg["paths"]
    return cfg
