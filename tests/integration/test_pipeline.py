"""The run pipeline and its run directory: contents, atomicity, resume, sweeps."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import read_jsonl, run_objm


def _run(cli, *args):
    code, out, err = cli("run", *args)
    assert code == 0, err
    return out


def test_run_directory_holds_what_design_promises(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    out = _run(cli, "dataset=toy", "matcher=ground_truth", "n_way=3", "n_problems=7", f"hydra.run.dir={run_dir}")
    assert f"results: {run_dir}/results.json" in out
    assert {"config.yaml", "overrides.yaml", "results.json", "problems.jsonl"} <= {p.name for p in run_dir.iterdir()}

    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert config["n_way"] == 3 and config["dataset"]["n_way"] == 3  # resolved interpolation
    assert config["matcher"]["_name_"] == "ground_truth"
    assert "hydra" not in config
    # The task's overrides (Hydra's own, like hydra.run.dir, are in .hydra/overrides.yaml).
    assert yaml.safe_load((run_dir / "overrides.yaml").read_text()) == [
        "dataset=toy", "matcher=ground_truth", "n_way=3", "n_problems=7"]

    results = json.loads((run_dir / "results.json").read_text())
    assert results["metrics"] == {"accuracy": 1.0, "correct": 21, "valid": 21,
                                  # Balanced and fully matched: the open-world figures agree with it.
                                  "targets": 21, "partnered": 21, "unpartnered": 0, "pairs_predicted": 21,
                                  "pairs_correct": 21, "left_unmatched": 0, "correct_match_rate": 1.0,
                                  "no_match_rate": None, "precision": 1.0, "recall": 1.0, "f1": 1.0,
                                  "open_accuracy": 1.0}
    assert results["n_problems"] == 7 and results["seed"] == 0
    assert results["weights"] == "none"
    assert results["provenance"]["versions"]["objm"]
    assert set(results["timings_s"]) >= {"problems", "similarity", "assignment", "total"}

    lines = read_jsonl(run_dir / "problems.jsonl")
    assert [r["id"] for r in lines] == [f"toy:{i:05d}" for i in range(7)]
    first = lines[0]
    for field in ("id", "source", "target", "source_labels", "target_labels", "assignment", "correct", "valid"):
        assert field in first
    assert len(first["source"]) == len(first["target"]) == 3
    # The oracle assigns every target the source with its label.
    assert [first["source_labels"][a] for a in first["assignment"]] == first["target_labels"]


def test_metrics_are_micro_averaged_over_problems(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    _run(cli, "dataset=toy", "matcher=random", "n_way=4", "n_problems=40", f"hydra.run.dir={run_dir}")
    lines = read_jsonl(run_dir / "problems.jsonl")
    results = json.loads((run_dir / "results.json").read_text())
    correct = sum(r["correct"] for r in lines)
    valid = sum(r["valid"] for r in lines)
    assert valid == 160
    assert results["metrics"]["correct"] == correct
    assert results["metrics"]["accuracy"] == pytest.approx(correct / valid)
    # Every line's score agrees with its own assignment and labels.
    for r in lines:
        hits = sum(r["source_labels"][a] == t for a, t in zip(r["assignment"], r["target_labels"]) if a >= 0)
        assert hits == r["correct"]


@pytest.mark.slow
def test_same_seed_same_results_different_seed_differs(cli, toy_plugins, tmp_path):
    def run(seed, name):
        _run(cli, "dataset=toy", "matcher=random", "n_problems=30", f"seed={seed}", f"hydra.run.dir={tmp_path / name}")
        return json.loads((tmp_path / name / "results.json").read_text())["metrics"], \
            [r["assignment"] for r in read_jsonl(tmp_path / name / "problems.jsonl")]

    a, b, c = run(3, "a"), run(3, "b"), run(4, "c")
    assert a == b
    assert a[1] != c[1]


@pytest.mark.slow
def test_interrupted_run_resumes_to_identical_metrics(cli, toy_plugins, tmp_path, monkeypatch):
    args = ["dataset=toy", "matcher=flaky", "n_way=4", "n_problems=25"]
    _run(cli, *args, f"hydra.run.dir={tmp_path / 'full'}")
    full = json.loads((tmp_path / "full" / "results.json").read_text())

    import objm_toy_plugins

    part = tmp_path / "part"
    monkeypatch.setattr(objm_toy_plugins.FlakyMatcher, "calls", 0)
    monkeypatch.setattr(objm_toy_plugins.FlakyMatcher, "interrupt_at", 11)  # Ctrl-C during problem 11
    code, _, err = cli("run", *args, f"hydra.run.dir={part}")
    assert code == 130
    assert not (part / "results.json").exists()  # nothing that looks complete
    assert len(read_jsonl(part / "problems.jsonl")) == 10  # what was done is kept

    monkeypatch.setattr(objm_toy_plugins.FlakyMatcher, "interrupt_at", 0)
    _run(cli, *args, f"hydra.run.dir={part}")  # the same command again
    resumed = json.loads((part / "results.json").read_text())
    assert resumed["metrics"] == full["metrics"]
    assert resumed["n_problems"] == 25
    assert resumed["problems_reused"] == 10 and resumed["problems_scored"] == 15
    ids = [r["id"] for r in read_jsonl(part / "problems.jsonl")]
    assert sorted(ids) == sorted(set(ids)) and len(ids) == 25


def test_resume_refuses_a_directory_with_another_config(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    _run(cli, "dataset=toy", "matcher=flaky", "n_problems=4", f"hydra.run.dir={run_dir}")
    before = (run_dir / "results.json").read_bytes()
    code, _, err = cli("run", "dataset=toy", "matcher=flaky", "matcher.scale=2", "n_problems=4",
                       f"hydra.run.dir={run_dir}")
    assert code == 2
    assert "holds a run with a different config (matcher.scale: 1.0 → 2)" in err
    assert "choose a new hydra.run.dir" in err
    assert (run_dir / "results.json").read_bytes() == before  # nothing computed is lost
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["matcher"]["scale"] == 1.0


def test_rerun_of_a_finished_run_scores_nothing(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    args = ["dataset=toy", "matcher=colour_hist", "n_problems=6", f"hydra.run.dir={run_dir}"]
    _run(cli, *args)
    first = json.loads((run_dir / "results.json").read_text())
    _run(cli, *args)
    second = json.loads((run_dir / "results.json").read_text())
    assert second["metrics"] == first["metrics"]
    assert second["problems_scored"] == 0 and second["problems_reused"] == 6


@pytest.mark.slow
def test_killed_process_resumes_to_identical_metrics(toy_plugins, tmp_path):
    """A real SIGKILL part way through, then the same command again."""
    args = ["run", "dataset=toy", "matcher=colour_hist", "n_problems=60", "dataset.delay=0.05"]
    ref = run_objm(*args, f"hydra.run.dir={tmp_path / 'ref'}", "dataset.delay=0")
    assert ref.returncode == 0, ref.stderr
    # dataset.delay is part of the config: the reference run must use the same value.
    ref = run_objm(*args, f"hydra.run.dir={tmp_path / 'ref2'}")
    assert ref.returncode == 0, ref.stderr

    run_dir = tmp_path / "killed"
    exe = Path(sys.executable).with_name("objm")
    proc = subprocess.Popen([str(exe), *args, f"hydra.run.dir={run_dir}"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=os.environ.copy())
    jsonl = run_dir / "problems.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not jsonl.exists() or len(jsonl.read_text().splitlines()) < 5):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(jsonl.read_text().splitlines())
    assert 5 <= done_before < 60
    assert not (run_dir / "results.json").exists()

    again = run_objm(*args, f"hydra.run.dir={run_dir}")
    assert again.returncode == 0, again.stderr
    resumed = json.loads((run_dir / "results.json").read_text())
    reference = json.loads((tmp_path / "ref2" / "results.json").read_text())
    assert resumed["metrics"] == reference["metrics"]
    assert resumed["problems_reused"] >= done_before - 1
    assert len(read_jsonl(jsonl)) == 60


@pytest.mark.slow
def test_truncated_problem_line_is_dropped_and_recomputed(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    args = ["dataset=toy", "matcher=colour_hist", "n_problems=12", f"hydra.run.dir={run_dir}"]
    _run(cli, *args)
    reference = json.loads((run_dir / "results.json").read_text())["metrics"]
    jsonl = run_dir / "problems.jsonl"
    lines = jsonl.read_text().splitlines()
    jsonl.write_text("\n".join(lines[:5]) + "\n" + lines[5][: len(lines[5]) // 2])  # killed mid-write
    (run_dir / "results.json").unlink()
    _run(cli, *args)
    results = json.loads((run_dir / "results.json").read_text())
    assert results["metrics"] == reference
    assert results["problems_reused"] == 5
    assert len(read_jsonl(jsonl)) == 12  # every line parses again


@pytest.mark.slow
def test_multirun_sweeps_into_one_directory_per_job(cli, toy_plugins, tmp_path):
    sweep = tmp_path / "sweep"
    out = _run(cli, "-m", "dataset=toy", "matcher=random,colour_hist", "n_way=2,4", "n_problems=5",
               f"hydra.sweep.dir={sweep}")
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir())
    assert [p.name for p in jobs] == ["0", "1", "2", "3"]
    seen = set()
    for job in jobs:
        cfg = yaml.safe_load((job / "config.yaml").read_text())
        results = json.loads((job / "results.json").read_text())
        seen.add((cfg["matcher"]["_name_"], cfg["n_way"]))
        assert results["metrics"]["valid"] == 5 * cfg["n_way"]
    assert seen == {("random", 2), ("random", 4), ("colour_hist", 2), ("colour_hist", 4)}
    assert "objm sweep: 4 job(s)" in out


@pytest.mark.slow
def test_multirun_range_sweep(cli, toy_plugins, tmp_path):
    sweep = tmp_path / "sweep"
    _run(cli, "-m", "dataset=toy", "matcher=random", "seed=range(0,3)", "n_problems=3", f"hydra.sweep.dir={sweep}")
    seeds = sorted(json.loads((sweep / str(i) / "results.json").read_text())["seed"] for i in range(3))
    assert seeds == [0, 1, 2]


@pytest.mark.slow
def test_failed_sweep_job_does_not_stop_the_others(cli, toy_plugins, tmp_path):
    sweep = tmp_path / "sweep"
    code, out, err = cli("run", "-m", "dataset=toy", "matcher=random", "n_way=20,2", "n_problems=3",
                         f"hydra.sweep.dir={sweep}")
    assert code == 2
    assert "n_way<=8" in out  # the failed job's line in the sweep table
    assert json.loads((sweep / "1" / "results.json").read_text())["n_way"] == 2
    assert not (sweep / "0" / "results.json").exists()


def test_results_file_is_validated_before_it_is_trusted(tmp_path):
    from objm.errors import DataError
    from objm.runs.rundir import read_results

    path = tmp_path / "results.json"
    path.write_text('{"metrics": {"accuracy": 0.5, "correct": 1')
    with pytest.raises(DataError, match="not a valid results file"):
        read_results(path)
    path.write_text('{"metrics": {"accuracy": 0.5}, "n_problems": 1}')
    with pytest.raises(DataError, match="lacks metrics"):
        read_results(path)


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    from objm.io.atomic import atomic_open, atomic_write_text

    path = tmp_path / "f.txt"
    atomic_write_text(path, "old")
    with pytest.raises(RuntimeError):
        with atomic_open(path) as fh:
            fh.write("new, half")
            raise RuntimeError("crash")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temp file left behind


def test_unbuildable_problems_are_recorded_and_the_run_goes_on(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    _run(cli, "dataset=toy", "matcher=ground_truth", "n_problems=40", "dataset.fail_every=20",
         "max_failure_rate=0.1", f"hydra.run.dir={run_dir}")
    failures = read_jsonl(run_dir / "failures.jsonl")
    assert failures == [{"id": "toy:00019", "reason": "cannot read image", "path": "/data/19.png"},
                        {"id": "toy:00039", "reason": "cannot read image", "path": "/data/39.png"}]
    results = json.loads((run_dir / "results.json").read_text())
    assert results["failures"] == 2 and results["n_problems"] == 38


def test_too_many_unbuildable_problems_abort_the_run(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    code, _, err = cli("run", "dataset=toy", "matcher=ground_truth", "n_problems=40", "dataset.fail_every=2",
                       "max_failure_rate=0.05", f"hydra.run.dir={run_dir}")
    assert code == 1
    assert "problem(s) could not be built, more than max_failure_rate=0.05 allows" in err
    assert str(run_dir / "failures.jsonl") in err
    assert not (run_dir / "results.json").exists()
    failures = read_jsonl(run_dir / "failures.jsonl")
    assert len(failures) >= 3  # 40 * 0.05 = 2 allowed
    # The good problems built before the abort are scored and kept.
    kept = read_jsonl(run_dir / "problems.jsonl")
    assert len(kept) >= 3 and all(int(r["id"][4:]) % 2 == 0 for r in kept)


def test_max_failure_rate_zero_allows_no_failure(cli, toy_plugins, tmp_path):
    args = ["dataset=toy", "matcher=ground_truth", "n_problems=20", "dataset.fail_every=20"]  # one failure
    code, _, err = cli("run", *args, "max_failure_rate=0", f"hydra.run.dir={tmp_path / 'zero'}")
    assert code == 1
    assert "1 problem(s) could not be built, more than max_failure_rate=0.0 allows" in err
    assert not (tmp_path / "zero" / "results.json").exists()
    # Any positive rate still allows at least one.
    _run(cli, *args, "max_failure_rate=0.01", f"hydra.run.dir={tmp_path / 'some'}")
    assert json.loads((tmp_path / "some" / "results.json").read_text())["failures"] == 1


@pytest.mark.parametrize("seed", [2**64, 2**32, -1, "abc"])
def test_seed_out_of_range_is_a_one_line_error(cli, toy_plugins, tmp_path, seed):
    code, _, err = cli("run", "dataset=toy", "matcher=random", "n_problems=2", f"seed={seed}",
                       f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 2
    wraps = ": a larger seed would wrap around to the problems of a smaller one" if seed in (2**64, 2**32) else ""
    assert err.strip().splitlines()[-1] == (
        f"error: seed must be an integer in 0…4294967295 (2**32 - 1), got {seed!r}{wraps} — e.g. seed=0")
    assert not (tmp_path / "run" / "config.yaml").exists()


def test_largest_seed_is_accepted():
    from omegaconf import OmegaConf

    from objm.config.knobs import MAX_SEED, validate_knobs

    assert validate_knobs(OmegaConf.create({"n_way": 2, "n_problems": 1, "seed": MAX_SEED})).seed == 2**32 - 1


@pytest.mark.parametrize("override, message", [
    ("n_way=abc", "n_way must be an integer >= 1, got 'abc'"),
    ("seed=18446744073709551616", "seed must be an integer in 0…4294967295"),
    ("max_failure_rate=2", "max_failure_rate must be a fraction in [0, 1]"),
])
def test_config_show_validates_knobs_as_run_does(cli, toy_plugins, override, message):
    code, out, err = cli("config", "show", override)
    assert code == 2
    assert message in err and out == ""
