"""objm.Matcher (objm.deploy.api): one goal/current pair — pairs, unmatched and skipped objects, S, the
one-line input checks, the lock around the model, the embedding cache; the stdlib client's PNGs; the
core's mask and camera readers."""

from __future__ import annotations

import json
import threading
import time

import cv2
import numpy as np
import pytest

import objm
from objm.deploy.api import Matcher
from objm.deploy.camera import NO_READING, PinholeCamera, read_camera, read_depth
from objm.deploy.client import encode_png
from objm.deploy.inputs import CropSettings, cut_crops
from objm.errors import ConfigError, DataError
from objm.io.images import ImageFileError, read_masks

H, W = 60, 100
RED, GREEN, BLUE, YELLOW, CYAN = (220, 30, 30), (30, 200, 40), (30, 40, 220), (230, 220, 30), (30, 210, 220)


def scene(colours: list[tuple[int, int, int]], shift: int = 0, size: int = 12) -> tuple[np.ndarray, list[np.ndarray]]:
    """Grey image, one ``size``² square per colour along a row; masks in that order."""
    rgb = np.full((H, W, 3), 100, np.uint8)
    masks = []
    for j, colour in enumerate(colours):
        mask = np.zeros((H, W), bool)
        x = 4 + 18 * j + shift
        mask[20:20 + size, x:x + size] = True
        rgb[mask] = colour
        masks.append(mask)
    return rgb, masks


@pytest.fixture(scope="module")
def colour_hist() -> Matcher:
    return objm.Matcher.from_config(["matcher=colour_hist"])


@pytest.mark.slow
def test_objm_exports_matcher_lazily_and_the_client_stays_light():
    import subprocess
    import sys

    code = ("import sys, objm, objm.deploy.client\n"
            "heavy = [m for m in ('objm.deploy.api', 'fastapi', 'uvicorn', 'hydra', 'torch') if m in sys.modules]\n"
            "objm.Matcher\n"
            "print(heavy, 'objm.deploy.api' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip() == "[] True", proc.stderr
    assert objm.Matcher is Matcher and "Matcher" in objm.__all__


def test_the_client_imports_only_the_standard_library():
    import ast
    import sys

    import objm.deploy.client as client

    tree = ast.parse(open(client.__file__, encoding="utf-8").read())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported and imported <= set(sys.stdlib_module_names), imported - set(sys.stdlib_module_names)


def test_pairs_follow_the_colours_and_scores_are_s(colour_hist):
    goal, goal_masks = scene([RED, BLUE, YELLOW])
    current, current_masks = scene([YELLOW, RED, BLUE], shift=3)
    result = colour_hist.match(goal, goal_masks, current, current_masks)
    assert [(p.goal, p.current) for p in result.pairs] == [(0, 1), (1, 2), (2, 0)]
    assert result.unmatched_goal == () and result.unmatched_current == () and result.skipped_goal == ()
    assert result.similarity.shape == (3, 3) and result.similarity.dtype == np.float32
    for p in result.pairs:  # a pair's score is its entry of S; the same colour gives the same histogram
        assert p.score == pytest.approx(float(result.similarity[p.goal, p.current])) == pytest.approx(1.0, abs=1e-6)
    assert result.similarity[0, 0] < 0.9  # red against yellow
    assert result.assignment == {0: 1, 1: 2, 2: 0}
    # crops cut with the folder dataset's settings: the box + 10 % of 12 px (1 px) on each side
    assert result.goal_crops[0].box == (3, 19, 17, 33) and result.goal_crops[0].image.shape == (14, 14, 3)
    assert result.areas_goal == (144, 144, 144)
    with pytest.raises(AttributeError):
        result.pairs = ()  # frozen


def test_an_extra_or_missing_object_stays_unmatched(colour_hist):
    goal, goal_masks = scene([RED, BLUE])
    current, current_masks = scene([BLUE, GREEN, RED])
    result = colour_hist.match(goal, goal_masks, current, current_masks)
    assert result.assignment == {0: 2, 1: 0} and result.unmatched_current == (1,)
    result = colour_hist.match(current, current_masks, goal, goal_masks)  # three goal objects, two current
    assert result.assignment == {0: 1, 2: 0} and result.unmatched_goal == (1,)


def test_threshold_leaves_a_poor_pair_unmatched():
    m = objm.Matcher.from_config(["matcher=colour_hist", "assigner.threshold=0.9"])
    goal, goal_masks = scene([RED, CYAN])
    current, current_masks = scene([RED, YELLOW])
    result = m.match(goal, goal_masks, current, current_masks)
    assert result.assignment == {0: 0}
    assert result.unmatched_goal == (1,) and result.unmatched_current == (1,)


def test_a_mask_under_min_area_is_skipped_not_matched(colour_hist):
    goal, goal_masks = scene([RED, BLUE])
    tiny = np.zeros((H, W), bool)
    tiny[50:57, 80:87] = True  # 49 px < dataset.min_area = 64
    goal[tiny] = GREEN
    current, current_masks = scene([BLUE, RED, GREEN])
    result = colour_hist.match(goal, goal_masks + [tiny], current, current_masks)
    assert result.skipped_goal == (2,) and result.goal_crops[2] is None and result.areas_goal[2] == 49
    assert np.isnan(result.similarity[2]).all() and not np.isnan(result.similarity[:2]).any()
    assert 2 in result.unmatched_goal and result.assignment == {0: 1, 1: 0}
    record = result.to_record()
    json.dumps(record, allow_nan=False)  # NaN is written as null
    assert record["similarity"][2] == [None, None, None] and record["objects"]["goal"][2]["skipped"] is True
    lower = objm.Matcher.from_config(["matcher=colour_hist", "dataset.min_area=40"])
    assert lower.match(goal, goal_masks + [tiny], current, current_masks).assignment == {0: 1, 1: 0, 2: 2}


def test_an_n_by_h_by_w_array_is_the_same_as_a_list(colour_hist):
    goal, goal_masks = scene([RED, BLUE, YELLOW])
    current, current_masks = scene([BLUE, YELLOW, RED], shift=2)
    listed = colour_hist.match(goal, goal_masks, current, current_masks)
    stacked = colour_hist.match(goal, np.stack(goal_masks), current, tuple(current_masks))
    assert listed == stacked


def test_nothing_on_one_side_matches_nothing(colour_hist):
    goal, goal_masks = scene([RED, BLUE])
    result = colour_hist.match(goal, goal_masks, goal, [])
    assert result.pairs == () and result.unmatched_goal == (0, 1) and result.similarity.shape == (2, 0)


GOAL, GOAL_MASKS = scene([RED, BLUE])


@pytest.mark.parametrize("args, message", [
    ((GOAL.astype(np.float64), GOAL_MASKS), r"^goal_rgb has dtype float64; expected uint8 RGB \(0–255\): scale"),
    ((GOAL[..., 0], GOAL_MASKS), r"^goal_rgb has shape \(60, 100\); expected H×W×3 RGB \(a greyscale image"),
    ((np.dstack([GOAL, GOAL[..., :1]]), GOAL_MASKS), r"drop an alpha channel with image\[\.\.\., :3\]"),
    ((GOAL.tolist(), GOAL_MASKS), r"^goal_rgb must be a numpy array \(H×W×3 uint8 RGB\), got list"),
    ((GOAL, GOAL_MASKS[0]), r"^goal_masks is one 60×100 array; pass a list of H×W masks or an N×H×W array"),
    ((GOAL, None), r"^goal_masks is missing: pass one H×W bool mask per object"),
    ((GOAL, [GOAL_MASKS[0][:30]]), r"^goal_masks\[0\] is 30×100 \(H×W\) but goal_rgb is 60×100: a mask must"),
    ((GOAL, [GOAL_MASKS[0], np.zeros((H, W), bool)]), r"^goal_masks\[1\] is empty \(no True pixel\): drop it"),
    ((GOAL, [GOAL_MASKS[0].astype(np.uint8)]), r"^goal_masks\[0\] has dtype uint8; expected bool: pass mask > 0"),
    ((GOAL, [GOAL_MASKS[0].tolist()]), r"^goal_masks\[0\] must be a numpy H×W bool array, got list"),
    ((GOAL, "masks/"), r"^goal_masks must be a list of H×W bool arrays or an N×H×W bool array, got str"),
])
def test_bad_inputs_are_one_line_errors_naming_the_argument(colour_hist, args, message):
    with pytest.raises(DataError, match=message) as info:
        colour_hist.match(*args, GOAL, GOAL_MASKS)
    assert "\n" not in str(info.value)


def test_bad_labels_and_current_side_errors(colour_hist):
    with pytest.raises(DataError, match=r"^current_masks\[0\] is 60×100 \(H×W\) but current_rgb is 30×100"):
        colour_hist.match(GOAL, GOAL_MASKS, GOAL[:30], GOAL_MASKS[:1])
    with pytest.raises(DataError, match=r"^labels must be a list of class names"):
        colour_hist.match(GOAL, GOAL_MASKS, GOAL, GOAL_MASKS, labels="mug,bowl")
    with pytest.raises(DataError, match=r"^labels names 'mug' twice; keep one"):
        colour_hist.match(GOAL, GOAL_MASKS, GOAL, GOAL_MASKS, labels=["mug", "bowl", "mug"])


class _Semantic:
    """A stand-in semantic matcher (SemanticMatcher capability): S = 1 where the crops' mean colour agrees."""

    extractor = object()

    def __init__(self) -> None:
        self.labels_seen: list[list[str]] = []

    def features(self, crops):
        return np.stack([c.image.reshape(-1, 3).mean(axis=0) for c in crops])

    def label_features(self, labels):
        return np.eye(len(labels))

    def similarity(self, source, target, labels):
        self.labels_seen.append(list(labels))
        return -np.abs(self.features(target)[:, None, :] - self.features(source)[None, :, :]).sum(axis=2)


def test_a_semantic_matcher_without_labels_says_to_pass_them():
    from objm.registry import create_plugin

    fake = _Semantic()
    m = Matcher(fake, create_plugin("assigner", "hungarian"), names={"matcher": "fake_semantic", "assigner": "h"})
    with pytest.raises(ConfigError, match=r"^matcher 'fake_semantic' compares objects through text labels and none "
                                          r"were given — pass labels \(objm match --labels mug,bowl, or a prompt "
                                          r"file\), use an open vocabulary \(matcher.labels=vocabulary\), "
                                          r"or use a visual matcher"):
        m.match(GOAL, GOAL_MASKS, GOAL, GOAL_MASKS)
    result = m.match(GOAL, GOAL_MASKS, GOAL, GOAL_MASKS, labels=["mug", "bowl"])
    assert result.labels == ("mug", "bowl") and fake.labels_seen == [["mug", "bowl"]]
    defaulted = Matcher(fake, create_plugin("assigner", "hungarian"), labels=["cup"])
    assert defaulted.match(GOAL, GOAL_MASKS, GOAL, GOAL_MASKS).labels == ("cup",)


class _Exclusive:
    """A matcher that records how many calls run inside it at once."""

    def __init__(self) -> None:
        self.active = self.most = 0
        self.guard = threading.Lock()

    def similarity(self, source, target, labels):
        with self.guard:
            self.active += 1
            self.most = max(self.most, self.active)
        time.sleep(0.01)
        with self.guard:
            self.active -= 1
        return np.eye(len(target), len(source))


def test_threads_never_run_two_forward_passes_into_one_model():
    from concurrent.futures import ThreadPoolExecutor

    from objm.registry import create_plugin

    model = _Exclusive()
    m = Matcher(model, create_plugin("assigner", "hungarian"))
    with ThreadPoolExecutor(8) as pool:
        results = list(pool.map(lambda _: m.match(GOAL, GOAL_MASKS, GOAL, GOAL_MASKS), range(24)))
    assert model.most == 1 and m.calls == 24
    assert all(r.assignment == {0: 0, 1: 1} for r in results)


def test_the_model_is_built_once_and_the_embedding_cache_serves_repeats():
    m = objm.Matcher.from_config(["matcher=visual", "matcher.extractor=colour_hist"])
    goal, goal_masks = scene([RED, BLUE, YELLOW])
    current, current_masks = scene([YELLOW, RED, BLUE], shift=5)
    first = m.match(goal, goal_masks, current, current_masks)
    before = m.stats()
    second = m.match(goal, goal_masks, current, current_masks)
    after = m.stats()
    assert first == second and first.assignment == {0: 1, 1: 2, 2: 0}
    assert after["crops_embedded"] == before["crops_embedded"]  # nothing embedded again …
    assert after["cache_hits"] == before["cache_hits"] + 6  # … all six crops served by the cache
    assert after["matches"] == 2


def test_crop_keys_are_unique_and_follow_the_pixels():
    rgb, masks = scene([RED, RED])
    crops = cut_crops("goal", rgb, masks, CropSettings())
    assert len({c.key for c in crops}) == 2 and crops[0].key.startswith("deploy:goal/0@")
    other = rgb.copy()
    other[masks[0]] = BLUE
    assert cut_crops("goal", other, masks, CropSettings())[0].key != crops[0].key


def test_config_errors_are_one_line():
    with pytest.raises(ConfigError, match="dataset cannot be chosen"):
        objm.Matcher.from_config(["dataset=sim"])
    with pytest.raises(ConfigError, match="colour_hist"):
        objm.Matcher.from_config(["matcher=colour_hst"])  # did you mean
    with pytest.raises(ConfigError, match=r"no segmenter is configured"):
        objm.Matcher.from_config(["matcher=colour_hist"]).segment(GOAL)


def test_describe_names_the_config(colour_hist):
    info = colour_hist.describe()
    assert info["names"] == {"matcher": "colour_hist", "assigner": "hungarian", "prompts": "template"}
    assert info["config"]["matcher"]["hue_bins"] == 30 and info["weights"] == "none"
    assert info["crops"] == {"padding": 0.1, "background": "keep", "square": False, "min_area": 64}
    json.dumps(info)


# ---------------------------------------------------------------------------- the client's PNGs
def test_the_stdlib_png_encoder_round_trips_through_opencv():
    rgb, masks = scene([RED, BLUE])
    rgb[0, 0] = (1, 2, 3)
    back = cv2.imdecode(np.frombuffer(encode_png(rgb), np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(back[:, :, ::-1], rgb)
    mask = cv2.imdecode(np.frombuffer(encode_png(masks[1]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) == {0, 255} and np.array_equal(mask > 0, masks[1])
    with pytest.raises(ValueError, match=r"shape \(60, 100, 3\) and dtype float32"):
        encode_png(rgb.astype(np.float32))


# ---------------------------------------------------------------------------- masks and cameras from files
def test_read_masks_from_a_folder_in_natural_order_and_from_a_label_image(tmp_path):
    _, masks = scene([RED, BLUE, GREEN])
    folder = tmp_path / "masks"
    folder.mkdir()
    for name, m in zip(("obj2", "obj10", "obj1"), masks):
        cv2.imwrite(str(folder / f"{name}.png"), m.astype(np.uint8) * 255)
    (folder / "notes.txt").write_text("not a mask")
    names, read = read_masks(folder)
    assert names == ["obj1", "obj2", "obj10"]
    assert [np.array_equal(a, b) for a, b in zip(read, [masks[2], masks[0], masks[1]])] == [True] * 3
    label = np.zeros((H, W), np.uint16)
    label[masks[0]], label[masks[1]] = 7, 300
    cv2.imwrite(str(tmp_path / "instances.png"), label)
    names, read = read_masks(tmp_path / "instances.png")
    assert names == ["7", "300"] and np.array_equal(read[1], masks[1])
    with pytest.raises(ImageFileError, match="no mask folder or instance-label image"):
        read_masks(tmp_path / "absent.png")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImageFileError, match="holds no .png file"):
        read_masks(tmp_path / "empty")
    cv2.imwrite(str(folder / "obj3.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(DataError, match=r"obj3.png is 10×10 but .*obj1.png is 100×60"):
        read_masks(folder)


def test_camera_file_and_depth(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_text("fx: 100.0\nfy: 200.0\ncx: 50\ncy: 25\nfar: 4.0\n")
    cam = read_camera(path)
    assert cam == PinholeCamera(fx=100.0, fy=200.0, cx=50.0, cy=25.0, far=4.0, depth_scale=0.001)
    # pixel (u=150, v=65) at 2 m: x = (150 - 50) / 100 * 2 = 2, y = (65 - 25) / 200 * 2 = 0.4
    depth = np.full((70, 160), 2.0)
    assert cam.point_cloud(depth)[65, 150].tolist() == pytest.approx([2.0, 0.4, 2.0])
    raw = np.full((70, 160), 1500, np.uint16)
    raw[0, 0], raw[0, 1] = 0, 4500  # no reading; beyond far
    cv2.imwrite(str(tmp_path / "depth.png"), raw)
    metres = read_depth(tmp_path / "depth.png", cam, (70, 160, 3))
    assert metres[5, 5] == pytest.approx(1.5) and metres[0, 0] >= NO_READING and metres[0, 1] >= NO_READING
    with pytest.raises(DataError, match=r"depth .* is 160×70 but its colour image is 100×60"):
        read_depth(tmp_path / "depth.png", cam, (60, 100, 3))
    cv2.imwrite(str(tmp_path / "depth8.png"), np.zeros((70, 160), np.uint8))
    with pytest.raises(DataError, match="must be a single-channel 16-bit PNG"):
        read_depth(tmp_path / "depth8.png", cam)
    (tmp_path / "bad.yaml").write_text("fx: 100\nfy: 100\ncx: 1\n")
    with pytest.raises(DataError, match=r"bad.yaml: cy must be a number, got None"):
        read_camera(tmp_path / "bad.yaml")
    (tmp_path / "dup.yaml").write_text("fx: 1\nfx: 2\nfy: 1\ncx: 0\ncy: 0\n")
    with pytest.raises(DataError, match="fx"):
        read_camera(tmp_path / "dup.yaml")
    (tmp_path / "k.yaml").write_text("K: [[10, 0, 5], [0, 20, 6], [0, 0, 1]]\n")
    assert read_camera(tmp_path / "k.yaml").K.tolist() == [[10, 0, 5], [0, 20, 6], [0, 0, 1]]
