"""The simulated table-top world shared by the ``sim`` dataset and the Panda robot.

- :mod:`~objm_robots.world.catalogue`: object classes and their instances (``catalogue.yaml``).
- :mod:`~objm_robots.world.scene`: table, footprints, slots and placements (plain data).
- :mod:`~objm_robots.world.world`: :class:`World`, a pybullet DIRECT client holding them.
- :mod:`~objm_robots.world.camera`: :class:`Camera` (intrinsics, look-at pose, pixel↔world).
- :mod:`~objm_robots.world.render`: :func:`render` → :class:`Render` (RGB, depth, seg).
- :mod:`~objm_robots.world.appearance`: table texture, background colour and lighting.
- :mod:`~objm_robots.world.cache`: the on-disk render cache and its keys.
- :mod:`~objm_robots.world.occlusion`: perspective occlusion under the overhead camera
  (occluded layouts, measured visible fractions).
"""

from objm_robots.world.appearance import Appearance, sample_appearance, sample_lighting
from objm_robots.world.cache import RENDER_VERSION, RenderCache, render_key
from objm_robots.world.camera import Camera
from objm_robots.world.catalogue import BUILTIN_CATALOGUE, Catalogue, ObjectClass, ObjectInstance, load_catalogue
from objm_robots.world.render import Lighting, Render, render
from objm_robots.world.scene import Footprint, HeightMap, Placement, SceneSpec, Slot, Table, place, sample_slots
from objm_robots.world.world import World

__all__ = [
    "Appearance",
    "BUILTIN_CATALOGUE",
    "Camera",
    "Catalogue",
    "Footprint",
    "HeightMap",
    "Lighting",
    "ObjectClass",
    "ObjectInstance",
    "Placement",
    "RENDER_VERSION",
    "Render",
    "RenderCache",
    "SceneSpec",
    "Slot",
    "Table",
    "World",
    "load_catalogue",
    "place",
    "render",
    "render_key",
    "sample_appearance",
    "sample_lighting",
    "sample_slots",
]
