"""The simulated world: catalogue, layouts, cameras and rendering (objm_robots.world)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from objm.errors import ConfigError
from objm_robots.world import (
    Appearance,
    Camera,
    Lighting,
    World,
    load_catalogue,
    sample_appearance,
)

PYBULLET_DATA = Path(pybullet_data.getDataPath())


@pytest.fixture(scope="module")
def catalogue():
    return load_catalogue()


@pytest.fixture(scope="module")
def world(catalogue):
    w = World(catalogue)
    yield w
    w.close()


def _scene(world, instances, seed=0):
    rng = np.random.default_rng(seed)
    slots = world.sample_slots(rng, [[i] for i in instances])
    return world.scene(instances, slots)


# ---------------------------------------------------------------- catalogue
def test_builtin_catalogue_has_twinned_classes(catalogue):
    assert len(catalogue) >= 10
    colour_classes: dict[str, set[str]] = {}
    for cls in catalogue.classes:
        assert len(cls.instances) >= 2, cls.name
        colours = [i.colour for i in cls.instances]
        assert None not in colours, cls.name
        assert len(set(colours)) == len(colours), f"twins of {cls.name} share a colour: {colours}"
        for inst in cls.instances:
            assert inst.asset.is_file() and inst.label == cls.name and inst.id == f"{cls.name}/{inst.name}"
            colour_classes.setdefault(inst.colour, set()).add(cls.name)
    # Colour alone cannot name a class: every colour is worn by at least two classes.
    assert all(len(names) >= 2 for names in colour_classes.values()), colour_classes


def test_twins_render_in_different_colours(catalogue, world):
    # Mean hue/colour of each twin's pixels differs (what the YAML claims is what renders).
    cam = Camera.orbit((0, 0, 0.04), 0.45, 30, 45, width=96, height=72, fov_y=50)
    for cls in catalogue.classes[:4]:
        means = []
        for inst in cls.instances:
            world.arrange(_scene(world, [inst.id]))
            r = world.render(cam)
            mask = r.seg == world.body(inst.id)
            assert mask.sum() > 100, inst.id
            means.append(r.rgb[mask].astype(float).mean(axis=0))
        assert np.abs(means[0] - means[1]).max() > 40, (cls.name, means)


def test_user_catalogue_extends_builtin_with_relative_obj(tmp_path, catalogue):
    rel = os.path.relpath(PYBULLET_DATA / "cube.obj", tmp_path)
    (tmp_path / "mine.yaml").write_text(
        "version: 1\n"
        "palette:\n  teal: [0.1, 0.6, 0.6]\n"
        "classes:\n"
        "  block:\n"
        "    instances:\n"
        f"      teal: {{asset: {rel}, colour: teal, rgba: teal, texture: none, scale: 0.05}}\n"
        f"      red: {{asset: {rel}, colour: red, rgba: red, texture: none, scale: 0.06}}\n"
        "  duck:\n"
        "    instances:\n"
        "      green: {asset: pybullet_data:duck_vhacd.urdf, colour: green, rgba: [0, 1, 0], texture: none}\n"
    )
    cat = load_catalogue(tmp_path / "mine.yaml")
    assert cat.names == catalogue.names + ["block"]
    block = cat["block"]
    assert block.instances[0].asset == (PYBULLET_DATA / "cube.obj").resolve()
    assert block.instances[0].rgba == (0.1, 0.6, 0.6, 1.0)
    assert block.instances[1].rgba == catalogue.instance("toy_brick/red").rgba  # built-in palette name
    assert [i.name for i in cat["duck"].instances] == ["yellow", "blue", "green"]
    assert cat.fingerprint != catalogue.fingerprint
    with World(cat) as w:
        fp = w.footprint("block/teal")
        # pybullet's AABB of a mesh collision shape includes its ~2 mm collision margin.
        assert fp.half_extents == pytest.approx((0.025, 0.025), abs=3e-3)


def test_user_catalogue_replacing_builtin(tmp_path):
    (tmp_path / "only.yaml").write_text(
        "version: 1\nextends: none\nclasses:\n  ball:\n    instances:\n"
        "      a: {asset: pybullet_data:sphere_small.urdf}\n"
    )
    assert load_catalogue(tmp_path / "only.yaml").names == ["ball"]


@pytest.mark.parametrize(
    "body, needle",
    [
        ("version: 1\nclasses:\n  x:\n    instances:\n      a: {asset: missing.obj}\n", "missing.obj"),
        ("version: 1\nclasses:\n  x:\n    instances:\n      a: {asset: pybullet_data:cube.obj, colr: red}\n", "colr"),
        ("version: 1\nclasses:\n  x:\n    instances:\n      a: {asset: pybullet_data:cube.obj, rgba: mauve}\n", "mauve"),
        ("version: 1\nclasses:\n  x:\n    instances:\n      a: {asset: pybullet_data:cube.png}\n", ".urdf or .obj"),
        ("version: 2\nclasses: {}\n", "version"),
    ],
)
def test_bad_user_catalogue_is_a_config_error(tmp_path, body, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(body)
    with pytest.raises(ConfigError) as exc:
        load_catalogue(path)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_missing_user_catalogue_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_catalogue(tmp_path / "nope.yaml")


# ---------------------------------------------------------------- layouts
def test_layout_objects_rest_on_table_without_overlap(catalogue, world):
    ids = [c.instances[0].id for c in catalogue.classes]  # every class: the densest table
    scene = _scene(world, ids, seed=3)
    bodies = world.arrange(scene)
    cid, top = world.client, world.table.top_z
    for iid, body in bodies.items():
        lo, hi = p.getAABB(body, physicsClientId=cid)
        assert lo[2] == pytest.approx(top, abs=1.5e-3), iid  # resting on the table, upright
        assert math.hypot(*p.getBasePositionAndOrientation(body, physicsClientId=cid)[0][:2]) < 0.4
    for a in bodies.values():
        for b in bodies.values():
            if a < b:
                assert not p.getClosestPoints(a, b, distance=0.0, physicsClientId=cid), (a, b)


def test_layout_is_deterministic(world, catalogue):
    ids = [c.instances[1].id for c in catalogue.classes[:6]]
    assert _scene(world, ids, seed=7) == _scene(world, ids, seed=7)
    assert _scene(world, ids, seed=7) != _scene(world, ids, seed=8)


# ---------------------------------------------------------------- camera
def test_camera_matrices_match_pybullet():
    cam = Camera.orbit((0.1, -0.2, 0.03), 0.8, 35.0, 50.0, width=320, height=240, fov_y=50.0)
    ref_view = p.computeViewMatrix(list(cam.eye), list(cam.target), list(cam.up))
    ref_proj = p.computeProjectionMatrixFOV(cam.fov_y, cam.width / cam.height, cam.near, cam.far)
    assert np.allclose(cam.view_matrix, ref_view, atol=1e-6)
    assert np.allclose(cam.projection_matrix, ref_proj, atol=1e-6)


def test_pixel_to_world_round_trips_a_point():
    cam = Camera.orbit((0, 0, 0.03), 0.8, 123.0, 47.0, width=320, height=240, fov_y=50.0)
    point = np.array([0.07, -0.11, 0.05])
    uv, depth = cam.project(point)
    u, v = uv
    assert 0 <= u < 320 and 0 <= v < 240 and depth > 0
    # Also through the matrices directly: K [R|t] X = depth * (u, v, 1).
    w2c = cam.world_to_camera
    homog = cam.K @ (w2c[:3, :3] @ point + w2c[:3, 3])
    assert homog[:2] / homog[2] == pytest.approx([u, v], abs=1e-9)
    back = cam.pixel_to_world(u, v, depth)
    assert np.linalg.norm(back - point) < 1e-3
    centre = cam.pixel_to_world(*cam.principal_point, 0.8)
    assert np.allclose(centre, cam.target, atol=1e-9)  # the principal point looks at the target


def test_rendered_depth_unprojects_onto_the_table_and_objects(catalogue, world):
    iid = "cube/blue"
    scene = _scene(world, [iid], seed=1)
    body = world.arrange(scene)[iid]
    cam = Camera.orbit(world.orbit_target(), 0.7, 60.0, 50.0, width=160, height=120, fov_y=50.0)
    r = world.render(cam)
    assert r.rgb.shape == (120, 160, 3) and r.rgb.dtype == np.uint8
    assert r.depth.dtype == np.float32 and r.seg.dtype == np.int32
    v, u = np.nonzero(r.seg == world.table_body)
    table_pts = cam.pixel_to_world(u, v, r.depth[v, u])
    err = np.abs(table_pts[:, 2] - world.table.top_z)
    # All but the table's few side-face pixels lie on the top, to 0.2 mm; half a pixel of
    # error in the principal point would put them ~1.7 mm off.
    assert np.mean(err < 2e-4) > 0.9
    assert np.median(err) < 1e-4
    v, u = np.nonzero(r.seg == body)
    assert len(u) > 50
    pts = cam.pixel_to_world(u, v, r.depth[v, u])
    lo, hi = (np.asarray(x) for x in p.getAABB(body, physicsClientId=world.client))
    assert (pts > lo - 4e-3).all() and (pts < hi + 4e-3).all()


def test_parked_objects_do_not_show(catalogue):
    ids = ["duck/yellow", "mug/blue", "football/black_and_white"]
    cam = Camera.orbit((0, 0, 0.03), 0.8, 10.0, 45.0, width=128, height=96)
    with World(catalogue) as lean, World(catalogue) as full:
        for inst in catalogue.instances:  # loads (and parks) everything in `full`
            full.body(inst.id)
        renders = []
        for w in (lean, full):
            bodies = w.arrange(_scene(w, ids, seed=5))
            r = w.render(cam)
            index = np.full(r.seg.shape, -1)
            for k, iid in enumerate(ids):
                index[r.seg == bodies[iid]] = k
            renders.append((r.rgb, r.depth, index))
        for a, b in zip(*renders):
            assert np.array_equal(a, b)


def test_appearance_changes_table_background_and_light(catalogue, world):
    cam = Camera.orbit((0, 0, 0.03), 0.8, 10.0, 45.0, width=96, height=72)
    world.arrange(_scene(world, ["cube/blue"], seed=2))
    default = world.render(cam)
    other = sample_appearance(np.random.default_rng(4))
    world.set_appearance(other)
    try:
        changed = world.render(cam)
    finally:
        world.set_appearance(Appearance())
    bg = default.seg < 0
    assert bg.any()
    assert np.all(default.rgb[bg] == np.round(np.array(Appearance().background) * 255).astype(np.uint8))
    assert np.all(changed.rgb[bg] == np.round(np.array(other.background) * 255).astype(np.uint8))
    assert not np.array_equal(default.rgb[default.seg == world.table_body], changed.rgb[changed.seg == world.table_body])
    assert other.lighting != Lighting()
    assert sample_appearance(np.random.default_rng(4)) == other


def test_two_worlds_coexist(catalogue):
    cam = Camera.orbit((0, 0, 0.03), 0.8, 200.0, 55.0, width=96, height=72)
    with World(catalogue) as a, World(catalogue) as b:
        assert a.client != b.client
        ra = (a.arrange(_scene(a, ["ring/orange"])), a.render(cam))[1]
        rb = (b.arrange(_scene(b, ["ring/orange"])), b.render(cam))[1]
        assert np.array_equal(ra.rgb, rb.rgb)
