"""Segmenters: ``depth_tabletop`` against the renderer's ground truth (IoU), ``sim_ground_truth``,
the segmenter contract, and their config files."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from conftest import REPO
from objm.errors import DataError, ObjmError
from objm.method.cropping import paste_mask
from objm.registry import create_plugin
from objm.types import Crop
from objm_robots.perception import annotate

# The bound for depth_tabletop's masks, object by object, against the segmentation buffer.
# The depth image is exact in simulation, so a mask differs from the truth only at its edge:
# pixels the colour refinement gives to the wrong side, and an object's lowest millimetres
# that stand less than min_height (4 mm) above the plane. For the smallest objects here
# (about 15 pixels across at 240×180) one pixel of edge all round is ~25% of their area, so
# 0.7 per object still means "the right object, give or take its outline"; the mean over all
# objects, measured at 0.98-0.99, must stay above 0.9.
MIN_IOU, MIN_MEAN_IOU = 0.7, 0.9


@pytest.fixture(scope="module")
def scenes():
    """Goal and current images (with ground truth) of three 6-object scenes."""
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    env = PandaEnv(image_size=(240, 180), shadows=True)
    task = RearrangeTask(n_objects=6, setting="cross_instance", settle_s=0.3)
    out = []
    for index in range(3):
        ep = task.reset(env, seed=7, index=index)
        out.append((ep.goal, ep.goal_seg))
        out.append((ep.initial, task.object_seg(ep.initial.seg)))
    env.close()
    return out


@pytest.mark.slow
def test_depth_tabletop_masks_match_the_ground_truth(scenes):
    seg = create_plugin("segmenter", "depth_tabletop", min_area=30)
    ious = []
    for render, truth in scenes:
        masks = seg.masks(render.rgb, render.depth, render.camera)
        owner = annotate(masks, truth)
        assert -1 not in owner, "a segment covers no object (the robot, a shadow?)"
        assert len(set(owner)) == len(owner), "an object split into several segments"
        for j in np.unique(truth[truth >= 0]):
            gt = truth == j
            assert j in owner, f"object {j} ({gt.sum()} px) not segmented"
            m = masks[owner.index(int(j))]
            ious.append((m & gt).sum() / (m | gt).sum())
    assert min(ious) >= MIN_IOU, ious
    assert np.mean(ious) >= MIN_MEAN_IOU, np.mean(ious)


def test_depth_tabletop_refinement_does_not_hurt(scenes):
    plain = create_plugin("segmenter", "depth_tabletop", min_area=30, refine=False)
    refined = create_plugin("segmenter", "depth_tabletop", min_area=30)
    render, truth = scenes[0]
    for seg in (plain, refined):
        masks = seg.masks(render.rgb, render.depth, render.camera)
        assert len(masks) == len(np.unique(truth[truth >= 0]))
    union_plain = np.any(plain.masks(render.rgb, render.depth, render.camera), axis=0)
    union_refined = np.any(refined.masks(render.rgb, render.depth, render.camera), axis=0)
    gt = truth >= 0

    def iou(m):
        return (m & gt).sum() / (m | gt).sum()

    assert iou(union_refined) >= iou(union_plain) - 0.01


def test_depth_tabletop_crops_follow_the_contract(scenes):
    render, _ = scenes[1]
    seg = create_plugin("segmenter", "depth_tabletop")
    crops = seg.segment(render.rgb, render.depth, render.camera)
    assert crops and all(isinstance(c, Crop) for c in crops)
    assert len({c.key for c in crops}) == len(crops)
    assert all(c.key.startswith("depth_tabletop:") and c.label is None for c in crops)
    # Keys come from the image's content: the same image gives the same keys.
    assert [c.key for c in seg.segment(render.rgb, render.depth, render.camera)] == [c.key for c in crops]
    # Each crop says where it was cut: its mask put back at its box is the segmenter's mask.
    masks = seg.masks(render.rgb, render.depth, render.camera)
    assert [paste_mask(c, render.rgb.shape).tolist() for c in crops] == [m.tolist() for m in masks]
    for c in crops:
        x0, y0, x1, y1 = c.box
        assert np.array_equal(c.image, render.rgb[y0:y1, x0:x1])  # background=keep: the very pixels


def test_depth_tabletop_needs_depth_and_camera(scenes):
    render, _ = scenes[0]
    seg = create_plugin("segmenter", "depth_tabletop")
    with pytest.raises(DataError, match="needs a depth image and its camera"):
        seg.segment(render.rgb)


def test_sim_ground_truth_reads_the_segmentation_buffer(scenes):
    render, truth = scenes[0]
    seg = create_plugin("segmenter", "sim_ground_truth", min_area=1)
    masks = seg.masks(render.rgb, render.depth, render.camera, seg=truth)
    ids = [int(i) for i in np.unique(truth[truth >= 0])]
    assert len(masks) == len(ids)
    for m, j in zip(masks, ids):
        assert np.array_equal(m, truth == j)
    assert len(seg.masks(render.rgb, seg=truth, ignore=[ids[0]])) == len(ids) - 1
    crops = seg.segment(render.rgb, seg=truth)
    assert [c.area for c in crops] == [int(m.sum()) for m in masks]
    assert all(np.array_equal(paste_mask(c, render.rgb.shape), m) for c, m in zip(crops, masks))
    with pytest.raises(DataError, match="segmentation buffer"):
        seg.segment(render.rgb)


@pytest.mark.parametrize("path", sorted((REPO / "conf").glob("segmenter/*.yaml")) +
                         sorted((REPO / "conf").glob("robot/*.yaml")), ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_config_files_name_their_plugin_first_and_comment_every_key(path):
    text = path.read_text()
    data = yaml.safe_load(text)
    assert next(iter(data)) == "_name_" and data["_name_"] == path.stem
    for line in text.splitlines():
        if line and not line.startswith((" ", "#")) and not line.startswith("_name_"):
            assert " # " in line, f"{path.name}: key without a comment: {line}"
    kind = path.parent.name
    options = {k: v for k, v in data.items() if not k.startswith("_") and v != "${device}"}
    if path.stem == "uois":  # needs checkpoints the user downloads (test_uois checks its keys)
        with pytest.raises(ObjmError, match="needs the UOIS-Net-3D checkpoints"):
            create_plugin(kind, path.stem, **options)
        return
    plugin = create_plugin(kind, path.stem, **options)
    assert plugin is not None


@pytest.mark.parametrize("pair", [("cube/blue", "wooden_block/natural"),  # apart by height
                                  ("domino/red", "wooden_block/green")],  # same height: apart by colour
                         ids=["height", "colour"])
def test_depth_tabletop_separates_touching_objects(pair):
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask
    from objm_robots.world import Slot
    from objm_robots.world.scene import SceneSpec, place

    env = PandaEnv(image_size=(320, 240), shadows=False)
    task = RearrangeTask(n_objects=2)
    world = env.reset(task.catalogue, task.table)
    a, b = pair
    fa, fb = world.footprint(a), world.footprint(b)
    slots = [Slot(0.0, 0.0, 0.0, fa.half_extents), Slot(fa.half_extents[0] + fb.half_extents[0] + 0.001, 0.0, 0.0,
                                                        fb.half_extents)]
    spec = SceneSpec(objects=tuple(place(i, world.footprint(i), s, task.catalogue.instance(i).rpy, world.table)
                                   for i, s in zip(pair, slots)))
    bodies = world.arrange(spec)
    env.activate(list(bodies.values()))
    env.settle(0.3)
    render = env.observe()
    env.close()
    truth = np.full(render.seg.shape, -1)
    for j, iid in enumerate(pair):
        truth[render.seg == bodies[iid]] = j
    masks = create_plugin("segmenter", "depth_tabletop", min_area=30).masks(render.rgb, render.depth, render.camera)
    assert sorted(annotate(masks, truth)) == [0, 1]
    for m, j in zip(masks, annotate(masks, truth)):
        gt = truth == j
        assert (m & gt).sum() / (m | gt).sum() > 0.8
