"""The `folder` dataset: a lab's own goal/current pairs in the documented folder format."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from conftest import read_jsonl
from folder_fixture import COLOURS, build_folder
from objm.errors import ConfigError, DataError
from objm.types import MatchingProblem, ProblemFailure
from objm_datasets.folder import FolderDataset


@pytest.fixture
def pairs_root(tmp_path) -> Path:
    return build_folder(tmp_path / "robot")


def test_one_problem_per_pair_with_its_match_rule(pairs_root):
    ds = FolderDataset(root=pairs_root)
    assert ds.n_problems == 2 and ds.classes == ["banana", "bowl", "mug"]
    same, cross = list(ds.problems(seed=0))
    assert isinstance(same, MatchingProblem) and same.match_by == "instance"
    assert same.id == "folder:0000/current_01->goal_01"
    assert same.meta == {"source": {"scene": "current_01"}, "target": {"scene": "goal_01"}, "pair": 1}
    assert sorted(c.instance for c in same.source) == sorted(c.instance for c in same.target) == [
        "banana_1", "bowl_blue", "mug_red"]
    assert cross.match_by == "label"
    # The hidden banana (no mask pixels) is left out; the twins share labels, not instances.
    assert sorted(c.label for c in cross.source) == sorted(c.label for c in cross.target) == ["bowl", "mug"]
    assert not {c.instance for c in cross.source} & {c.instance for c in cross.target}
    for p in (same, cross):
        assert not {c.key for c in p.source} & {c.key for c in p.target}
        for c in p.source + p.target:
            assert c.area == 144 and (c.image[c.mask] == COLOURS[c.instance]).all()


def test_seed_shuffles_crop_order_deterministically(pairs_root):
    ds = FolderDataset(root=pairs_root)

    def order(seed):
        return [[c.key for c in p.source] + [c.key for c in p.target] for p in ds.problems(seed)]

    assert order(1) == order(1) == [[c.key for c in p.source] + [c.key for c in p.target]
                                    for p in FolderDataset(root=pairs_root).problems(1)]
    assert len({json.dumps(order(s)) for s in range(6)}) > 1
    assert [p.id for p in ds.problems(0, skip={"folder:0000/current_01->goal_01"})] == [
        "folder:0001/twins_current_01->twins_goal_01"]


def test_csv_pairs_global_match_by_and_cap(pairs_root):
    (pairs_root / "pairs.yaml").unlink()
    (pairs_root / "pairs.csv").write_text("source,target,match_by\ncurrent_01,goal_01,\n"
                                          "twins_current_01,twins_goal_01,label\ngoal_01,current_01,\n")
    ds = FolderDataset(root=pairs_root, match_by="label", n_problems=2, classes=["mug", "bowl", "banana", "cup"])
    assert ds.n_problems == 2 and ds.classes == ["mug", "bowl", "banana", "cup"]
    assert [p.match_by for p in ds.pairs] == ["label", "label", "label"]
    assert [p.id for p in ds.problems(0)] == ["folder:0000/current_01->goal_01",
                                              "folder:0001/twins_current_01->twins_goal_01"]


def _error(root: Path | None, **kw) -> str:
    with pytest.raises(DataError) as err:
        FolderDataset(root=root, **kw)
    text = str(err.value)
    assert "\n" not in text
    return text


def test_malformed_folders_are_one_line_errors(pairs_root, tmp_path):
    assert "root" in _error(tmp_path / "nowhere") and "does not exist" in _error(tmp_path / "nowhere")
    assert "needs a root folder" in _error(None)
    with pytest.raises(ConfigError, match="match_by='class' must be one of: label, instance"):
        FolderDataset(root=pairs_root, match_by="class")
    pairs = pairs_root / "pairs.yaml"
    text = pairs.read_text()
    pairs.write_text(text.replace("match_by: label", "match_by: class"))
    assert "pair 2: match_by 'class' must be one of" in _error(pairs_root)
    pairs.write_text(text)
    assert "not in classes" in _error(pairs_root, classes=["mug", "bowl"])  # banana is unknown
    masks = pairs_root / "scenes" / "goal_01" / "masks"
    (masks / "mug_b.png").write_bytes((masks / "mug_a.png").read_bytes())
    assert "masks/mug_b.png: object 'mug_b' is not in" in _error(pairs_root)
    (masks / "mug_b.png").unlink()
    bowl = (masks / "bowl.png").read_bytes()
    (masks / "bowl.png").unlink()
    assert "lists object 'bowl' but" in _error(pairs_root) and "bowl.png is missing" in _error(pairs_root)
    (masks / "bowl.png").write_bytes(bowl)
    objects = pairs_root / "scenes" / "twins_goal_01" / "objects.yaml"
    objects.write_text("mug: {label: mug}\n")
    assert "twins_goal_01/objects.yaml: object 'mug' needs a label and an instance" in _error(pairs_root)
    objects.write_text("mug: [unclosed\n")
    assert "twins_goal_01/objects.yaml: line 2 is not valid YAML" in _error(pairs_root)
    (pairs_root / "scenes" / "current_01" / "masks").mkdir()
    assert "has both masks/ and instances.png" in _error(pairs_root)


def test_missing_or_unreadable_images_become_failures(pairs_root):
    (pairs_root / "scenes" / "goal_01" / "rgb.png").unlink()
    (pairs_root / "scenes" / "twins_current_01" / "masks" / "mug.png").write_bytes(b"\x89PNG broken")
    out = list(FolderDataset(root=pairs_root).problems(0))
    assert all(isinstance(p, ProblemFailure) for p in out)
    assert [Path(p.path).relative_to(pairs_root).as_posix() for p in out] == [
        "scenes/goal_01/rgb.png", "scenes/twins_current_01/masks/mug.png"]


def test_a_pair_naming_a_missing_scene_folder_is_a_failure_not_a_load_error(pairs_root):
    pairs = pairs_root / "pairs.yaml"
    pairs.write_text(pairs.read_text().replace("target: goal_01}", "target: goal_1}"))
    ds = FolderDataset(root=pairs_root)
    assert ds.classes == ["banana", "bowl", "mug"]  # the labels of the scenes that exist
    failed, built = list(ds.problems(0))
    assert isinstance(failed, ProblemFailure) and isinstance(built, MatchingProblem)
    assert failed.id == "folder:0000/current_01->goal_1"
    assert "pair 1: no scene folder 'goal_1'" in failed.reason and "did you mean goal_01" in failed.reason
    assert Path(failed.path) == pairs_root / "scenes" / "goal_1"
    (pairs_root / "scenes").rename(pairs_root / "elsewhere")  # no scenes/ at all: the layout is wrong
    assert "there is no scenes/ folder in" in _error(pairs_root)


def test_an_unknown_pixel_value_in_instances_png_names_the_file(pairs_root):
    path = pairs_root / "scenes" / "current_01" / "instances.png"
    labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    labels[0:3, 0:3] = 9
    cv2.imwrite(str(path), labels)
    with pytest.raises(DataError, match=r"instances.png: pixel value 9 is no object of .*objects.yaml"):
        FolderDataset(root=pairs_root).problem(0, 0)


@pytest.mark.slow
def test_objm_run_same_and_cross_instance_pairs(cli, pairs_root, tmp_path):
    run_dir = tmp_path / "run"
    code, out, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={pairs_root}",
                         f"hydra.run.dir={run_dir}")
    assert code == 0, err
    records = {r["id"]: r for r in read_jsonl(run_dir / "problems.jsonl")}
    same = records["folder:0000/current_01->goal_01"]
    cross = records["folder:0001/twins_current_01->twins_goal_01"]
    assert same["match_by"] == "instance" and same["valid"] == 3
    assert same["correct"] == 3  # identical objects, identical colours
    assert cross["match_by"] == "label" and cross["valid"] == 2
    assert not set(cross["source_instances"]) & set(cross["target_instances"])
    results = json.loads((run_dir / "results.json").read_text())
    assert results["n_problems"] == 2 and results["metrics"]["valid"] == 5


def test_objm_run_records_a_missing_image(cli, pairs_root, tmp_path):
    (pairs_root / "scenes" / "goal_01" / "rgb.png").unlink()
    run_dir = tmp_path / "run"
    code, _, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={pairs_root}",
                       "max_failure_rate=0.5", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    failures = read_jsonl(run_dir / "failures.jsonl")
    assert [Path(f["path"]).name for f in failures] == ["rgb.png"] and "missing image" in failures[0]["reason"]
    assert json.loads((run_dir / "results.json").read_text())["failures"] == 1
