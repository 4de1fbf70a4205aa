"""Rendering a pybullet scene: RGB, metric depth and the segmentation buffer.

Uses pybullet's CPU TinyRenderer, which works in ``p.DIRECT`` mode on any machine and
is deterministic (same scene, camera and lighting → byte-identical images).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p

from objm_robots.world.camera import Camera

__all__ = ["Lighting", "Render", "render"]


@dataclass(frozen=True)
class Lighting:
    """TinyRenderer's single directional light.

    Attributes:
        direction: world direction *towards* the light (need not be unit length).
        colour: RGB of the light, each in [0, 1].
        distance: distance of the light for the shadow map (metres).
        ambient: ambient coefficient (how bright unlit sides are).
        diffuse: diffuse coefficient.
        specular: specular coefficient.
        shadow: cast shadows (about twice the render time).
    """

    direction: tuple[float, float, float] = (0.4, -0.3, 1.0)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    distance: float = 2.0
    # A strong key light over weak ambient light, with some gloss: the side of an object
    # turned away from the light, and its highlights, look different from another view,
    # as they do in real scenes (a flatly lit world makes every view look alike).
    ambient: float = 0.35
    diffuse: float = 0.75
    specular: float = 0.25
    shadow: bool = True

    def to_dict(self) -> dict[str, Any]:
        """Plain-data description (JSON-able), used in render cache keys."""
        d = asdict(self)
        d["direction"], d["colour"] = list(self.direction), list(self.colour)
        return d


@dataclass(frozen=True)
class Render:
    """One rendered image with its ground truth.

    Attributes:
        rgb: H×W×3 uint8 RGB.
        depth: H×W float32 depth in metres along the optical axis (camera ``far`` where
            nothing was hit); ``camera.pixel_to_world(u, v, depth[v, u])`` gives the point.
        seg: H×W int32 segmentation: the pybullet body id seen at each pixel, -1 for none.
        camera: the camera it was rendered with (intrinsics ``camera.K``, extrinsics
            ``camera.world_to_camera`` / ``camera.view_matrix``, image size).
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    camera: Camera

    def mask(self, body: int) -> np.ndarray:
        """H×W bool mask of the pixels where ``body`` is visible."""
        return self.seg == body


def render(
    client: int,
    camera: Camera,
    lighting: Lighting | None = None,
    *,
    background: tuple[float, float, float] | None = None,
) -> Render:
    """Render what ``client`` holds as seen by ``camera``.

    Args:
        client: pybullet physics client id (from ``p.connect(p.DIRECT)``).
        camera: the camera (image size, intrinsics, pose).
        lighting: the light; ``None`` uses :class:`Lighting`'s defaults.
        background: RGB in [0, 1] painted where no body was seen (``None`` keeps
            TinyRenderer's own clear colour).

    Returns:
        The :class:`Render` (RGB, metric depth, body-id segmentation, camera).
    """
    light = lighting or Lighting()
    w, h = camera.width, camera.height
    _, _, rgba, zbuf, seg = p.getCameraImage(
        w,
        h,
        viewMatrix=list(camera.view_matrix),
        projectionMatrix=list(camera.projection_matrix),
        lightDirection=list(light.direction),
        lightColor=list(light.colour),
        lightDistance=float(light.distance),
        shadow=int(bool(light.shadow)),
        lightAmbientCoeff=float(light.ambient),
        lightDiffuseCoeff=float(light.diffuse),
        lightSpecularCoeff=float(light.specular),
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
    depth = camera.linearise_depth(np.asarray(zbuf, dtype=np.float32).reshape(h, w))
    # Without the link-index flag the buffer holds plain body ids (-1 = background).
    seg_arr = np.asarray(seg, dtype=np.int32).reshape(h, w)
    if background is not None:
        fill = np.clip(np.round(np.asarray(background, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
        rgb[seg_arr < 0] = fill
    return Render(rgb=rgb, depth=depth, seg=seg_arr, camera=camera)
