"""The `apc` dataset on a small benchmark written in the published "Shelf & Tote" format.

The fixture follows apc_format.py exactly: scene folders below office/… and
warehouse/…, cam.info.txt as the toolbox writes it (tab-separated %15.8e matrices,
one camera pose per frame), frame-NNNNNN.color.png, 16-bit bit-rotated depth and the
segm/frame-NNNNNN.segm.png label image (pixel = 6 × object id). Shelf scenes have 15
views on the 3×5 snake grid of the toolbox's sample scene; tote scenes 18 views in six
sweeps of three, as in its tote calibration.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from apc_fixture import shelf_poses, tote_poses, write_cam_info
from conftest import read_jsonl
from objm.errors import ConfigError, DataError
from objm.types import MatchingProblem, ProblemFailure
from objm_datasets.apc import ApcDataset
from objm_datasets.apc.format import (
    APC_OBJECTS, decode_depth, encode_depth, find_scenes, parse_cam_info, read_depth,
)

H, W = 96, 128
SIZE = 20  # object squares: 400 px, above the default min_area of 200

# ---------------------------------------------------------------- fixture writer
# Objects per scene, as listed in cam.info.txt (t1 repeats a name: two instances).
SCENES = {
    "office/test/shelf/scene-0001": ("shelf", "A", ["crayola_24_ct", "expo_dry_erase_board_eraser",
                                                    "kleenex_tissue_box"]),
    "office/test/shelf/scene-0002": ("shelf", "B", ["crayola_24_ct", "dove_beauty_bar", "rawlings_baseball"]),
    "warehouse/competition/shelf/scene-0003": ("shelf", "C", ["rawlings_baseball"]),
    "warehouse/competition/shelf/scene-0004": ("shelf", "D", ["rawlings_baseball"]),
    "office/test/tote/scene-0001": ("tote", None, ["crayola_24_ct", "hanes_tube_socks", "jane_eyre_dvd",
                                                   "hanes_tube_socks"]),
    "office/test/tote/scene-0002": ("tote", None, ["hanes_tube_socks"]),
    "warehouse/competition/tote/scene-0003": ("tote", None, ["rawlings_baseball"]),
    # Not benchmark scenes: an empty bin (background) is skipped.
    "office/empty/shelf/scene-A": ("shelf", "A", []),
}
S1, S2, S3, S4 = ("office/test/shelf/scene-0001", "office/test/shelf/scene-0002",
                  "warehouse/competition/shelf/scene-0003", "warehouse/competition/shelf/scene-0004")
T1, T2, T3 = "office/test/tote/scene-0001", "office/test/tote/scene-0002", "warehouse/competition/tote/scene-0003"


def colour(obj: str) -> tuple[int, int, int]:
    i = APC_OBJECTS.index(obj)
    return (40 + (i * 53) % 200, 40 + (i * 97) % 200, 40 + (i * 29) % 200)


def _visible(scene: str, obj: str, frame: int) -> tuple[bool, int]:
    """(in view?, square side) — the fixture's occlusions."""
    if scene == S2 and frame == 14:
        return False, 0  # s2's last view shows nothing
    if scene == S1 and frame == 3 and obj == "kleenex_tissue_box":
        return True, 10  # 100 px: below min_area, so absent from that frame
    return True, SIZE


def build_benchmark(root: Path) -> Path:
    for sid, (env, bin_id, objects) in SCENES.items():
        folder = root / sid
        (folder / "segm").mkdir(parents=True)
        (folder / "raw").mkdir()
        poses = shelf_poses() if env == "shelf" else tote_poses()
        write_cam_info(folder, env, bin_id, objects, poses)
        distinct = list(dict.fromkeys(objects))
        for f in range(len(poses)):
            rgb = np.full((H, W, 3), 90, np.uint8)
            segm = np.zeros((H, W), np.uint8)
            depth = np.full((H, W), 0.8)
            for j, obj in enumerate(distinct):
                shown, side = _visible(sid, obj, f)
                if not shown:
                    continue
                y, x = 10 + 25 * (j % 3), 10 + 30 * j + (f % 5)
                rgb[y:y + side, x:x + side] = colour(obj)
                segm[y:y + side, x:x + side] = 6 * (APC_OBJECTS.index(obj) + 1)
                depth[y:y + side, x:x + side] = 0.7
            cv2.imwrite(str(folder / f"frame-{f:06d}.color.png"), rgb[:, :, ::-1])
            cv2.imwrite(str(folder / f"frame-{f:06d}.depth.png"), encode_depth(depth))
            cv2.imwrite(str(folder / "raw" / f"frame-{f:06d}.depth.png"), encode_depth(depth))
            cv2.imwrite(str(folder / "segm" / f"frame-{f:06d}.segm.png"), segm)
    return root


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return build_benchmark(tmp_path_factory.mktemp("apc") / "benchmark")


def pair_set(ds: ApcDataset) -> set:
    return {(c.first, c.second, c.frames) for c in ds.candidates}


# ---------------------------------------------------------------- format
def test_cam_info_and_depth_read_as_published(bench):
    info = parse_cam_info(bench / S1 / "cam.info.txt")
    assert (info.environment, info.bin_id) == ("shelf", "A")
    assert info.objects == ("crayola_24_ct", "expo_dry_erase_board_eraser", "kleenex_tissue_box")
    assert sorted(info.poses) == list(range(15))
    np.testing.assert_allclose(info.poses[0], shelf_poses()[0], atol=1e-6)
    tote = parse_cam_info(bench / T1 / "cam.info.txt")
    assert tote.environment == "tote" and tote.bin_id is None and len(tote.poses) == 18
    assert tote.objects.count("hanes_tube_socks") == 2  # a repeated name: two instances
    # readDepth.m: bitor(bitshift(d,13), bitshift(d,-3)) / 10000 metres.
    stored = cv2.imread(str(bench / S1 / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
    assert stored.dtype == np.uint16 and stored[0, 0] == ((8000 << 3) | (8000 >> 13)) & 0xFFFF
    assert read_depth(bench / S1 / "frame-000000.depth.png")[0, 0] == pytest.approx(0.8)
    np.testing.assert_allclose(decode_depth(encode_depth(np.array([[0.0, 1.2345, 6.5]]))), [[0.0, 1.2345, 6.5]],
                               atol=1e-4)


def test_scenes_found_and_empty_bins_skipped(bench):
    scenes = find_scenes(bench)
    assert [s.id for s in scenes] == sorted([S1, S2, S3, S4, T1, T2, T3])
    by_id = {s.id: s for s in scenes}
    assert by_id[T1].objects == ("crayola_24_ct", "hanes_tube_socks", "jane_eyre_dvd")  # instances share a label
    assert (by_id[S3].location, by_id[S1].location) == ("warehouse", "office")
    assert len(by_id[S1].frames) == 15 and len(by_id[T1].frames) == 18


# ---------------------------------------------------------------- the four settings
def test_easy_pairs_are_the_close_views_of_each_multi_object_scene(bench):
    ds = ApcDataset(root=bench, difficulty="easy", n_problems=1000)
    # The 3×5 grid's 22 neighbour pairs, from (row, column) of the snake sweep.
    cell = {k: (k // 5, k % 5 if (k // 5) % 2 == 0 else 4 - k % 5) for k in range(15)}
    grid = {(i, j) for i in range(15) for j in range(i + 1, 15)
            if abs(cell[i][0] - cell[j][0]) + abs(cell[i][1] - cell[j][1]) == 1}
    assert len(grid) == 22
    sweeps = {(3 * g + k, 3 * g + k + 1) for g in range(6) for k in range(2)}  # the tote: along each sweep
    expected = ({(S1, S1, p) for p in grid}
                | {(S2, S2, p) for p in grid if 14 not in p}  # s2's view 14 shows no object
                | {(T1, T1, p) for p in sweeps})
    assert pair_set(ds) == expected
    assert ds.n_problems == len(expected) == 22 + 20 + 12
    # Single-object scenes (s3, s4, t2, t3) give no pair.


def test_medium_pairs_are_the_diagonally_opposite_views(bench):
    ds = ApcDataset(root=bench, difficulty="medium", n_problems=1000)
    # Shelf: the grid's two diagonals, corner to corner; tote: the farthest sweeps' opposite ends.
    assert pair_set(ds) == {(S1, S1, (0, 14)), (S1, S1, (4, 10)), (S2, S2, (4, 10)),
                            (T1, T1, (0, 11)), (T1, T1, (2, 9))}


def test_hard_pairs_are_different_scenes_of_one_setting_sharing_an_object(bench):
    ds = ApcDataset(root=bench, difficulty="hard", n_problems=1000)
    # s3–s4 share the baseball but both hold a single object: removed.
    assert pair_set(ds) == {(S1, S2, None), (S2, S3, None), (S2, S4, None), (T1, T2, None)}


def test_hardest_pairs_are_shelf_against_tote(bench):
    ds = ApcDataset(root=bench, difficulty="hardest", n_problems=1000)
    # s3/s4 vs t3 share the baseball but are single-object on both sides: removed.
    assert pair_set(ds) == {(S1, T1, None), (S2, T1, None), (S2, T3, None)}


@pytest.mark.parametrize("difficulty", ["easy", "medium", "hard", "hardest"])
def test_every_problem_follows_its_rules(bench, difficulty):
    ds = ApcDataset(root=bench, difficulty=difficulty, n_problems=1000)
    envs = {sid: env for sid, (env, _, _) in SCENES.items()}
    for p in ds.problems(seed=3):
        assert isinstance(p, MatchingProblem) and p.match_by == "instance" and p.labels == list(APC_OBJECTS)
        src, tgt = p.meta["source"], p.meta["target"]
        same_scene = src["scene"] == tgt["scene"]
        assert same_scene == (difficulty in ("easy", "medium"))
        if difficulty == "hard":
            assert envs[src["scene"]] == envs[tgt["scene"]]
        if difficulty == "hardest":
            assert {src["environment"], tgt["environment"]} == {"shelf", "tote"}
        # At least one valid match: an object visible in both images.
        common = {c.instance for c in p.source} & {c.instance for c in p.target}
        assert common and sorted(common) == p.meta["common_objects"]
        # No crop is shared by source and target.
        assert not {c.key for c in p.source} & {c.key for c in p.target}
        if same_scene:
            assert src["frame"] != tgt["frame"]
            assert p.meta["view_angle_deg"] <= 25.0 if difficulty == "easy" else p.meta["camera_distance_m"] > 0.3


def test_sampling_is_deterministic_by_seed_and_caps_n_problems(bench):
    a = ApcDataset(root=bench, difficulty="hard", n_problems=3)
    b = ApcDataset(root=bench, difficulty="hard", n_problems=3, cache=False)
    assert a.n_problems == 3 and len(a.candidates) == 4

    def view(ds, seed):
        return [(p.id, p.meta["source"], p.meta["target"], [c.key for c in p.source], [c.key for c in p.target])
                for p in ds.problems(seed)]

    assert view(a, 7) == view(b, 7)
    assert view(a, 7) != view(a, 8)
    # Problem i depends only on (seed, i, config): drawing more keeps the first ones.
    more = ApcDataset(root=bench, difficulty="hard", n_problems=10)
    assert more.n_problems == 4 and view(more, 7)[:3] == view(a, 7)
    assert a.problem(2, 7).meta == more.problem(2, 7).meta
    skipped = [p.id for p in a.problems(7, skip={"apc:hard/000001"})]
    assert skipped == ["apc:hard/000000", "apc:hard/000002"]


def test_crops_match_the_masks(bench):
    ds = ApcDataset(root=bench, difficulty="easy", n_problems=1000)
    seen_frame3 = False
    for p in ds.problems(0):
        for side, crops in (("source", p.source), ("target", p.target)):
            scene, frame = p.meta[side]["scene"], p.meta[side]["frame"]
            segm = cv2.imread(str(bench / scene / "segm" / f"frame-{frame:06d}.segm.png"), cv2.IMREAD_UNCHANGED)
            for c in crops:
                assert c.label == c.instance and c.key == f"apc:{scene}/frame-{frame:06d}/{c.label}"
                assert c.area == int((segm == 6 * (APC_OBJECTS.index(c.label) + 1)).sum()) == SIZE * SIZE
                assert (c.image[c.mask] == colour(c.label)).all()
            if scene == S1 and frame == 3:
                seen_frame3 = True
                assert "kleenex_tissue_box" not in [c.label for c in crops]  # 100 px < min_area
    assert seen_frame3


def test_a_subset_of_classes_and_crop_settings(bench):
    ds = ApcDataset(root=bench, difficulty="hard", n_problems=10, classes=["crayola_24_ct", "hanes_tube_socks"],
                    padding=0.0, background=[0, 0, 0])
    # With only crayola left, s1 and s2 hold a single object each: their pair goes.
    assert pair_set(ds) == {(T1, T2, None)}
    p = ds.problem(0, 0)
    assert {c.label for c in p.source + p.target} <= {"crayola_24_ct", "hanes_tube_socks"}
    assert p.source and all(c.image.shape[:2] == (SIZE, SIZE) and c.key.endswith("|pad=0,bg=0-0-0")
                            for c in p.source + p.target)


# ---------------------------------------------------------------- bad input
def test_missing_root_names_the_fetch_command(tmp_path):
    with pytest.raises(DataError, match=r"run: objm data fetch apc --root .*nowhere"):
        ApcDataset(root=tmp_path / "nowhere")
    with pytest.raises(DataError, match="no APC 'Shelf & Tote' scenes.*objm data fetch apc"):
        ApcDataset(root=tmp_path)


def test_bad_options_and_files_are_one_line_errors(bench, tmp_path):
    with pytest.raises(ConfigError, match="difficulty='harder'.*easy, medium, hard, hardest"):
        ApcDataset(root=bench, difficulty="harder")
    with pytest.raises(ConfigError, match="'crayola_24' is not an APC 2016 object.*crayola_24_ct"):
        ApcDataset(root=bench, classes=["crayola_24"])
    scene = tmp_path / "b" / "office/test/shelf/scene-0009"
    scene.mkdir(parents=True)
    write_cam_info(scene, "shelf", "A", ["crayola_24_ct", "kleenex_tisue_box"], shelf_poses())
    with pytest.raises(DataError) as err:
        ApcDataset(root=tmp_path / "b")
    assert "cam.info.txt: unknown APC object 'kleenex_tisue_box'" in str(err.value)
    assert "kleenex_tissue_box" in str(err.value) and "\n" not in str(err.value)
    (scene / "cam.info.txt").write_text("# Environment: shelves\n")
    with pytest.raises(DataError, match=r"cam.info.txt: environment 'shelves'; expected"):
        ApcDataset(root=tmp_path / "b")
    write_cam_info(scene, "shelf", "A", ["crayola_24_ct"], shelf_poses())
    text = (scene / "cam.info.txt").read_text().replace("1.15000000e+00", "1.15x", 1)
    (scene / "cam.info.txt").write_text(text)
    with pytest.raises(DataError, match=r"cam.info.txt:\d+: cannot read"):
        ApcDataset(root=tmp_path / "b")


@pytest.fixture
def broken_bench(tmp_path) -> Path:
    root = build_benchmark(tmp_path / "benchmark")
    (root / S1 / "frame-000003.color.png").unlink()  # a missing image
    (root / S1 / "segm" / "frame-000007.segm.png").write_bytes(b"not a png")  # an unreadable mask
    return root


def test_missing_or_unreadable_images_become_problem_failures(broken_bench):
    ds = ApcDataset(root=broken_bench, difficulty="easy", n_problems=1000)
    assert ds.stats()["unreadable_mask_frames"] == 1
    out = list(ds.problems(0))
    failures = [p for p in out if isinstance(p, ProblemFailure)]
    paths = {Path(f.path).name for f in failures}
    assert paths == {"frame-000003.color.png", "frame-000007.segm.png"}
    # On s1's grid, frame 3 (an edge view) has 3 neighbours, frame 7 (the centre row) 4.
    assert len(failures) == 3 + 4 and len(out) == ds.n_problems == 54
    assert all("missing image" in f.reason or "cannot decode" in f.reason for f in failures)


# ---------------------------------------------------------------- end to end
@pytest.mark.slow
@pytest.mark.parametrize("difficulty", ["easy", "medium", "hard", "hardest"])
def test_objm_run_on_each_difficulty(cli, bench, tmp_path, difficulty):
    run_dir = tmp_path / "run"
    code, out, err = cli("run", "matcher=colour_hist", "dataset=apc", f"dataset.root={bench}",
                         f"dataset.difficulty={difficulty}", "n_problems=6", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    results = json.loads((run_dir / "results.json").read_text())
    records = read_jsonl(run_dir / "problems.jsonl")
    n = {"easy": 6, "medium": 5, "hard": 4, "hardest": 3}[difficulty]
    assert results["n_problems"] == len(records) == n and results["setting"] == difficulty
    assert results["dataset_stats"]["scenes"] == 7
    for r in records:
        assert r["match_by"] == "instance" and r["valid"] >= 1 and r["meta"]["difficulty"] == difficulty
        assert not set(r["source"]) & set(r["target"])
        assert r["source_labels"] == r["source_instances"]
        same = r["meta"]["source"]["scene"] == r["meta"]["target"]["scene"]
        assert same == (difficulty in ("easy", "medium"))
    # The table shows the sources the problems really held, not the n_way knob (unused here).
    sizes = sorted(len(r["source"]) for r in records)
    assert results["sources_per_problem"] == [sizes[0], sizes[-1]]
    shown = str(sizes[0]) if sizes[0] == sizes[-1] else f"{sizes[0]}–{sizes[-1]}"
    assert f"│ {shown} " in out


@pytest.mark.slow
def test_objm_run_records_failures_and_aborts_above_the_rate(cli, broken_bench, tmp_path):
    run_dir = tmp_path / "run"
    code, _, err = cli("run", "matcher=colour_hist", "dataset=apc", f"dataset.root={broken_bench}",
                       "n_problems=1000", "max_failure_rate=0.5", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    results = json.loads((run_dir / "results.json").read_text())
    failures = read_jsonl(run_dir / "failures.jsonl")
    assert results["failures"] == len(failures) == 7 and results["n_problems"] == 54 - 7
    assert {Path(f["path"]).name for f in failures} == {"frame-000003.color.png", "frame-000007.segm.png"}
    code, _, err = cli("run", "matcher=colour_hist", "dataset=apc", f"dataset.root={broken_bench}",
                       "n_problems=1000", "max_failure_rate=0.01", f"hydra.run.dir={tmp_path / 'run2'}")
    assert code != 0 and "max_failure_rate" in err


def test_objm_run_without_data_says_how_to_fetch_it(cli, tmp_path):
    code, _, err = cli("run", "dataset=apc", f"dataset.root={tmp_path / 'absent'}",
                       f"hydra.run.dir={tmp_path / 'run'}")
    assert code != 0 and f"objm data fetch apc --root {tmp_path / 'absent'}" in err


def test_objm_data_fetch_apc_downloads_and_extracts_the_archive(cli, tmp_path):
    import zipfile

    from http_fixture import LocalServer

    served = tmp_path / "served"
    served.mkdir()
    source = build_benchmark(tmp_path / "src" / "benchmark")
    with zipfile.ZipFile(served / "benchmark.zip", "w") as zf:  # the archive's members start with benchmark/
        for path in sorted(source.rglob("*")):
            if path.is_file() and "scene-0001" in str(path):
                zf.write(path, path.relative_to(source.parent).as_posix())
    root = tmp_path / "data"
    with LocalServer(served) as server:
        code, out, err = cli("data", "fetch", "apc", "--root", str(root), f"url={server.url}/benchmark.zip",
                             "progress=false")
    assert code == 0, err
    assert "scenes: 2" in out and f"apc data ready in {root}" in out
    assert not (root / "benchmark.zip").exists()  # extracted, then removed
    ds = ApcDataset(root=root, difficulty="hardest")
    assert pair_set(ds) == {(S1, T1, None)}  # scene names start at the location, below any folder


def test_config_names_the_39_objects_and_descriptions_cover_them():
    import yaml

    from objm.paths import config_dir
    from objm_datasets.apc import DESCRIPTIONS_FILE

    assert yaml.safe_load((config_dir() / "dataset" / "apc.yaml").read_text())["classes"] == list(APC_OBJECTS)
    descriptions = yaml.safe_load(DESCRIPTIONS_FILE.read_text())
    assert list(descriptions) == list(APC_OBJECTS) and len(APC_OBJECTS) == 39
    assert all(isinstance(d, list) and d and all(isinstance(t, str) and t for t in d) for d in descriptions.values())


def test_labelled_crops_walk_every_visible_object_of_every_frame_once(bench):
    ds = ApcDataset(root=bench, difficulty="easy", n_problems=1000)
    crops = list(ds.labelled_crops(0))
    assert all(not isinstance(c, ProblemFailure) for c in crops)
    keys = [c.key for c in crops]
    assert len(keys) == len(set(keys))  # each (scene, frame, object) once
    expected = sum(len(objs) for scene in ds._visible.values() for objs in scene.values())
    assert len(crops) == expected
    # The same crops the problems are made of: every crop of a problem is among them.
    problem = next(p for p in ds.problems(0) if not isinstance(p, ProblemFailure))
    by_key = {c.key: c for c in crops}
    for crop in (*problem.source, *problem.target):
        assert np.array_equal(by_key[crop.key].image, crop.image) and by_key[crop.key].label == crop.label
