"""The robot's cameras (overhead, wrist, rollout video) and the ``tiny`` / ``egl`` renderers.

The cameras are :class:`~objm_robots.world.Camera` s (intrinsics, pose, pixel↔world);
this module only decides where they are. ``tiny`` renders through the world's own
TinyRenderer path; ``egl`` loads pybullet's EGL plugin into the episode's client and
renders with hardware OpenGL where the machine has a driver for it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
from typing import Iterator, Sequence

import numpy as np
from objm_robots.world.quiet_pybullet import pybullet as p

from objm.errors import ConfigError
from objm_robots.world import Camera, Render, World

__all__ = ["RENDERERS", "overhead_camera", "video_camera", "wrist_camera", "render_view", "load_egl"]

#: Renderer names of ``robot.renderer``.
RENDERERS = ("tiny", "egl")

_EGL_CLIENTS: set[int] = set()


def overhead_camera(size: Sequence[int], height: float, fov: float, top_z: float = 0.0) -> Camera:
    """The fixed RGB-D camera straight above the table centre.

    Image right is world +x (the robot stands on the left), image up is world +y.

    Args:
        size: (width, height) in pixels.
        height: height above the table top (metres).
        fov: vertical field of view (degrees).
        top_z: the table top's height.

    Returns:
        The camera.
    """
    w, h = size
    # Straight down: the look-at up vector must then not be vertical; +y keeps image right = +x.
    return Camera(width=int(w), height=int(h), fov_y=float(fov), eye=(0.0, 0.0, top_z + height),
                  target=(0.0, 0.0, top_z), up=(0.0, 1.0, 0.0), near=0.1, far=top_z + height + 1.0)


def video_camera(size: Sequence[int], top_z: float = 0.0) -> Camera:
    """An oblique view of the robot and the table for the rollout video (from across the table)."""
    w, h = size
    return Camera.orbit((-0.2, 0.0, top_z + 0.25), 1.55, 180.0, 35.0, width=int(w), height=int(h), fov_y=45.0)


def wrist_camera(size: Sequence[int], position: Sequence[float], orientation: Sequence[float]) -> Camera:
    """A camera on the hand, looking along the fingers.

    Args:
        size: (width, height) in pixels.
        position: the hand link's world position.
        orientation: its quaternion.

    Returns:
        The camera.
    """
    rot = np.array(p.getMatrixFromQuaternion(list(orientation))).reshape(3, 3)
    z, x = rot[:, 2], rot[:, 0]
    eye = np.asarray(position, dtype=np.float64) + 0.05 * x + 0.02 * z  # beside the palm, clear of the fingers
    w, h = size
    return Camera(width=int(w), height=int(h), fov_y=60.0, eye=tuple(float(v) for v in eye),
                  target=tuple(float(v) for v in eye + 0.3 * z), up=tuple(float(v) for v in x), near=0.02, far=2.0)


def render_view(world: World, camera: Camera, renderer: str = "tiny", shadows: bool = True) -> Render:
    """Render the world with the chosen renderer.

    Args:
        world: the world (its client, appearance and lighting).
        camera: the camera.
        renderer: ``tiny`` or ``egl``.
        shadows: cast shadows.

    Returns:
        The :class:`~objm_robots.world.Render` (``seg`` holds body ids, -1 for none).

    Raises:
        ConfigError: ``egl`` where pybullet's EGL plugin cannot be loaded.
    """
    lighting = dataclasses.replace(world.appearance.lighting, shadow=bool(shadows))
    if renderer == "tiny":
        return world.render(camera, lighting)
    if renderer != "egl":
        raise ConfigError(f"robot.renderer={renderer!r} is not valid; use one of: {', '.join(RENDERERS)}")
    load_egl(world.client)
    w, h = camera.width, camera.height
    _, _, rgba, zbuf, seg = p.getCameraImage(
        w, h, viewMatrix=list(camera.view_matrix), projectionMatrix=list(camera.projection_matrix),
        lightDirection=list(lighting.direction), lightColor=list(lighting.colour), shadow=int(lighting.shadow),
        renderer=p.ER_BULLET_HARDWARE_OPENGL, physicsClientId=world.client)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
    depth = camera.linearise_depth(np.asarray(zbuf, dtype=np.float32).reshape(h, w))
    seg_arr = np.asarray(seg, dtype=np.int32).reshape(h, w)
    fill = np.clip(np.round(np.asarray(world.appearance.background) * 255.0), 0, 255).astype(np.uint8)
    rgb[seg_arr < 0] = fill
    return Render(rgb=rgb, depth=depth, seg=seg_arr, camera=camera)


def load_egl(client: int) -> None:
    """Load pybullet's EGL renderer plugin into a client (once; before bodies are created).

    Raises:
        ConfigError: the plugin cannot be loaded on this machine.
    """
    if client in _EGL_CLIENTS:
        return
    try:
        import importlib.util

        spec = importlib.util.find_spec("eglRenderer")
        with _quiet_stdout():  # the plugin prints its OpenGL driver details from C
            if spec is not None and spec.origin:
                plugin = p.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=client)
            else:
                plugin = p.loadPlugin("eglRendererPlugin", physicsClientId=client)
    except Exception as exc:  # pybullet raises plain errors here
        plugin = -1
        reason = str(exc)
    else:
        reason = "the plugin did not load"
    if plugin < 0:
        raise ConfigError(f"robot.renderer=egl: pybullet's EGL renderer is not available on this machine ({reason})",
                          hint="use robot.renderer=tiny (the CPU renderer)")
    _EGL_CLIENTS.add(client)


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence the C library's stdout (file descriptor 1) for the duration."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
