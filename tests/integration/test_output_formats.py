"""Results that survive pipes, logs and CI: never cut to 80 columns, ``--format``, grouped sweep errors,
``--fail-fast``, report rows told apart, and no PyBullet banner (issue 14, points 1, 2 and 11)."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from run_fixture import fake_run

TOY = ("dataset=toy", "matcher=random", "n_problems=3", "plots=false")


def _wide_report_runs(root: Path) -> Path:
    """Runs whose report table is far wider than 80 columns."""
    fake_run(root, "a", dataset="sim", setting="same_instance/easy", matcher="colour_hist", correct=7, valid=10)
    fake_run(root, "b", dataset="sim", setting="same_instance/easy", matcher="clip_semfeat", correct=9, valid=10)
    fake_run(root, "c", dataset="sim", setting="cross_instance/hard", matcher="clip_semfeat", correct=5, valid=10)
    fake_run(root, "d", dataset="lvis", n_way=20, matcher="colour_hist", correct=1, valid=10)
    fake_run(root, "e", dataset="apc", setting="hard", matcher="colour_hist", correct=5, valid=10)
    fake_run(root, "f", command="rearrange", dataset="sim", setting="cross_instance", matcher="clip_semfeat",
             correct=7, valid=10)
    return root


def test_a_long_table_is_whole_when_stdout_is_no_terminal(cli, tmp_path):
    code, out, err = cli("report", str(_wide_report_runs(tmp_path / "runs")), "--out", str(tmp_path / "rep"),
                         "--no-plots")
    assert code == 0, err
    lines = out.splitlines()
    header = next(line for line in lines if "matcher" in line)
    assert "sim same_instance/easy" in header and "sim cross_instance/hard" in header and "apc hard" in header
    assert "rearrange sim cross_instance" in header
    assert max(len(line) for line in lines) > 80  # wider than the old 80-column cut
    assert "…" not in out
    row = next(line for line in lines if "clip_semfeat" in line)
    assert "90.0" in row and "50.0" in row and "70.0" in row
    assert any("colour_hist" in line and "70.0" in line and "10.0" in line for line in lines)


def test_run_prints_its_table_whole_in_a_pipe_and_folds_in_a_narrow_terminal(cli, toy_plugins, tmp_path):
    code, out, err = cli("run", *TOY, f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 0, err
    row = next(line for line in out.splitlines() if "random" in line and "toy" in line)
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    acc = results["metrics"]
    assert f"{100 * acc['accuracy']:.1f}%  ({acc['correct']}/{acc['valid']})" in row

    from rich.console import Console
    from rich.table import Table

    narrow = Console(file=io.StringIO(), width=30)
    table = Table()
    table.add_column("setting", overflow="fold")
    table.add_row("same_instance/easy_and_long_enough")
    narrow.print(table)
    assert "…" not in narrow.file.getvalue()


@pytest.mark.parametrize("fmt", ["json", "csv", "markdown"])
def test_run_format_prints_a_parseable_document(cli, toy_plugins, tmp_path, fmt):
    code, out, err = cli("run", *TOY, f"hydra.run.dir={tmp_path / 'r'}", "--format", fmt)
    assert code == 0, err
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    m = results["metrics"]
    acc = f"{100 * m['accuracy']:.1f}%  ({m['correct']}/{m['valid']})"
    if fmt == "json":
        assert json.loads(out) == results
    elif fmt == "csv":
        rows = list(csv.reader(io.StringIO(out)))
        assert rows[0] == ["matcher", "dataset", "setting", "n_way", "problems", "accuracy"]
        assert rows[1] == ["random", "toy", "-", str(results["n_way"]), "3", acc]
        assert len(rows) == 2
    else:
        lines = out.splitlines()
        assert "| matcher | dataset | setting | n_way | problems | accuracy |" in lines
        assert f"| random | toy | - | {results['n_way']} | 3 | {acc} |" in lines
    assert "results.json" in err and "results.json" not in out  # the note goes beside, not into, the document


def test_unknown_format_is_a_one_line_error(cli, toy_plugins, tmp_path):
    code, _, err = cli("run", *TOY, f"hydra.run.dir={tmp_path / 'r'}", "--format", "xml")
    assert code == 2
    assert "unknown --format 'xml'" in err and "table, markdown, csv, json" in err


@pytest.mark.parametrize("fmt", ["json", "csv", "markdown"])
def test_report_format_prints_what_its_files_hold(cli, tmp_path, fmt):
    rep = tmp_path / "rep"
    code, out, err = cli("report", str(_wide_report_runs(tmp_path / "runs")), "--out", str(rep), "--no-plots",
                         "--format", fmt)
    assert code == 0, err
    if fmt == "json":
        assert json.loads(out) == json.loads((rep / "report.json").read_text())
    elif fmt == "csv":
        assert list(csv.DictReader(io.StringIO(out))) == list(csv.DictReader((rep / "report.csv").open()))
    else:
        assert out == (rep / "report.md").read_text()
        assert "| matcher | apc hard |" in out
    assert "report.md" in err


def test_report_rows_that_differ_by_an_override_are_told_apart_in_the_terminal(cli, tmp_path):
    runs = tmp_path / "runs"
    for name, grasp in (("a", "antipodal"), ("b", "ggcnn")):
        run = fake_run(runs, name, command="rearrange", dataset="sim", setting="cross_instance",
                       matcher="colour_hist", correct=5 if grasp == "ggcnn" else 7, valid=10)
        config = yaml.safe_load((run / "config.yaml").read_text())
        config["robot"] = {"grasp": grasp}
        (run / "config.yaml").write_text(yaml.safe_dump(config))
    code, out, err = cli("report", str(runs), "--out", str(tmp_path / "rep"), "--no-plots")
    assert code == 0, err
    rows = [line for line in out.splitlines() if "colour_hist" in line]
    assert len(rows) == 2
    assert "colour_hist [robot.grasp=antipodal]" in rows[0] and "70.0" in rows[0]
    assert "colour_hist [robot.grasp=ggcnn]" in rows[1] and "50.0" in rows[1]


def _sweep(cli, tmp_path, *extra):
    return cli("run", "-m", *TOY, "n_way=9", "seed=0,1,2", f"hydra.sweep.dir={tmp_path / 'sw'}", *extra)


@pytest.mark.slow
def test_a_sweep_prints_an_error_shared_by_its_jobs_once_with_a_count(cli, toy_plugins, tmp_path):
    code, out, _ = _sweep(cli, tmp_path)
    assert code == 2
    assert out.count("n_way=9 but dataset 'toy' has 8 classes") == 1
    assert "error 1 (3 jobs: 0–2): n_way=9 but dataset 'toy' has 8 classes; use n_way<=8" in out
    assert out.count("failed (error 1)") == 3


@pytest.mark.slow
def test_fail_fast_skips_the_jobs_after_the_first_failure(cli, toy_plugins, tmp_path):
    code, out, _ = _sweep(cli, tmp_path, "--fail-fast", "--format", "json")
    assert code == 2
    records = json.loads(out)
    assert [(r["job"], r["status"]) for r in records] == [(0, "failed"), (1, "skipped"), (2, "skipped")]
    assert records[0]["error"] == "n_way=9 but dataset 'toy' has 8 classes; use n_way<=8"
    assert "seed=1" in records[1]["overrides"] and not any(o.startswith(("hydra", "+hydra"))
                                                           for o in records[1]["overrides"])
    assert not (Path(records[1]["directory"]) / "results.json").exists()
    code, out, _ = _sweep(cli, tmp_path, "--fail-fast")
    assert out.count("skipped (--fail-fast, job 0 failed)") == 2


@pytest.mark.slow
def test_sweep_json_holds_each_finished_jobs_results(cli, toy_plugins, tmp_path):
    code, out, err = cli("run", "-m", *TOY, "seed=0,1", f"hydra.sweep.dir={tmp_path / 'sw'}", "--format", "json")
    assert code == 0, err
    records = json.loads(out)
    assert [r["status"] for r in records] == ["finished", "finished"]
    for r in records:
        assert r["results"] == json.loads((Path(r["directory"]) / "results.json").read_text())


@pytest.mark.slow
def test_importing_the_simulated_world_prints_no_pybullet_banner():
    code = ("import objm_robots.world, objm_robots.panda.env, pybullet; "
            "print('client', pybullet.connect(pybullet.DIRECT))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "pybullet build time" not in proc.stdout + proc.stderr
    assert proc.stdout.strip() == "client 0"  # stdout works again after the import


def test_a_key_value_table_prints_as_csv_with_a_header(capsys):
    from rich.table import Table

    from objm.console import emit_table, formatted

    table = Table(title="objm rearrange", show_header=False)
    table.add_column("")
    table.add_column("")
    table.add_row("[bold]matcher[/]", "ground_truth")
    table.add_row("objects in place", "100.0% (2/2, within 3 cm)")
    with formatted("csv"):
        emit_table(table)
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows == [["field", "value"], ["matcher", "ground_truth"], ["objects in place", "100.0% (2/2, within 3 cm)"]]


def test_classify_as_csv_is_one_table_with_the_whole_set_and_chance_as_rows(capsys):
    from objm.cli.classify_cmd import print_results
    from objm.console import formatted

    per_class = {"mug": {"n": 3, "top1": 2 / 3, "top5": 1.0}, "bowl": {"n": 1, "top1": 0.0, "top5": 1.0}}
    results = {"dataset": "sim", "prompts": "ensemble", "run_dir": "/r", "weights": "pretrained",
               "metrics": {"per_class": per_class, "n_crops": 4, "n_classes": 2, "top1": 0.5, "top5": 1.0,
                           "correct_top1": 2, "correct_top5": 4, "random_top1": 0.5, "random_top5": 1.0}}
    with formatted("csv"):
        print_results(results)
    captured = capsys.readouterr()
    rows = list(csv.reader(io.StringIO(captured.out)))
    assert rows == [["class", "crops", "top-1", "top-5"], ["mug", "3", "66.7%", "100.0%"],
                    ["bowl", "1", "0.0%", "100.0%"], ["(all)", "4", "50.0%", "100.0%"],
                    ["(random guess)", "", "50.0%", "100.0%"]]
    assert "results: /r/results.json" in captured.err


def test_a_sweep_of_open_world_jobs_shows_their_f1_and_no_match_rate_as_csv(capsys):
    from types import SimpleNamespace

    from objm.cli.run_cmd import print_sweep_summary
    from objm.console import formatted

    def job(num: int, metrics: dict) -> SimpleNamespace:
        return SimpleNamespace(_return_value={"metrics": metrics, "run_dir": f"/sw/{num}"},
                               overrides=[f"assigner.threshold={num / 2}"], hydra_cfg=None)

    closed = {"accuracy": 0.75, "correct": 3, "valid": 4, "pairs_predicted": 4, "targets": 4}
    opened = {"accuracy": 0.5, "correct": 2, "valid": 4, "unpartnered": 2, "left_unmatched": 1,
              "no_match_rate": 0.5, "pairs_correct": 2, "pairs_predicted": 4, "precision": 0.5, "partnered": 4,
              "recall": 0.5, "f1": 0.5, "targets": 6}
    with formatted("csv"):
        assert print_sweep_summary([[job(0, closed), job(1, opened)]]) == []
    rows = list(csv.reader(io.StringIO(capsys.readouterr().out)))
    assert rows[0] == ["job", "overrides", "accuracy", "no-match", "precision", "recall", "F1", "directory"]
    assert rows[1] == ["0", "assigner.threshold=0.0", "75.0%  (3/4)", "n/a", "n/a", "n/a", "n/a", "/sw/0"]
    assert rows[2] == ["1", "assigner.threshold=0.5", "50.0%  (2/4)", "50.0%  (1/2)", "50.0%  (2/4)",
                       "50.0%  (2/4)", "50.0%", "/sw/1"]
    with formatted("csv"):  # balanced, fully matched jobs: the accuracy alone, as before
        print_sweep_summary([[job(0, closed)]])
    assert list(csv.reader(io.StringIO(capsys.readouterr().out)))[0] == ["job", "overrides", "accuracy", "directory"]
