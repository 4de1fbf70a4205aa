"""``objm runs``: the table of past runs, their status, filters, order and resume commands."""

from __future__ import annotations

import json
import os
import shlex
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest

# Each test builds several real run directories (objm run in-process): the full run covers them.
pytestmark = pytest.mark.slow

from objm.reports.runs import list_runs, parse_since


def _run(cli, run_dir: Path, *args: str) -> dict:
    code, _out, err = cli("run", "dataset=toy", "n_way=3", *args, f"hydra.run.dir={run_dir}")
    assert code == 0, err
    return json.loads((run_dir / "results.json").read_text())


def _set_created(run_dir: Path, when: datetime) -> dict:
    """Rewrite results.json's ``created`` (runs made in one second need a known order)."""
    results = json.loads((run_dir / "results.json").read_text())
    results["created"] = when.strftime("%Y-%m-%dT%H:%M:%S%z")
    (run_dir / "results.json").write_text(json.dumps(results))
    return results


def _touch(run_dir: Path, when: datetime) -> None:
    for p in run_dir.iterdir():
        if p.is_file():
            os.utime(p, (when.timestamp(), when.timestamp()))


@pytest.fixture
def outputs(cli, toy_plugins, tmp_path):
    """Four runs: two finished (3 and 1 days old), a partial one (2 days) and a damaged one (now)."""
    root = tmp_path / "outputs"
    now = datetime.now(timezone.utc).replace(microsecond=0)
    runs = {}
    runs["colour"] = _run(cli, root / "2026-01-01" / "colour", "matcher=colour_hist", "n_problems=4")
    runs["colour"] = _set_created(root / "2026-01-01" / "colour", now - timedelta(days=3))
    runs["oracle"] = _run(cli, root / "oracle", "matcher=ground_truth", "n_problems=5")
    runs["oracle"] = _set_created(root / "oracle", now - timedelta(days=1))
    partial = root / "partial dir"  # a space: the resume command must quote it
    _run(cli, partial, "matcher=random", "n_problems=6", "seed=3")
    (partial / "results.json").unlink()
    lines = (partial / "problems.jsonl").read_text().splitlines(keepends=True)
    (partial / "problems.jsonl").write_text("".join(lines[:2]))  # killed after two problems
    _touch(partial, now - timedelta(days=2))
    damaged = root / "damaged"
    _run(cli, damaged, "matcher=ground_truth", "n_problems=2")
    (damaged / "results.json").write_text("{garbage")
    return root, runs


def test_rows_status_metric_and_newest_first(cli, outputs):
    root, runs = outputs
    code, out, err = cli("runs", str(root), "--format", "json")
    assert code == 0, err
    rows = json.loads(out)
    by_name = {Path(r["directory"]).name: r for r in rows}
    assert [Path(r["directory"]).name for r in rows] == ["damaged", "oracle", "partial dir", "colour"]

    colour, oracle = by_name["colour"], by_name["oracle"]
    assert colour["status"] == "finished" and colour["command"] == "run" and colour["matcher"] == "colour_hist"
    assert colour["metric"] == "accuracy" and colour["value"] == runs["colour"]["metrics"]["accuracy"]
    assert colour["count"] == 4 and colour["unit"] == "problems"
    assert colour["weights"] == runs["colour"]["weights"] == "none"
    (ended,) = [line for line in (root / "2026-01-01" / "colour" / "run.log").read_text().splitlines()
                if "[objm.job][INFO] finished in" in line]
    assert colour["wall_s"] == float(ended.split("finished in ")[1].split(" s")[0]) and colour["invocations"] == 1
    assert abs(colour["wall_s"] - runs["colour"]["timings_s"]["total"]) < 5  # the job's own clock, plus start-up
    assert colour["dataset"] == "toy" and colour["resume"] is None
    assert oracle["value"] == runs["oracle"]["metrics"]["accuracy"] == 1.0 and oracle["count"] == 5

    partial = by_name["partial dir"]
    assert partial["status"] == "partial" and partial["value"] is None
    assert partial["count"] == 2 and partial["command"] == "run" and partial["matcher"] == "random"
    assert partial["resume"] == ("objm run dataset=toy n_way=3 matcher=random n_problems=6 seed=3 "
                                 + shlex.quote(f"hydra.run.dir={root / 'partial dir'}"))

    damaged = by_name["damaged"]
    assert damaged["status"] == "damaged" and damaged["value"] is None
    assert "results.json is truncated or not JSON" in damaged["reason"]
    assert damaged["resume"].startswith("objm run dataset=toy n_way=3 matcher=ground_truth n_problems=2 ")


def test_table_is_whole_and_names_the_resume_command(cli, outputs):
    root, _ = outputs
    code, out, err = cli("runs", str(root))
    assert code == 0, err
    assert "colour_hist" in out and "ground_truth" in out
    for status in ("finished", "partial", "damaged"):
        assert status in out
    assert "resume: objm run dataset=toy n_way=3 matcher=random n_problems=6 seed=3" in out
    assert out.index("damaged") < out.index("colour_hist")  # newest first


def test_filters(cli, outputs):
    root, _ = outputs

    def names(*args: str) -> list[str]:
        code, out, err = cli("runs", str(root), "--format", "json", *args)
        assert code == 0, err
        return [Path(r["directory"]).name for r in json.loads(out)]

    assert names("--matcher", "ground_truth") == ["damaged", "oracle"]
    assert names("--command", "classify") == []
    assert names("--command", "run", "--matcher", "colour_hist") == ["colour"]
    assert names("--since", "36h") == ["damaged", "oracle"]
    assert names("--since", "60h") == ["damaged", "oracle", "partial dir"]
    today = datetime.now().astimezone().strftime("%Y-%m-%d")
    assert names("--since", today) == ["damaged"]

    code, _, err = cli("runs", str(root), "--since", "yesterday")
    assert code == 2 and "--since 'yesterday' is neither a date nor a span" in err
    code, _, err = cli("runs", str(root), "--command", "sweep")
    assert code == 2 and "--command 'sweep'" in err
    code, _, err = cli("runs", str(root / "nowhere"))
    assert code != 0 and "nowhere is not a directory" in err


def test_resume_command_finishes_the_partial_run(cli, outputs):
    root, _ = outputs
    partial = next(r for r in list_runs([root]) if r.status == "partial")
    argv = shlex.split(partial.resume)
    assert argv[:2] == ["objm", "run"]
    code, _out, err = cli(*argv[1:])
    assert code == 0, err
    results = json.loads((root / "partial dir" / "results.json").read_text())
    assert results["n_problems"] == 6
    after = {Path(r.directory).name: r for r in list_runs([root])}["partial dir"]
    assert after.status == "finished" and after.value == results["metrics"]["accuracy"] and after.resume is None


def test_damaged_config_and_default_folder(cli, outputs, monkeypatch):
    root, _ = outputs
    (root / "oracle" / "config.yaml").write_text("n_way: 3\nn_way: 4\n")  # a duplicate key: which one ran?
    monkeypatch.chdir(root.parent)  # the default DIR is ./outputs
    code, out, err = cli("runs", "--format", "json")
    assert code == 0, err
    oracle = {Path(r["directory"]).name: r for r in json.loads(out)}["oracle"]
    assert oracle["status"] == "damaged" and "duplicate key 'n_way'" in oracle["reason"]
    assert oracle["resume"].startswith("objm run dataset=toy n_way=3 matcher=ground_truth n_problems=5 ")


def test_parse_since():
    now = datetime(2026, 3, 10, 12, 0, tzinfo=timezone.utc)
    assert parse_since("2d", now) == now - timedelta(days=2)
    assert parse_since("6h", now) == now - timedelta(hours=6)
    assert parse_since("30m", now) == now - timedelta(minutes=30)
    assert parse_since("2026-03-01") == datetime(2026, 3, 1).astimezone()
