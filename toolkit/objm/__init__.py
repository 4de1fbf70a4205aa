"""objm: semantically grounded object matching for robotic scene rearrangement.

Public API (thin factories over the registry, as open_clip does)::

    import objm
    objm.list_plugins("matcher")                    # ['colour_hist', 'ground_truth', 'random', …]
    matcher = objm.create_matcher("colour_hist")    # constructed with its config as keywords
    S = matcher.similarity(source_crops, target_crops, labels)   # (n_target, n_source)
    m = objm.Matcher.from_config(["matcher=colour_hist"])   # a robot's step: one goal/current pair
    result = m.match(goal_rgb, goal_masks, current_rgb, current_masks)   # pairs, unmatched, S, crops

Importing objm is light: plugins, Hydra and torch are imported on use.
"""

from __future__ import annotations

from importlib import metadata as _metadata
from typing import Any

try:
    __version__ = _metadata.version("objm")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

from objm.errors import ConfigError, DataError, ObjmError, PluginError  # noqa: E402
from objm.registry import create_matcher, create_plugin, list_plugins, load_plugin  # noqa: E402
from objm.types import Crop, MatchingProblem  # noqa: E402

__all__ = [
    "__version__",
    "Crop",
    "MatchingProblem",
    "create_matcher",
    "create_plugin",
    "list_plugins",
    "load_plugin",
    "crop_from_mask",
    "Matcher",
    "ObjmError",
    "ConfigError",
    "DataError",
    "PluginError",
]


def __getattr__(name: str) -> Any:
    if name == "crop_from_mask":
        from objm.method.cropping import crop_from_mask

        return crop_from_mask
    if name == "Matcher":  # one goal/current pair at a time (objm.deploy.api), imported on use
        from objm.deploy.api import Matcher

        return Matcher
    raise AttributeError(f"module 'objm' has no attribute {name!r}")
