"""Fault injection: a user's own input files (issue 11, cases 3, 7 and 10).

Each test reproduces a bad input as a user would make it and asserts the outcome by value:
a one-line error naming the file and what is wrong, or the same result as a clean input.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from conftest import read_jsonl
from objm.errors import ConfigError, DataError
from objm.types import MatchingProblem
from objm.io.strict_yaml import DuplicateKeyError
from objm_datasets.folder import FolderDataset
from folder_fixture import build_folder


@pytest.fixture
def root(tmp_path) -> Path:
    return build_folder(tmp_path / "robot")


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def _crop_summary(problems) -> list:
    return [(p.id, p.match_by, [(c.key, c.label, c.instance) for c in p.source],
             [(c.key, c.label, c.instance) for c in p.target]) for p in problems]


# ------------------------------------------------------------------ case 3: duplicate keys
def test_a_duplicate_object_id_in_objects_yaml_is_an_error_naming_file_key_and_lines(root):
    objects = root / "scenes" / "goal_01" / "objects.yaml"
    # The user copy-pasted an entry and edited only its value: "last one wins" would relabel mug_a.
    objects.write_text("mug_a: {label: mug, instance: mug_red}\n"
                       "bowl: {label: bowl, instance: bowl_blue}\n"
                       "banana: {label: banana, instance: banana_1}\n"
                       "mug_a: {label: bowl, instance: bowl_blue}\n")
    with pytest.raises(DuplicateKeyError) as err:
        FolderDataset(root=root)
    assert _one_line(err) == f"{objects}: duplicate key 'mug_a' (lines 1 and 4); keep one of them"


def test_object_ids_equal_as_text_are_duplicates_too(root):
    objects = root / "scenes" / "current_01" / "objects.yaml"  # instances.png: ids are pixel values
    objects.write_text("1: {label: banana, instance: banana_1}\n"
                       "2: {label: mug, instance: mug_red}\n"
                       "'1': {label: bowl, instance: bowl_blue}\n")
    with pytest.raises(DataError, match=r"current_01/objects.yaml: object id '1' is given twice; keep one$"):
        FolderDataset(root=root)


def test_a_duplicate_key_in_pairs_yaml_is_an_error(root):
    pairs = root / "pairs.yaml"
    pairs.write_text("match_by: instance\nmatch_by: label\npairs:\n  - {source: current_01, target: goal_01}\n")
    with pytest.raises(DuplicateKeyError) as err:
        FolderDataset(root=root)
    assert _one_line(err) == f"{pairs}: duplicate key 'match_by' (lines 1 and 2); keep one of them"
    pairs.write_text("pairs:\n  - {source: current_01, target: goal_01, source: twins_current_01}\n")
    with pytest.raises(DuplicateKeyError, match=r"pairs.yaml: duplicate key 'source' \(lines 2 and 2\)"):
        FolderDataset(root=root)


def test_a_repeated_csv_column_is_an_error(root):
    (root / "pairs.yaml").unlink()
    (root / "pairs.csv").write_text("source,target,source\ncurrent_01,goal_01,twins_current_01\n")
    with pytest.raises(DataError, match=r"pairs.csv: the header names column 'source' twice; keep one"):
        FolderDataset(root=root)


def test_two_objects_with_one_instance_in_a_scene_are_an_error(root):
    objects = root / "scenes" / "goal_01" / "objects.yaml"
    objects.write_text("mug_a: {label: mug, instance: mug_red}\n"
                       "bowl: {label: bowl, instance: bowl_blue}\n"
                       "banana: {label: mug, instance: mug_red}\n")
    with pytest.raises(DataError) as err:
        FolderDataset(root=root)
    text = _one_line(err)
    assert text.startswith(f"{objects}: objects 'mug_a' and 'banana' are both instance 'mug_red'")


def test_the_clean_folder_scores_every_same_instance_match(cli, root, tmp_path):
    """The reference the duplicate-key case was silently wrong against (100 %, not 83 %)."""
    code, _, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={root}",
                       f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 0, err
    same = {r["id"]: r for r in read_jsonl(tmp_path / "run" / "problems.jsonl")}["folder:0000/current_01->goal_01"]
    assert (same["correct"], same["valid"]) == (3, 3)


def test_objm_run_with_a_duplicate_key_exits_with_one_line(cli, root, tmp_path):
    objects = root / "scenes" / "goal_01" / "objects.yaml"
    lines = objects.read_text().splitlines()
    first = lines.index("bowl:") + 1
    objects.write_text("\n".join(lines) + "\nbowl: {label: mug, instance: mug_red}\n")
    code, out, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={root}",
                         f"hydra.run.dir={tmp_path / 'run'}")
    assert code != 0
    assert err.strip().splitlines() == [
        f"error: {objects}: duplicate key 'bowl' (lines {first} and {len(lines) + 1}); keep one of them"]
    assert "Traceback" not in err + out
    assert not (tmp_path / "run" / "results.json").exists()


# ------------------------------------------------------------------ case 3: greyscale rgb.png
@pytest.mark.parametrize("name", ["rgb.png", "rgb.jpg"])
def test_a_greyscale_scene_image_is_an_error_saying_to_save_it_as_rgb(root, name):
    folder = root / "scenes" / "twins_goal_01"
    grey = cv2.cvtColor(cv2.imread(str(folder / "rgb.png")), cv2.COLOR_BGR2GRAY)
    (folder / "rgb.png").unlink()
    cv2.imwrite(str(folder / name), grey)
    with pytest.raises(DataError) as err:
        FolderDataset(root=root)
    assert _one_line(err) == (f"{folder / name} is a greyscale image; the folder dataset needs colour: "
                              "save it as 8-bit RGB")
    cv2.imwrite(str(folder / name), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))  # the fix the message gives
    assert len(list(FolderDataset(root=root).problems(0))) == 2


# ------------------------------------------------------------------ case 7: a missing scene folder
@pytest.mark.slow
def test_a_missing_scene_folder_is_a_recorded_failure_and_the_run_goes_on(cli, root, tmp_path):
    clean = tmp_path / "clean"
    code, _, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={root}",
                       f"hydra.run.dir={clean}")
    assert code == 0, err
    import shutil

    shutil.rmtree(root / "scenes" / "goal_01")  # e.g. a folder not copied to this machine
    run_dir = tmp_path / "run"
    code, _, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={root}",
                       "max_failure_rate=0.5", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    failures = read_jsonl(run_dir / "failures.jsonl")
    assert [f["id"] for f in failures] == ["folder:0000/current_01->goal_01"]
    assert "pair 1: no scene folder 'goal_01'" in failures[0]["reason"]
    assert Path(failures[0]["path"]) == root / "scenes" / "goal_01"
    results = json.loads((run_dir / "results.json").read_text())
    assert results["failures"] == 1 and results["n_problems"] == 1
    # The problem that could be built scores exactly as in the clean run.
    kept = {r["id"]: r for r in read_jsonl(clean / "problems.jsonl")}["folder:0001/twins_current_01->twins_goal_01"]
    (only,) = read_jsonl(run_dir / "problems.jsonl")
    assert {k: only[k] for k in ("id", "assignment", "correct", "valid")} == {
        k: kept[k] for k in ("id", "assignment", "correct", "valid")}
    # It counts against max_failure_rate like a missing image: 2 of 2 are more than 0.2 allows.
    shutil.rmtree(root / "scenes" / "twins_goal_01")
    code, _, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={root}",
                       "max_failure_rate=0.2", f"hydra.run.dir={tmp_path / 'strict'}")
    assert code != 0 and "max_failure_rate" in err and "Traceback" not in err


# ------------------------------------------------------------------ case 10: pairs.csv with a BOM
def test_a_pairs_csv_with_a_utf8_bom_gives_the_same_problems(root):
    (root / "pairs.yaml").unlink()
    text = "source,target,match_by\ncurrent_01,goal_01,instance\ntwins_current_01,twins_goal_01,label\n"
    (root / "pairs.csv").write_text(text, encoding="utf-8")
    plain = FolderDataset(root=root)
    expected = _crop_summary(plain.problems(3))
    (root / "pairs.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())  # as Excel saves "CSV UTF-8"
    with_bom = FolderDataset(root=root)
    assert with_bom.pairs == plain.pairs
    assert [(p.source, p.target, p.match_by) for p in with_bom.pairs] == [
        ("current_01", "goal_01", "instance"), ("twins_current_01", "twins_goal_01", "label")]
    got = list(with_bom.problems(3))
    assert all(isinstance(p, MatchingProblem) for p in got) and _crop_summary(got) == expected


def test_a_pairs_csv_that_is_not_utf8_is_one_line(root):
    (root / "pairs.yaml").unlink()
    (root / "pairs.csv").write_bytes("source,target\ncurrent_01,goal_01\n# caf\xe9\n".encode("latin-1"))
    with pytest.raises(DataError, match=r"pairs.csv: not UTF-8 text; save it as UTF-8 CSV"):
        FolderDataset(root=root)


# ------------------------------------------------------------------ case 3: every other YAML objm reads
def test_a_user_catalogue_with_a_duplicate_key_is_a_config_error(tmp_path):
    from objm_robots.world.catalogue import load_catalogue

    path = tmp_path / "mine.yaml"
    path.write_text("version: 1\nclasses: {}\nversion: 1\n")
    with pytest.raises(ConfigError) as err:
        load_catalogue(path)
    assert _one_line(err) == f"catalogue {path}: duplicate key 'version' (lines 1 and 3); keep one of them"


def test_a_prompt_file_with_a_duplicate_label_is_an_error(tmp_path):
    from objm_plugins.prompts.file import read_prompt_file

    path = tmp_path / "prompts.yaml"
    path.write_text("labels:\n  mug: [a photo of a mug]\n  bowl: [a bowl]\n  mug: [a cup]\n")
    with pytest.raises(DuplicateKeyError) as err:
        read_prompt_file(path)
    assert _one_line(err) == f"prompt file {path}: duplicate key 'mug' (lines 2 and 4); keep one of them"


def test_an_lvis_class_list_with_a_duplicate_key_is_an_error(tmp_path):
    from objm_datasets.lvis import read_class_list

    path = tmp_path / "classes.yaml"
    path.write_text("classes: [mug, bowl]\nclasses: [banana]\n")
    with pytest.raises(DuplicateKeyError, match=r"classes.yaml: duplicate key 'classes' \(lines 1 and 2\)"):
        read_class_list(str(path))
    path.write_text("classes: [mug, bowl]\n")
    assert read_class_list(str(path)) == ["mug", "bowl"]


def test_report_skips_a_run_whose_config_has_a_duplicate_key(tmp_path):
    from objm.reports.collect import Skipped, load_run

    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_text(json.dumps({"metrics": {"accuracy": 0.5, "correct": 1, "valid": 2},
                                                  "n_problems": 1}))
    (run / "config.yaml").write_text("seed: 0\nn_way: 4\nseed: 7\n")
    entry = load_run(run)
    assert isinstance(entry, Skipped)
    assert "config.yaml: duplicate key 'seed' (lines 1 and 3)" in entry.reason


def test_shipped_yaml_files_have_no_duplicate_keys():
    """The shipped tables and configs read through the strict loader without error."""
    from objm.paths import config_dir
    from objm.reports.paper import paper_tables
    from objm.io.strict_yaml import load_yaml
    from objm_robots.table3 import paper_table

    assert paper_tables() and paper_table()
    for path in sorted(config_dir().rglob("*.yaml")):
        load_yaml(path)


def test_hydra_config_files_with_a_duplicate_key_are_refused_by_omegaconf(tmp_path):
    """conf/ is composed by Hydra through OmegaConf, whose YAML loader already refuses duplicates."""
    import yaml
    from omegaconf import OmegaConf

    path = tmp_path / "c.yaml"
    path.write_text("a: 1\nb: 2\na: 3\n")
    with pytest.raises(yaml.constructor.ConstructorError, match="found duplicate key a"):
        OmegaConf.load(path)
