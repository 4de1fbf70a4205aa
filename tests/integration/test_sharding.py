"""shard=i/n: deterministic splits whose merge (objm report) equals the unsharded run exactly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import read_jsonl

# A toy dataset that numbers its problems (problem_id + n_problems, like sim, apc, lvis and
# folder) and reports how many it built, so a test can see other shards' problems unbuilt.
INDEXED_SOURCE = '''
from objm_toy_plugins import ToyDataset


class IndexedToy(ToyDataset):
    def __init__(self, n_way=4, n_problems=20):
        super().__init__(n_way=n_way, n_problems=n_problems)

    def problem_id(self, index):
        return f"toy:{index:05d}"

    def stats(self):
        return {"built": self.built}
'''


@pytest.fixture
def indexed_toy(toy_plugins, fake_plugins):
    fake_plugins("objm-indexed-toy", "1.0", {"objm.datasets": {"indexed_toy": "objm_indexed_toy:IndexedToy"}},
                 {"objm_indexed_toy.py": INDEXED_SOURCE})
    return "indexed_toy"


def _run(cli, *args) -> dict:
    code, _, err = cli("run", *args)
    assert code == 0, err
    run_dir = next(a.split("=", 1)[1] for a in args if a.startswith("hydra.run.dir="))
    return json.loads((Path(run_dir) / "results.json").read_text())


def _merged(*dirs: Path):
    from objm.reports.collect import collect

    runs, skipped, _ = collect(dirs)
    assert not skipped
    assert len(runs) == 1, [r.paths for r in runs]
    return runs[0]


@pytest.mark.slow
@pytest.mark.parametrize("dataset", ["toy", "indexed_toy"])
def test_shards_merge_into_exactly_the_unsharded_metrics(cli, toy_plugins, indexed_toy, tmp_path, dataset):
    args = [f"dataset={dataset}", "matcher=random", "n_way=5", "n_problems=11", "plots=false"]
    full = _run(cli, *args, f"hydra.run.dir={tmp_path / 'full'}")
    shards = [_run(cli, *args, f"shard={i}/2", f"hydra.run.dir={tmp_path / f's{i}'}") for i in range(2)]

    assert [s["shard"] for s in shards] == ["0/2", "1/2"] and full["shard"] is None
    assert [s["n_problems"] for s in shards] == [6, 5]  # problems 0,2,…,10 and 1,3,…,9
    ids = [[r["id"] for r in read_jsonl(tmp_path / f"s{i}" / "problems.jsonl")] for i in range(2)]
    assert ids[0] == [f"toy:{k:05d}" for k in range(0, 11, 2)]
    assert ids[1] == [f"toy:{k:05d}" for k in range(1, 11, 2)]
    # Each shard's records are the unsharded run's records of those problems.
    by_id = {r["id"]: r for r in read_jsonl(tmp_path / "full" / "problems.jsonl")}
    for i in range(2):
        for rec in read_jsonl(tmp_path / f"s{i}" / "problems.jsonl"):
            assert rec == by_id[rec["id"]]

    merged = _merged(tmp_path / "s0", tmp_path / "s1")
    assert merged.metrics == full["metrics"]  # exact, accuracy included
    assert merged.n_problems == full["n_problems"] == 11
    assert merged.shards == 2 and merged.complete and not merged.approximate


def test_other_shards_problems_are_never_built(cli, indexed_toy, tmp_path):
    results = _run(cli, "dataset=indexed_toy", "matcher=colour_hist", "n_problems=12", "shard=1/3", "plots=false",
                   f"hydra.run.dir={tmp_path / 'run'}")
    assert results["n_problems"] == 4
    assert results["dataset_stats"] == {"built": 4}  # problems 1, 4, 7, 10 only
    assert results["dataset_problems"] == 12


@pytest.mark.slow
def test_sharded_sim_runs_merge_into_the_unsharded_run(cli, tmp_path):
    """The default dataset, whose shards skip other shards' renders by problem id."""
    args = ["dataset=sim", "matcher=colour_hist", "n_way=3", "n_problems=4", "dataset.image_size=[160,120]",
            "dataset.difficulty=hard", "plots=false"]
    full = _run(cli, *args, f"hydra.run.dir={tmp_path / 'full'}")
    for i in range(2):
        _run(cli, *args, f"shard={i}/2", f"hydra.run.dir={tmp_path / f's{i}'}")
    assert [r["id"] for r in read_jsonl(tmp_path / "s1" / "problems.jsonl")] == ["sim:000001", "sim:000003"]
    merged = _merged(tmp_path / "s0", tmp_path / "s1")
    assert merged.metrics == full["metrics"] and merged.n_problems == full["n_problems"]
    assert full["metrics"]["valid"] > 0


@pytest.mark.slow
def test_report_merges_shards_and_flags_a_missing_one(cli, toy_plugins, tmp_path):
    args = ["-m", "dataset=toy", "matcher=colour_hist", "n_problems=9", "plots=false"]
    code, _, err = cli("run", *args, "shard=0/3,1/3,2/3", f"hydra.sweep.dir={tmp_path / 'sweep'}")
    assert code == 0, err
    full = _run(cli, *args[1:], f"hydra.run.dir={tmp_path / 'full'}")

    code, out, err = cli("report", str(tmp_path / "sweep"), "--out", str(tmp_path / "rep"), "--no-plots")
    assert code == 0, err
    cell = json.loads((tmp_path / "rep" / "report.json").read_text())["cells"][0]
    assert cell["value"] == full["metrics"]["accuracy"]
    assert (cell["correct"], cell["valid"], cell["n_problems"]) == (full["metrics"]["correct"],
                                                                    full["metrics"]["valid"], 9)
    assert cell["shards"] == 3 and cell["flags"] == []

    (tmp_path / "sweep" / "1" / "results.json").unlink()  # a shard that never finished
    code, out, err = cli("report", str(tmp_path / "sweep"), "--out", str(tmp_path / "rep2"), "--no-plots")
    assert code == 0, err
    cell = json.loads((tmp_path / "rep2" / "report.json").read_text())["cells"][0]
    assert cell["flags"] == ["partial"] and cell["missing_shards"] == [1]
    assert "shard(s) 1/3 missing" in err
    assert "†" in (tmp_path / "rep2" / "report.md").read_text()


@pytest.mark.parametrize(("value", "message"), [
    ("2/2", "shard=2/2 is out of range: need 0 <= i < n"),
    ("0/0", "shard=0/0 is out of range"),
    ("half", "shard must be 'i/n' (job i of n jobs), got 'half'"),
    ("1", "shard must be 'i/n' (job i of n jobs), got 1"),
])
def test_invalid_shard_is_a_one_line_error(cli, toy_plugins, tmp_path, value, message):
    code, _, err = cli("run", "dataset=toy", f"shard={value}", f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "results.json").exists()


def test_parse_shard():
    from objm.runs.sharding import parse_shard

    assert parse_shard(None) is None
    assert parse_shard("0/1") == (0, 1)
    assert parse_shard(" 3 / 4 ") == (3, 4)
