"""Sweeps through Hydra's launchers (joblib, submitit), and sweep reruns: finished jobs
reused, killed jobs resumed, untrustworthy results.json recomputed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from conftest import read_jsonl, run_objm

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes

# A toy dataset whose problems are built only once `parties` jobs have started them: run
# one after the other, the first job would wait for a second that never starts and fail.
# That proves parallel jobs without measuring time.
BARRIER_SOURCE = '''
import os
import time
from pathlib import Path

from objm.errors import DataError
from objm_toy_plugins import ToyDataset


class BarrierToy(ToyDataset):
    def __init__(self, n_way=4, n_problems=20, barrier="", parties=2, wait_s=120.0):
        super().__init__(n_way=n_way, n_problems=n_problems)
        self.barrier, self.parties, self.wait_s = Path(barrier), parties, wait_s

    def problems(self, seed, *, skip=None):
        self.barrier.mkdir(parents=True, exist_ok=True)
        (self.barrier / str(os.getpid())).write_text("")
        deadline = time.monotonic() + self.wait_s
        while len(list(self.barrier.iterdir())) < self.parties:
            if time.monotonic() > deadline:
                raise DataError(f"only {len(list(self.barrier.iterdir()))} of {self.parties} jobs started: "
                                "the jobs do not run in parallel")
            time.sleep(0.05)
        yield from super().problems(seed, skip=skip)
'''


@pytest.fixture
def barrier_toy(toy_plugins, fake_plugins):
    fake_plugins("objm-barrier-toy", "1.0", {"objm.datasets": {"barrier_toy": "objm_barrier_toy:BarrierToy"}},
                 {"objm_barrier_toy.py": BARRIER_SOURCE})
    return "barrier_toy"


def _jobs(sweep: Path) -> list[dict]:
    return [json.loads((sweep / str(i) / "results.json").read_text()) for i in range(2)]


def _reference(cli, tmp_path: Path, *overrides: str) -> list[dict]:
    """The same two jobs through the basic launcher, in this process."""
    code, _, err = cli("run", "-m", *overrides, f"hydra.sweep.dir={tmp_path / 'basic'}")
    assert code == 0, err
    return _jobs(tmp_path / "basic")


def test_joblib_sweep_runs_jobs_in_parallel_processes(cli, barrier_toy, tmp_path):
    sweep = tmp_path / "joblib"
    args = ["dataset=barrier_toy", "matcher=random,colour_hist", "n_problems=6", "plots=false"]
    proc = run_objm("run", "-m", *args, f"dataset.barrier={tmp_path / 'barrier'}", "hydra/launcher=joblib",
                    "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}", timeout=240)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "objm sweep: 2 job(s)" in proc.stdout
    jobs = _jobs(sweep)
    pids = {job["provenance"]["pid"] for job in jobs}
    assert len(pids) == 2  # two worker processes …
    assert {int(p.name) for p in (tmp_path / "barrier").iterdir()} == pids  # … both inside the barrier at once
    reference = _reference(cli, tmp_path, *args, f"dataset.barrier={tmp_path / 'barrier1'}", "dataset.parties=1")
    assert [j["metrics"] for j in jobs] == [r["metrics"] for r in reference]
    assert [j["choices"]["matcher"] for j in jobs] == ["random", "colour_hist"]


@pytest.mark.timeout(300)
def test_submitit_local_sweep_runs_two_jobs(cli, toy_plugins, tmp_path):
    sweep = tmp_path / "submitit"
    args = ["dataset=toy", "matcher=random,colour_hist", "n_problems=5", "plots=false"]
    proc = run_objm("run", "-m", *args, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5",
                    f"hydra.sweep.dir={sweep}", timeout=280)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    jobs = _jobs(sweep)
    assert len({job["provenance"]["pid"] for job in jobs}) == 2  # one subprocess per job
    assert (sweep / ".submitit").is_dir()
    assert [j["metrics"] for j in jobs] == [r["metrics"] for r in _reference(cli, tmp_path, *args)]


def test_launcher_configs_compose():
    from objm.config.compose import compose, list_groups

    assert {"basic", "joblib", "submitit_local", "submitit_slurm", "slurm"} <= set(list_groups()["hydra/launcher"])
    slurm = compose("run", ["hydra/launcher=slurm", "hydra.launcher.partition=gpu"], with_hydra=True).hydra.launcher
    assert slurm._target_.endswith("submitit_launcher.SlurmLauncher")
    assert (slurm.partition, slurm.gpus_per_node, slurm.max_num_timeout) == ("gpu", 1, 3)
    assert slurm.submitit_folder.endswith("/.submitit/%j")  # under hydra.sweep.dir
    joblib = compose("run", ["hydra/launcher=joblib"], with_hydra=True).hydra.launcher
    assert joblib._target_.endswith("JoblibLauncher")


@pytest.mark.parametrize("name", ["table1_apc", "table1_lvis", "table2_prompts"])
def test_experiment_presets_set_the_papers_protocol(name):
    from objm.config.compose import compose

    cfg = compose("run", [f"experiment={name}"], with_hydra=True)
    assert cfg.dataset._name_ == {"table1_apc": "apc", "table1_lvis": "lvis", "table2_prompts": "apc"}[name]
    if name == "table1_lvis":
        assert (cfg.n_problems, cfg.n_way) == (20000, 8)
        assert cfg.hydra.sweeper.params.n_way == "8,20"
    if name == "table1_apc":
        assert cfg.hydra.sweeper.params["dataset.difficulty"] == "easy,medium,hard,hardest"
    if name.startswith("table1"):
        assert cfg.hydra.sweeper.params.matcher.split(",") == [
            "random", "colour_hist", "alexnet_s", "resnet50_s", "resnet50_g", "clip_visual", "clip_semfeat"]
    assert (Path(__file__).parents[2] / "conf" / "experiment" / f"{name}.yaml").read_text().startswith(
        "# @package _global_")


def test_command_line_sweep_overrides_a_presets_sweep(cli, toy_plugins, tmp_path):
    code, out, err = cli("run", "-m", "experiment=table1_lvis", "dataset=toy", "matcher=random,colour_hist",
                         "n_way=2", "n_problems=2", "plots=false", f"hydra.sweep.dir={tmp_path / 'sweep'}")
    assert code == 0, err
    assert "objm sweep: 2 job(s)" in out


# --- reruns: reuse, resume, recompute ----------------------------------------------------------


SWEEP = ["dataset=toy", "matcher=random,colour_hist", "n_problems=8", "plots=false"]


def test_sweep_rerun_reuses_finished_jobs_and_resumes_a_killed_one(cli, toy_plugins, tmp_path):
    sweep = tmp_path / "sweep"
    code, _, err = cli("run", "-m", *SWEEP, f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    first = _jobs(sweep)
    # Job 1 "killed" after 3 problems: no results.json, a partial (and torn) problems.jsonl.
    (sweep / "1" / "results.json").unlink()
    lines = (sweep / "1" / "problems.jsonl").read_text().splitlines()
    (sweep / "1" / "problems.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:20])

    code, _, err = cli("run", "-m", *SWEEP, f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    again = _jobs(sweep)
    assert again[0]["reused"] is True and again[0]["problems_scored"] == 0
    assert again[0]["created"] == first[0]["created"] and again[0]["timings_s"] == first[0]["timings_s"]
    assert "reused" not in again[1] and again[1]["problems_reused"] == 3 and again[1]["problems_scored"] == 5
    assert [j["metrics"] for j in again] == [j["metrics"] for j in first]
    assert len(read_jsonl(sweep / "1" / "problems.jsonl")) == 8


def test_reused_job_builds_nothing(cli, toy_plugins, tmp_path, monkeypatch):
    args = ["run", "dataset=toy", "matcher=colour_hist", "n_problems=4", f"hydra.run.dir={tmp_path / 'run'}"]
    assert cli(*args)[0] == 0
    import objm.commands.benchmark

    def fail(*_a, **_k):
        raise AssertionError("a finished run must not construct plugins")

    monkeypatch.setattr(objm.commands.benchmark, "build_plugin", fail)
    code, out, err = cli(*args)
    assert code == 0, err
    assert "100.0%" in out


@pytest.mark.parametrize("damage", ["truncated", "metrics_edited", "problem_line_lost"])
def test_untrustworthy_results_are_recomputed_from_problems(cli, toy_plugins, tmp_path, damage):
    run_dir = tmp_path / "run"
    args = ["run", "dataset=toy", "matcher=random", "n_problems=10", "plots=false", f"hydra.run.dir={run_dir}"]
    assert cli(*args)[0] == 0
    results = run_dir / "results.json"
    reference = json.loads(results.read_text())
    if damage == "truncated":
        text = results.read_text()
        results.write_text(text[: len(text) // 3])
    elif damage == "metrics_edited":
        edited = dict(reference, metrics={**reference["metrics"], "correct": reference["metrics"]["correct"] + 1})
        results.write_text(json.dumps(edited))
    else:
        lines = (run_dir / "problems.jsonl").read_text().splitlines()
        (run_dir / "problems.jsonl").write_text("\n".join(lines[1:]) + "\n")

    code, _, err = cli(*args)
    assert code == 0, err
    fixed = json.loads(results.read_text())
    assert "reused" not in fixed
    assert fixed["metrics"] == reference["metrics"] and fixed["n_problems"] == 10
    assert fixed["problems_scored"] == (1 if damage == "problem_line_lost" else 0)  # only what was lost is rebuilt


def test_changing_only_plot_knobs_is_not_another_config(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    assert cli("run", "dataset=toy", "matcher=random", "n_problems=3", "plots=false", f"hydra.run.dir={run_dir}")[0] == 0
    (run_dir / "results.json").unlink()  # unfinished: the rerun goes through resume
    code, _, err = cli("run", "dataset=toy", "matcher=random", "n_problems=3", "plots=true", "plot_problems=2",
                       f"hydra.run.dir={run_dir}")
    assert code == 0, err
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["plot_problems"] == 2  # recorded
    assert json.loads((run_dir / "results.json").read_text())["problems_reused"] == 3
    code, _, err = cli("run", "dataset=toy", "matcher=random", "n_problems=3", "shard=0/2", f"hydra.run.dir={run_dir}")
    assert code == 2 and "holds a run with a different config (shard: None → '0/2')" in err


def test_pid_and_host_are_recorded(cli, toy_plugins, tmp_path):
    assert cli("run", "dataset=toy", "matcher=random", "n_problems=2", "plots=false",
               f"hydra.run.dir={tmp_path / 'run'}")[0] == 0
    prov = json.loads((tmp_path / "run" / "results.json").read_text())["provenance"]
    assert prov["pid"] == os.getpid() and prov["host"]
