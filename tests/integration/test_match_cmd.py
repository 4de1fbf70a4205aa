"""`objm match GOAL CURRENT`: a rendered sim pair matched alone equals the same pair run as
`objm run dataset=folder`; the Python API gives the CLI's result; masks from a depth segmenter;
output formats, the output folder, and one-line errors."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO, read_jsonl
from deploy_fixture import export_robot_demo, export_sim_pair, readme_robot_blocks
from tiny_models import TINY_CLIP_OVERRIDES

from objm.cli.match_cmd import _shown


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> dict:
    """Sim problem 0 (same-instance, rearranged), 4 objects at 240×180, as a folder-dataset pair."""
    return export_sim_pair(tmp_path_factory.mktemp("sim-pair") / "pair")


def _match_args(pair: dict) -> list[str]:
    goal, current = pair["goal"], pair["current"]
    return ["match", str(goal / "rgb.png"), str(current / "rgb.png"), "--goal-masks", str(goal / "masks"),
            "--current-masks", str(current / "masks")]


def _oid(key: str) -> str:
    """``folder:current/obj2@1a2b…`` → ``obj2``."""
    return key.split("/", 1)[1].split("@", 1)[0]


def _run_folder(cli, pair: dict, run_dir: Path, *overrides: str) -> tuple[dict[str, str], dict]:
    """`objm run dataset=folder` on the pair: goal object → current object, and its problems.jsonl line."""
    code, _, err = cli("run", "dataset=folder", f"dataset.root={pair['root']}", f"hydra.run.dir={run_dir}",
                       "plots=false", *overrides)
    assert code == 0, err
    (record,) = read_jsonl(run_dir / "problems.jsonl")
    pairs = {_oid(record["target"][t]): _oid(record["source"][s]) for t, s in enumerate(record["assignment"]) if s >= 0}
    return pairs, record


def _folder_similarity(pair: dict, matcher, labels=None) -> dict[tuple[str, str], float]:
    """S of the pair as the folder dataset builds it, by (goal object, current object)."""
    from objm_datasets.folder import FolderDataset

    problem = FolderDataset(root=pair["root"]).problem(0, 0)
    s = matcher.similarity(problem.source, problem.target, labels if labels is not None else problem.labels)
    return {(_oid(t.key), _oid(c.key)): float(s[i, j]) for i, t in enumerate(problem.target)
            for j, c in enumerate(problem.source)}


@pytest.mark.slow
def test_objm_match_equals_objm_run_on_the_same_folder_pair(cli, pair, tmp_path):
    from objm.registry import create_matcher

    code, out, err = cli(*_match_args(pair), "matcher=colour_hist", "--out", str(tmp_path / "m"))
    assert code == 0, err
    assert "objm match: 4 pair(s) (colour_hist)" in out and "matches: " in out
    record = json.loads((tmp_path / "m" / "matches.json").read_text())
    matched = {p["goal_name"]: p["current_name"] for p in record["pairs"]}
    run_pairs, line = _run_folder(cli, pair, tmp_path / "run", "matcher=colour_hist")
    assert matched == run_pairs and len(matched) == 4
    assert line["correct"] == line["valid"] == 4  # same instances: colour histograms get them all
    # Scores: each pair's score is S of the folder dataset's crops (the very same pixels).
    s = _folder_similarity(pair, create_matcher("colour_hist"))
    for p in record["pairs"]:
        assert p["score"] == pytest.approx(s[(p["goal_name"], p["current_name"])], abs=1e-6)
    names_g, names_c = pair["goal_names"], pair["current_names"]
    for i, row in enumerate(record["similarity"]):
        assert row == pytest.approx([s[(names_g[i], names_c[j])] for j in range(len(names_c))], abs=1e-6)
    assert (tmp_path / "m" / "matches.png").stat().st_size > 1000
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["matches.json", "matches.png"]


@pytest.mark.slow
def test_the_python_api_gives_the_cli_result(cli, pair, tmp_path):
    import objm
    from objm.io.images import read_masks, read_rgb

    code, _, err = cli(*_match_args(pair), "matcher=colour_hist", "--out", str(tmp_path / "m"))
    assert code == 0, err
    record = json.loads((tmp_path / "m" / "matches.json").read_text())
    m = objm.Matcher.from_config(["matcher=colour_hist"])
    g_names, g_masks = read_masks(pair["goal"] / "masks")
    c_names, c_masks = read_masks(pair["current"] / "masks")
    result = m.match(read_rgb(pair["goal"] / "rgb.png"), g_masks, read_rgb(pair["current"] / "rgb.png"), c_masks)
    api = result.to_record(g_names, c_names)
    assert api["pairs"] == record["pairs"] and api["similarity"] == record["similarity"]
    assert api["objects"] == record["objects"] and api["unmatched_goal"] == record["unmatched_goal"] == []
    # The same arrays straight from the renderer (no PNG in between) give the same result.
    views = pair["goal_view"], pair["current_view"]
    masks = [[v.seg == int(n[3:]) for n in names] for v, names in zip(views, (g_names, c_names))]
    direct = m.match(views[0].rgb, masks[0], views[1].rgb, masks[1])
    assert direct == result


@pytest.mark.slow
def test_a_tiny_clip_semfeat_with_labels_equals_objm_run_labels_all(cli, pair, tmp_path, tiny_clip):
    overrides = ["matcher=clip_semfeat", "matcher.labels=all", *TINY_CLIP_OVERRIDES]
    labels = ",".join(pair["labels"])
    code, _, err = cli(*_match_args(pair), *overrides, "--out", str(tmp_path / "m"))  # no labels: one line
    assert code == 2 and err.strip().splitlines()[-1] == (
        "error: matcher 'clip_semfeat' compares objects through text labels and none were given — pass labels "
        "(objm match --labels mug,bowl, or a prompt file), use an open vocabulary (matcher.labels=vocabulary), or "
        "use a visual matcher (matcher=clip_visual, colour_hist, resnet50_g …)")
    assert not (tmp_path / "m" / "matches.json").exists()
    # label-free with an open vocabulary: no labels needed
    code, _, err = cli(*_match_args(pair), "matcher=clip_semfeat", "matcher.labels=vocabulary", *TINY_CLIP_OVERRIDES,
                       "--out", str(tmp_path / "v"))
    assert code == 0, err
    free = json.loads((tmp_path / "v" / "matches.json").read_text())
    assert free["labels"] == [] and len(free["pairs"]) == 4
    code, _, err = cli(*_match_args(pair), *overrides, "--labels", labels, "--out", str(tmp_path / "m"))
    assert code == 0, err
    record = json.loads((tmp_path / "m" / "matches.json").read_text())
    assert record["labels"] == pair["labels"] and record["settings"]["weights"] == "random"
    run_pairs, _ = _run_folder(cli, pair, tmp_path / "run", *overrides, f"dataset.classes=[{labels}]")
    assert {p["goal_name"]: p["current_name"] for p in record["pairs"]} == run_pairs
    import objm

    m = objm.Matcher.from_config(overrides)
    s = _folder_similarity(pair, m.matcher, labels=pair["labels"])
    for p in record["pairs"]:
        assert p["score"] == pytest.approx(s[(p["goal_name"], p["current_name"])], rel=1e-4, abs=1e-6)


@pytest.mark.slow
def test_masks_from_the_depth_segmenter_give_the_ground_truth_pairs(cli, pair, tmp_path):
    goal, current = pair["goal"], pair["current"]
    code, _, err = cli("match", str(goal / "rgb.png"), str(current / "rgb.png"), "segmenter=depth_tabletop",
                       "--goal-depth", str(goal / "depth.png"), "--current-depth", str(current / "depth.png"),
                       "--camera", str(pair["root"] / "camera.yaml"), "matcher=colour_hist", "--out", str(tmp_path / "s"))
    assert code == 0, err
    segmented = json.loads((tmp_path / "s" / "matches.json").read_text())
    assert segmented["goal_masks"] == "segmenter depth_tabletop" and len(segmented["pairs"]) == 4

    def owner(view, box) -> str:  # the ground-truth object most of a segment's box holds
        x0, y0, x1, y1 = box
        seg = view.seg[max(0, y0):y1, max(0, x0):x1]
        values, counts = np.unique(seg[seg >= 0], return_counts=True)
        return f"obj{values[np.argmax(counts)]}"

    objects = segmented["objects"]
    found = {owner(pair["goal_view"], objects["goal"][p["goal"]]["box"]):
             owner(pair["current_view"], objects["current"][p["current"]]["box"]) for p in segmented["pairs"]}
    code, _, err = cli(*_match_args(pair), "matcher=colour_hist", "--out", str(tmp_path / "m"))
    truth = json.loads((tmp_path / "m" / "matches.json").read_text())
    assert found == {p["goal_name"]: p["current_name"] for p in truth["pairs"]}


@pytest.mark.slow
def test_formats_and_the_default_output_folder(cli, pair, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(*_match_args(pair), "matcher=colour_hist", "--format", "json")
    assert code == 0, err
    record = json.loads(out)  # stdout holds only the record
    (run,) = list((tmp_path / "outputs" / "match").iterdir())
    assert json.loads((run / "matches.json").read_text()) == record and "matches: " in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outputs"]  # nothing written outside it
    code, out, _ = cli(*_match_args(pair), "matcher=colour_hist", "--format", "csv", "--out", str(tmp_path / "c"))
    assert code == 0, out
    rows = list(csv.DictReader(io.StringIO(out)))  # one document: the pairs, then any unmatched object
    assert list(rows[0]) == ["goal", "current", "score", "status"]
    matched = [r for r in rows if r["status"] == "matched"]
    assert [(r["goal"], r["current"], float(r["score"])) for r in matched] == \
        [(_shown(p["goal"], p["goal_name"]), _shown(p["current"], p["current_name"]), round(p["score"], 4))
         for p in record["pairs"]]
    assert len(rows) - len(matched) == len(record["unmatched_goal"]) + len(record["unmatched_current"])
    code, out, _ = cli(*_match_args(pair), "matcher=colour_hist", "--format", "markdown", "--out", str(tmp_path / "d"))
    assert code == 0 and "**objm match: 4 pair(s) (colour_hist)**" in out and "| goal | current | score |" in out


def test_cfg_prints_the_composed_config_and_matches_nothing(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("match", "goal.png", "current.png", "--cfg", "job", "-p", "dataset", "matcher=colour_hist",
                         "dataset.padding=0.25")
    assert code == 0, err
    assert "_name_: folder" in out and "padding: 0.25" in out and not (tmp_path / "outputs").exists()


def test_one_line_errors(cli, tmp_path):
    from folder_fixture import build_folder

    root = build_folder(tmp_path / "f")
    goal, current = root / "scenes" / "goal_01", root / "scenes" / "current_01"
    args = ["match", str(goal / "rgb.png"), str(current / "rgb.png"), "--goal-masks", str(goal / "masks")]
    out = str(tmp_path / "o")
    code, _, err = cli(*args, "matcher=colour_hist", "--out", out)
    assert code == 2 and err.strip().splitlines() == [
        "error: no masks for the current image — give --current-masks DIR (one PNG per object, or an "
        "instance-label PNG), or a segmenter: segmenter=depth_tabletop --current-depth D.png --camera cam.yaml"]
    assert not (tmp_path / "o").exists()  # a refused input leaves no empty output folder behind
    full = [*args, "--current-masks", str(current / "instances.png")]
    code, _, err = cli(*full, "matcher=colour_hist", "--labels", " , ", "--out", out)
    assert code == 1 and err.strip() == "error: --labels ' , ' names no label — e.g. --labels mug,bowl"
    code, _, err = cli("match", str(tmp_path / "absent.png"), str(current / "rgb.png"), "--goal-masks",
                       str(goal / "masks"), "--current-masks", str(current / "instances.png"), "matcher=colour_hist",
                       "--out", out)
    assert code == 1 and err.strip() == f"error: missing image {tmp_path / 'absent.png'}"
    code, _, err = cli(*args, "--current-masks", str(root / "scenes" / "twins_goal_01" / "masks"),
                       "matcher=colour_hist", "--out", out)
    assert code == 0, err  # another image's masks of the same size are fine …
    small = tmp_path / "small"
    small.mkdir()
    cv2.imwrite(str(small / "a.png"), np.full((10, 10), 255, np.uint8))
    code, _, err = cli(*args, "--current-masks", str(small), "matcher=colour_hist", "--out", out)
    assert code == 1 and err.strip() == (f"error: the masks in {small} are 10×10 but {current / 'rgb.png'} is 80×60: "
                                         "masks must have their image's size")  # … masks of another size are not
    code, _, err = cli(*full, "matcher=colour_hst", "--out", out)
    assert code == 2 and "colour_hist" in err and len(err.strip().splitlines()) == 1


def test_labels_from_a_prompt_file_or_a_text_file(tmp_path):
    from objm.cli.match_cmd import parse_labels

    (tmp_path / "tuned.yaml").write_text("labels:\n  mug: [a red mug]\n  teddy_bear: [a brown teddy bear]\n")
    (tmp_path / "labels.txt").write_text("# one a line\nmug\n\nbowl\n")
    assert parse_labels(str(tmp_path / "tuned.yaml")) == ["mug", "teddy_bear"]
    assert parse_labels(str(tmp_path / "labels.txt")) == ["mug", "bowl"]
    assert parse_labels("mug, bowl ,banana") == ["mug", "bowl", "banana"] and parse_labels(None) is None


@pytest.mark.slow
def test_the_readme_robot_examples_print_what_the_readme_shows(cli, tmp_path, monkeypatch):
    import contextlib
    import io
    import shlex

    blocks = readme_robot_blocks((REPO / "README.md").read_text(encoding="utf-8"))
    monkeypatch.chdir(export_robot_demo(tmp_path / "demo"))
    # the command line: the first objm match command and its table
    command = next(text for lang, text in blocks if lang == "bash" and "--goal-masks" in text).strip()
    shown = blocks[[text for _, text in blocks].index(command + "\n") + 1][1]
    code, out, err = cli(*shlex.split(command)[1:])
    assert code == 0, err
    rows = [line for line in shown.splitlines() if line.startswith("│")]
    assert len(rows) == 5 and all(row in out.splitlines() for row in rows), out
    # the segmenter command runs and pairs all five objects
    command = next(text for lang, text in blocks if lang == "bash" and "segmenter=depth_tabletop" in text).strip()
    code, out, err = cli(*shlex.split(command)[1:])
    assert code == 0 and "objm match: 5 pair(s) (colour_hist)" in out, err
    # the Python example prints what the README shows
    index = next(i for i, (lang, text) in enumerate(blocks) if lang == "python" and "objm.Matcher.from_config" in text)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(blocks[index][1], "README.md", "exec"), {"__name__": "readme"})
    assert printed.getvalue() == blocks[index + 1][1]


def test_no_labels_for_a_semantic_matcher_is_said_before_its_absent_weights(cli, tmp_path, monkeypatch):
    monkeypatch.setenv("OBJM_OFFLINE", "1")  # the weights are not in the test cache: they would be the error
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    code, _, err = cli("match", str(tmp_path / "goal.png"), str(tmp_path / "current.png"), "matcher=clip_semfeat",
                       "--out", str(tmp_path / "m"))
    assert code == 2
    assert err.strip().splitlines()[-1].startswith(
        "error: matcher 'clip_semfeat' compares objects through text labels and none were given — pass labels")
    assert not (tmp_path / "m").exists()
    code, _, err = cli("match", str(tmp_path / "goal.png"), str(tmp_path / "current.png"), "matcher=clip_semfeat",
                       "--labels", "mug,bowl", "--out", str(tmp_path / "m"))
    assert code == 2 and "weights" in err.strip().splitlines()[-1]  # with labels: the weights are what is missing
