"""The embedded ``sim`` dataset: problems, settings, determinism and the render cache."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pybullet_data
import pytest
import yaml

from objm.errors import ConfigError
from objm.types import MatchingProblem
from objm_datasets.sim import STATS, SimDataset

ROOT = Path(__file__).resolve().parents[2]
SMALL = dict(image_size=(128, 96), min_area=16, n_problems=3, n_way=4)


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))


def _crop_bytes(problem: MatchingProblem) -> list[tuple]:
    return [
        (c.key, c.label, c.instance, c.image.tobytes(), c.mask.tobytes(), c.image.shape)
        for c in problem.source + problem.target
    ]


def test_problem_shape_labels_and_masks():
    ds = SimDataset(**SMALL, cache=False)
    assert ds.classes == ds.catalogue.names and len(ds.classes) >= 10
    assert ds.problem_count() == ds.n_problems == 3
    problems = list(ds.problems(seed=0))
    assert [p.id for p in problems] == ["sim:000000", "sim:000001", "sim:000002"]
    for prob in problems:
        assert prob.labels == ds.classes and prob.match_by == "instance"
        keys = [c.key for c in prob.source + prob.target]
        assert len(set(keys)) == len(keys) and all(k.startswith("sim:") for k in keys)
        assert 1 <= len(prob.source) <= 4 and 1 <= len(prob.target) <= 4
        for crop in prob.source + prob.target:
            assert ds.catalogue.instance(crop.instance).label == crop.label
            assert crop.image.dtype == np.uint8 and crop.area >= 16


def test_crop_masks_are_the_segmentation_buffer():
    ds = SimDataset(**SMALL, cache=False, padding=0.0)
    src_spec, _ = ds.plan(1, seed=0)
    src_view, _ = ds.views(1, seed=0)
    prob = ds.problem(1, seed=0)
    # Independently: pose the bodies, render, and read pybullet's own body-id buffer.
    bodies = ds.world.arrange(src_spec.scene)
    raw = ds.world.render(src_spec.camera, src_spec.appearance.lighting)
    assert np.array_equal(raw.rgb, src_view.rgb)
    by_instance = {c.instance: c for c in prob.source}
    for j, iid in enumerate(src_view.instances):
        full = raw.seg == bodies[iid]
        assert np.array_equal(src_view.seg == j, full)
        if iid in by_instance:
            crop = by_instance[iid]
            rows, cols = np.nonzero(full)
            box = full[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
            assert np.array_equal(crop.mask, box)  # padding 0: the tight box
            assert np.array_equal(crop.image, raw.rgb[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1])
    # Depth and camera come along for pixel -> world.
    v, u = np.nonzero(src_view.seg == 0)
    pts = src_view.camera.pixel_to_world(u, v, src_view.depth[v, u])
    assert pts[:, 2].min() > -2e-3  # object pixels lie on or above the table top


def test_same_and_cross_instance_settings():
    same_ds = SimDataset(setting="same_instance", difficulty="easy", **SMALL, cache=False)
    same = same_ds.problem(0, seed=1)
    assert same.match_by == "instance"
    src, tgt = same_ds.plan(0, seed=1)
    assert sorted(src.scene.instances) == sorted(tgt.scene.instances)
    assert {c.instance for c in same.target} <= set(src.scene.instances)
    cross_ds = SimDataset(setting="cross_instance", difficulty="easy", **SMALL, cache=False)
    for i in range(2):
        src, tgt = cross_ds.plan(i, seed=1)
        by_label_src = {iid.split("/")[0]: iid for iid in src.scene.instances}
        by_label_tgt = {iid.split("/")[0]: iid for iid in tgt.scene.instances}
        assert by_label_src.keys() == by_label_tgt.keys()  # same classes on both sides
        assert all(by_label_src[k] != by_label_tgt[k] for k in by_label_src)  # twins differ
        prob = cross_ds.problem(i, seed=1)
        assert prob.match_by == "label"
        for crop in prob.source + prob.target:
            assert crop.label == crop.instance.split("/")[0]
        assert not {c.instance for c in prob.source} & {c.instance for c in prob.target}


def test_difficulties_change_what_they_promise():
    plans = {d: SimDataset(difficulty=d, **SMALL, cache=False).plan(2, seed=4) for d in ("easy", "medium", "hard", "hardest")}

    def poses(side):
        return sorted((o.instance, o.position) for o in side.scene.objects)

    def azimuth(side):
        eye, tgt = np.array(side.camera.eye), np.array(side.camera.target)
        return np.degrees(np.arctan2(*(tgt - eye)[1::-1])) % 360

    for d in ("easy", "medium"):
        src, tgt = plans[d]
        assert poses(src) == poses(tgt) and src.appearance == tgt.appearance
    gap = lambda s, t: abs((azimuth(s) - azimuth(t) + 180) % 360 - 180)  # noqa: E731
    assert gap(*plans["easy"]) == pytest.approx(20, abs=1e-6)
    assert gap(*plans["medium"]) > 165
    src, tgt = plans["hard"]
    assert poses(src) != poses(tgt) and src.appearance == tgt.appearance
    src_h, tgt_h = plans["hardest"]
    assert poses(src_h) != poses(tgt_h) and src_h.appearance != tgt_h.appearance
    assert tgt_h.appearance.background != src_h.appearance.background
    assert tgt_h.appearance.lighting != src_h.appearance.lighting
    # Paired levels: the same objects everywhere; hardest is hard with another look.
    assert poses(plans["hard"][1]) == poses(tgt_h) and plans["hard"][1].camera == tgt_h.camera
    assert sorted(plans["easy"][0].scene.instances) == sorted(src_h.scene.instances)


def test_deterministic_by_seed_and_independent_of_order():
    a = SimDataset(**SMALL, difficulty="hardest", cache=False)
    b = SimDataset(**SMALL, difficulty="hardest", cache=False)
    seq = list(a.problems(seed=11))
    alone = b.problem(2, seed=11)  # generated alone, in a fresh world, before 0 and 1
    assert _crop_bytes(alone) == _crop_bytes(seq[2])
    assert [_crop_bytes(p) for p in b.problems(seed=11)] == [_crop_bytes(p) for p in seq]
    other = a.problem(2, seed=12)
    assert _crop_bytes(other) != _crop_bytes(seq[2])


def test_start_and_skip_do_not_render():
    ds = SimDataset(**SMALL)
    ids = [p.id for p in ds.problems(seed=0, start=1, skip={"sim:000002"})]
    assert ids == ["sim:000001"]
    assert ds.renders == 2  # one problem, two images


def test_second_pass_renders_nothing():
    first = SimDataset(**SMALL)
    before = STATS.renders
    out1 = [_crop_bytes(p) for p in first.problems(seed=5)]
    assert first.renders == 6 and STATS.renders - before == 6
    second = SimDataset(**SMALL)
    out2 = [_crop_bytes(p) for p in second.problems(seed=5)]
    assert second.renders == 0 and second.cache_hits == 6
    assert out1 == out2
    cache_files = list(Path(os.environ["OBJM_CACHE_DIR"], "sim", "renders").rglob("*.npz"))
    assert len(cache_files) == 6
    # Another crop padding reuses the renders but makes other crops (other keys).
    third = SimDataset(**{**SMALL, "padding": 0.3})
    p3 = third.problem(0, seed=5)
    assert third.renders == 0
    assert {c.key for c in p3.source}.isdisjoint(c[0] for c in out1[0])


def test_user_catalogue_class_is_used(tmp_path):
    mesh = Path(pybullet_data.getDataPath()) / "cube.obj"
    (tmp_path / "extra.yaml").write_text(
        "version: 1\nclasses:\n  crate:\n    instances:\n"
        f"      teal: {{asset: {os.path.relpath(mesh, tmp_path)}, colour: teal, rgba: [0.1, 0.6, 0.6],"
        " texture: none, scale: 0.06}\n"
        f"      grey: {{asset: {os.path.relpath(mesh, tmp_path)}, colour: grey, rgba: [0.5, 0.5, 0.5],"
        " texture: none, scale: 0.05}\n"
    )
    ds = SimDataset(catalogue=str(tmp_path / "extra.yaml"), **{**SMALL, "n_way": 13}, cache=False)
    assert len(ds.classes) == 13 and ds.classes[-1] == "crate"
    prob = ds.problem(0, seed=0)
    assert "crate" in {c.label for c in prob.source + prob.target}
    with pytest.raises(ConfigError, match="n_way<=13"):
        SimDataset(catalogue=str(tmp_path / "extra.yaml"), n_way=14)


def test_config_errors():
    k = len(SimDataset().classes)
    with pytest.raises(ConfigError) as exc:
        SimDataset(n_way=25)
    assert str(exc.value) == f"n_way=25 but dataset 'sim' has {k} classes; use n_way<={k}"
    with pytest.raises(ConfigError, match="same_instance, cross_instance"):
        SimDataset(setting="twins")
    with pytest.raises(ConfigError, match="easy, medium, hard, hardest"):
        SimDataset(difficulty="extreme")
    with pytest.raises(ConfigError, match="image_size"):
        SimDataset(image_size=(320,))


def test_cross_instance_needs_twins(tmp_path):
    (tmp_path / "single.yaml").write_text(
        "version: 1\nclasses:\n  ball:\n    instances:\n      a: {asset: pybullet_data:sphere_small.urdf}\n"
    )
    with pytest.raises(ConfigError, match="ball"):
        SimDataset(setting="cross_instance", catalogue=str(tmp_path / "single.yaml"))


def test_config_file_lists_every_constructor_argument():
    import inspect

    cfg = yaml.safe_load((ROOT / "conf" / "dataset" / "sim.yaml").read_text())
    assert next(iter(cfg)) == "_name_" and cfg["_name_"] == "sim"
    params = [n for n in inspect.signature(SimDataset).parameters if n != "device"]
    assert [k for k in cfg if not k.startswith("_")] == params
    assert cfg["n_way"] == "${n_way}" and cfg["n_problems"] == "${n_problems}"
    text = (ROOT / "conf" / "dataset" / "sim.yaml").read_text().splitlines()
    assert all("#" in line for line in text[1:] if line.strip())  # one comment per key
    SimDataset(**{k: v for k, v in cfg.items() if not k.startswith("_") and k not in ("n_way", "n_problems")}, device="cpu")
