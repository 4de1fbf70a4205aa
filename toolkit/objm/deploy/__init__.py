"""Deploying a matcher on a robot: one goal/current pair at a time.

- :mod:`objm.deploy.api`: :class:`~objm.deploy.api.Matcher` (``objm.Matcher``), built from the
  same config as ``objm run``, and its :class:`~objm.deploy.result.MatchResult`;
- :mod:`objm.deploy.inputs`: images and masks checked (one-line errors), crops cut;
- :mod:`objm.deploy.camera`: a depth image and its pinhole camera, for depth segmenters;
- :mod:`objm.deploy.picture`: ``matches.png``;
- :mod:`objm.deploy.service`: ``objm serve``, an HTTP JSON service holding one matcher (FastAPI + uvicorn);
- :mod:`objm.deploy.client`: a client of that service using only the standard library (copy it
  into a ROS node's environment).

Importing this package imports none of them (``objm.deploy.client`` stays light).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Matcher", "MatchResult", "Pair", "DEFAULT_HOST", "DEFAULT_PORT", "DEFAULT_MAX_BODY_BYTES"]

#: Where ``objm serve`` listens by default (this machine only: the service has no authentication).
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
#: The largest request body ``objm serve`` accepts by default (two 1080p PNGs and their masks fit many times over).
DEFAULT_MAX_BODY_BYTES = 32 << 20


def __getattr__(name: str) -> Any:
    if name in ("Matcher",):
        from objm.deploy.api import Matcher

        return Matcher
    if name in ("MatchResult", "Pair"):
        from objm.deploy import result

        return getattr(result, name)
    raise AttributeError(f"module 'objm.deploy' has no attribute {name!r}")
