"""objm report: tables beside the paper's figures, Markdown/CSV/JSON files, and PNG plots."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from run_fixture import fake_run

PAPER_MD = REPO.parent / "shared" / "paper_tables.md"


# --- helpers ------------------------------------------------------------------------------------


def png(path: Path) -> np.ndarray:
    """A PNG's RGB pixels (and proof that it is a PNG)."""
    from PIL import Image

    with Image.open(path) as img:
        assert img.format == "PNG", path
        return np.asarray(img.convert("RGB"))


def assert_nontrivial_png(path: Path, min_w: int = 200, min_h: int = 150) -> np.ndarray:
    pixels = png(path)
    h, w = pixels.shape[:2]
    assert w >= min_w and h >= min_h, (path, w, h)
    assert pixels.std() > 10, f"{path} is (nearly) uniform"
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 30, f"{path} has almost no colours"
    return pixels


def has_colour(pixels: np.ndarray, hex_colour: str, tol: int = 30, at_least: int = 20) -> bool:
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(pixels.astype(int) - rgb).max(axis=-1) <= tol).sum()) >= at_least


def report(cli, *args: str) -> tuple[str, str]:
    code, out, err = cli("report", *args)
    assert code == 0, err
    return out, err


def cells_by(rep: Path) -> dict[tuple[str, str], dict]:
    data = json.loads((rep / "report.json").read_text())
    return {(c["row"], c["column"]): c for c in data["cells"]}


# --- the paper's tables -------------------------------------------------------------------------


def _parse_markdown_tables(text: str) -> dict[str, dict]:
    tables, name = {}, None
    for line in text.splitlines():
        heading = re.match(r"## Table (I{1,3}) ", line)
        if heading:
            name = {"I": "table1", "II": "table2", "III": "table3"}[heading[1]]
            tables[name] = {"title": line[3:].strip(), "rows": {}}
        elif name and line.startswith("|") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if "columns" not in tables[name]:
                tables[name]["header"], tables[name]["columns"] = cells[0], cells[1:]
            else:
                tables[name]["rows"][cells[0]] = [float(c) for c in cells[1:]]
        elif not line.startswith("|"):
            name = None if line.startswith("## ") else name
    return tables


@pytest.mark.skipif(not PAPER_MD.exists(), reason=f"the project's {PAPER_MD} is not beside this checkout")
def test_shipped_paper_tables_equal_the_reference_markdown():
    from objm.reports.paper import paper_tables

    assert paper_tables() == _parse_markdown_tables(PAPER_MD.read_text())


def test_shipped_paper_tables_are_well_formed():
    from objm.reports.paper import PAPER_MODELS, paper_tables

    tables = paper_tables()
    assert sorted(tables) == ["table1", "table2", "table3"]
    for table in tables.values():
        assert all(len(values) == len(table["columns"]) for values in table["rows"].values())
    assert tables["table1"]["rows"]["CLIP-SemFeat-N"][4] == 58.8  # LVIS 8-way
    assert set(PAPER_MODELS.values()) <= set(tables["table1"]["rows"]) | set(tables["table3"]["rows"])


# --- report over real runs ----------------------------------------------------------------------


@pytest.mark.slow
def test_report_over_a_toy_sweep_tabulates_results_with_missing_cells(cli, toy_plugins, tmp_path):
    sweep, extra = tmp_path / "sweep", tmp_path / "gt"
    code, _, err = cli("run", "-m", "dataset=toy", "matcher=random,colour_hist", "n_way=2,4", "n_problems=5",
                       f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    code, _, err = cli("run", "dataset=toy", "matcher=ground_truth", "n_way=2", "n_problems=5",
                       f"hydra.run.dir={extra}")
    assert code == 0, err
    out, _ = report(cli, str(sweep), str(extra), "--out", str(tmp_path / "rep"))
    rep = tmp_path / "rep"
    assert {"report.md", "report.csv", "report.json", "accuracy_vs_setting.png"} <= {p.name for p in rep.iterdir()}
    for name in ("random", "colour_hist", "ground_truth", "toy 2-way", "toy 4-way"):
        assert name in out
    assert f"report: {rep}/report.md" in out

    cells = cells_by(rep)
    for job in [*sweep.glob("[0-9]"), extra]:
        results = json.loads((job / "results.json").read_text())
        cell = cells[(results["choices"]["matcher"], f"toy {results['n_way']}-way")]
        assert cell["value"] == results["metrics"]["accuracy"]  # exactly what the run wrote
        assert (cell["correct"], cell["valid"]) == (results["metrics"]["correct"], results["metrics"]["valid"])
        assert cell["run_dirs"] == [str(job)] and cell["missing"] is False
    missing = cells[("ground_truth", "toy 4-way")]
    assert missing["missing"] is True and missing["value"] is None and missing["correct"] is None

    md = (rep / "report.md").read_text()
    gt_row = next(line for line in md.splitlines() if line.startswith("| ground_truth |"))
    assert gt_row == "| ground_truth | 100.0 | — |"  # missing, never 0
    rows = list(csv.DictReader((rep / "report.csv").open()))
    assert len(rows) == 6
    by = {(r["row"], r["column"]): r for r in rows}
    assert by[("ground_truth", "toy 4-way")]["value"] == ""
    assert float(by[("ground_truth", "toy 2-way")]["value"]) == 1.0

    assert_nontrivial_png(rep / "accuracy_vs_setting.png")
    for job in sweep.glob("[0-9]"):  # every run drew its first problem
        assert_nontrivial_png(job / "plots" / "match_toy_00000.png", 150, 100)
        assert_nontrivial_png(job / "plots" / "similarity_toy_00000.png", 150, 100)


@pytest.mark.slow
def test_sim_sweep_then_report_prints_the_table_and_writes_files_and_plots(cli, tmp_path):
    """The issue's check: two matchers × two settings on sim, then objm report."""
    sweep = tmp_path / "sweep"
    code, _, err = cli("run", "-m", "matcher=random,colour_hist", "dataset.difficulty=easy,hard", "n_way=3",
                       "n_problems=3", "dataset.image_size=[160,120]", f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    out, _ = report(cli, str(sweep))
    rep = sweep / "report"  # the default: beside the sweep's runs
    assert "sim same_instance/easy" in out and "sim same_instance/hard" in out
    cells = cells_by(rep)
    assert len(cells) == 4 and all(not c["missing"] for c in cells.values())
    assert cells[("colour_hist", "sim same_instance/hard")]["paper_percent"] == 69.6  # Table III beside sim
    assert cells[("random", "sim same_instance/easy")]["paper_source"] == "Table III, same-instance"
    md = (rep / "report.md").read_text()
    assert "| matcher | sim same_instance/easy | sim same_instance/hard |" in md
    assert "(69.6)" in md
    assert_nontrivial_png(rep / "accuracy_vs_setting.png")
    assert all(c["valid"] > 0 for c in cells.values())
    for job in sweep.glob("[0-9]"):
        pixels = assert_nontrivial_png(job / "plots" / "match_sim_000000.png", 150, 100)
        assert has_colour(pixels, "#1a9850") or has_colour(pixels, "#d73027")  # assignment lines drawn
        assert_nontrivial_png(job / "plots" / "similarity_sim_000000.png", 150, 100)


def test_plots_false_writes_no_pngs(cli, toy_plugins, tmp_path):
    code, _, err = cli("run", "dataset=toy", "matcher=random", "n_problems=2", "plots=false",
                       f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 0, err
    assert not (tmp_path / "run" / "plots").exists()
    report(cli, str(tmp_path / "run"), "--no-plots")
    assert not list((tmp_path / "report").glob("*.png"))  # report/ beside the run
    assert (tmp_path / "report" / "report.md").exists()


@pytest.mark.slow
def test_plot_problem_draws_a_chosen_problem_of_a_finished_run(cli, toy_plugins, tmp_path):
    args = ["run", "dataset=toy", "matcher=colour_hist", "n_problems=6", f"hydra.run.dir={tmp_path / 'run'}"]
    assert cli(*args)[0] == 0
    assert sorted(p.name for p in (tmp_path / "run" / "plots").iterdir()) == [
        "match_toy_00000.png", "similarity_toy_00000.png"]
    code, _, err = cli(*args, "plot_problem=toy:00004")  # not "another config": a presentation knob
    assert code == 0, err
    assert_nontrivial_png(tmp_path / "run" / "plots" / "similarity_toy_00004.png", 150, 100)
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["problems_scored"] == 0 and results["n_problems"] == 6


# --- report over hand-made run directories (any command) ----------------------------------------


def test_paper_figures_beside_cells_random_weights_and_other_commands(cli, tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs, "a", dataset="lvis", n_way=8, matcher="colour_hist", correct=2, valid=10)
    fake_run(runs, "b", dataset="lvis", n_way=20, matcher="colour_hist", correct=1, valid=10)
    fake_run(runs, "c", dataset="lvis", n_way=20, matcher="clip_semfeat", labels="all", correct=4, valid=10,
             weights="random")
    fake_run(runs, "d", dataset="apc", setting="hard", matcher="colour_hist", correct=5, valid=10)
    fake_run(runs, "e", command="rearrange", dataset="sim", setting="cross_instance", matcher="clip_semfeat",
             labels="present", correct=7, valid=10)
    fake_run(runs, "f", command="classify", dataset="apc", matcher="clip_semfeat", n_way=None,
             metrics={"top1": 0.25, "top5": 0.5}, choices={"dataset": "apc", "prompts": "template"},
             confusion={"classes": ["a", "b", "c"], "matrix": [[5, 1, 0], [2, 3, 1], [0, 0, 6]]})
    out, _ = report(cli, str(runs), "--out", str(tmp_path / "rep"))
    cells = cells_by(tmp_path / "rep")

    assert cells[("colour_hist", "lvis 8-way")]["paper_percent"] == 20.3
    assert cells[("colour_hist", "lvis 20-way")]["paper_percent"] == 9.8
    assert cells[("colour_hist", "apc hard")]["paper_source"] == "Table I, APC Hard"
    assert cells[("colour_hist", "apc hard")]["paper_percent"] == 48.0
    k = cells[("clip_semfeat-K", "lvis 20-way")]
    assert (k["paper_percent"], k["paper_row"], k["value"]) == (37.8, "CLIP-SemFeat-K", 0.4)
    assert k["random_weights"] is True and k["flags"] == ["random_weights"]
    assert cells[("clip_semfeat-K", "lvis 8-way")]["missing"] is True  # no run: missing, with the paper's 52.9
    assert cells[("clip_semfeat-K", "lvis 8-way")]["paper_percent"] == 52.9
    n = cells[("clip_semfeat-N", "rearrange sim cross_instance")]
    assert (n["paper_percent"], n["paper_source"]) == (74.2, "Table III, cross-instance")
    assert cells[("template", "classify apc top1")]["paper_percent"] == 30.7
    assert cells[("template", "classify apc top5")]["paper_percent"] == 54.6

    md = (tmp_path / "rep" / "report.md").read_text()
    assert md.splitlines()[5].startswith("| matcher / prompts | apc hard | lvis 8-way | lvis 20-way | classify apc top1 |")
    row = next(line for line in md.splitlines() if line.startswith("| clip_semfeat-K |"))
    assert "40.0* (37.8)" in row and "— (52.9)" in row
    assert "* = random weights" in md
    assert "40.0*" in out
    rows = {(r["row"], r["column"]): r for r in csv.DictReader((tmp_path / "rep" / "report.csv").open())}
    assert rows[("clip_semfeat-K", "lvis 20-way")]["random_weights"] == "True"
    assert rows[("colour_hist", "lvis 8-way")]["random_weights"] == "False"
    pixels = assert_nontrivial_png(tmp_path / "rep" / "confusion_template_classify_apc.png")
    assert pixels.shape[0] > 200


def test_runs_of_one_matcher_that_differ_get_their_own_rows(cli, toy_plugins, tmp_path):
    for seed in (0, 1):
        code, _, err = cli("run", "dataset=toy", "matcher=random", "n_problems=4", f"seed={seed}", "plots=false",
                           f"hydra.run.dir={tmp_path / 'runs' / str(seed)}")
        assert code == 0, err
    out, _ = report(cli, str(tmp_path / "runs"), "--out", str(tmp_path / "rep"), "--no-plots")
    rows = json.loads((tmp_path / "rep" / "report.json").read_text())["rows"]
    assert rows == ["random [matcher.seed=0, seed=0]", "random [matcher.seed=1, seed=1]"]


def test_invalid_and_unfinished_runs_are_skipped_with_the_reason(cli, tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs, "good", dataset="lvis", n_way=8)
    bad = fake_run(runs, "truncated", dataset="lvis", n_way=20)
    text = (bad / "results.json").read_text()
    (bad / "results.json").write_text(text[: len(text) // 2])
    wrong = fake_run(runs, "inconsistent", dataset="apc", setting="easy")
    data = json.loads((wrong / "results.json").read_text())
    data["metrics"]["accuracy"] = 0.9  # not correct / valid
    (wrong / "results.json").write_text(json.dumps(data))
    killed = fake_run(runs, "killed", dataset="apc", setting="hard")
    (killed / "results.json").unlink()

    out, err = report(cli, str(runs), "--out", str(tmp_path / "rep"), "--no-plots")
    assert "truncated or not JSON" in err and "is not correct/valid=3/10" in err
    assert "no results.json (unfinished or killed)" in err and "rerun the same command" in err
    data = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert [c["column"] for c in data["cells"]] == ["lvis 8-way"]
    assert len(data["skipped"]) == 3
    assert "## Skipped runs" in (tmp_path / "rep" / "report.md").read_text()


def test_report_without_finished_runs_is_a_one_line_error(cli, tmp_path):
    (tmp_path / "empty").mkdir()
    code, _, err = cli("report", str(tmp_path / "empty"))
    assert code == 1 and err.startswith("error: no finished run") and len(err.strip().splitlines()) == 1
    code, _, err = cli("report", str(tmp_path / "nowhere"))
    assert code == 1 and "is not a directory" in err


def test_default_output_folder_is_beside_the_first_run(tmp_path):
    from objm.cli.report_cmd import default_out

    run = fake_run(tmp_path / "sweep", "0")
    assert default_out(run) == tmp_path / "sweep" / "report"
    assert default_out(tmp_path / "sweep") == tmp_path / "sweep" / "report"


# --- plots --------------------------------------------------------------------------------------


def _problem():
    from objm.types import Crop, MatchingProblem

    def crop(colour, key):
        img = np.zeros((20, 30, 3), np.uint8)
        img[:] = colour
        return Crop(image=img, mask=np.ones((20, 30), bool), label=key, instance=key, key=key)

    source = [crop((200, 200, 0), "yellow"), crop((0, 0, 200), "blue"), crop((120, 0, 120), "purple")]
    target = [crop((0, 0, 210), "blue"), crop((210, 210, 0), "yellow"), crop((0, 200, 200), "cyan")]
    return MatchingProblem(id="t:1", source=source, target=target, labels=["blue", "yellow", "purple", "cyan"])


def test_match_plot_draws_correct_green_and_wrong_red(tmp_path):
    from objm.reports.plots import CORRECT, WRONG, plot_match

    problem = _problem()
    pixels = assert_nontrivial_png(plot_match(problem, [1, 2, 0], [True, False, None], tmp_path / "m.png"))
    assert has_colour(pixels, CORRECT) and has_colour(pixels, WRONG)
    pixels = png(plot_match(problem, [1, 0, -1], [True, True, None], tmp_path / "all_right.png"))
    assert has_colour(pixels, CORRECT) and not has_colour(pixels, WRONG)


def test_similarity_heat_map_shows_the_matrix(tmp_path):
    from objm.reports.plots import plot_similarity

    sim = np.array([[0.1, 0.9, 0.2], [0.8, 0.1, 0.3], [0.2, 0.3, 0.4]])
    pixels = assert_nontrivial_png(plot_similarity(sim, _problem(), [1, 0, 2], [True, True, None], tmp_path / "s.png"))
    flat = pixels.reshape(-1, 3).astype(int)
    assert (np.abs(flat - [253, 231, 37]).max(axis=1) < 25).sum() > 100  # viridis' yellow: the high cells


@pytest.mark.slow
def test_objm_help_does_not_import_matplotlib():
    code = "import sys; from objm.cli.app import app; print('matplotlib' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "False", proc.stderr
