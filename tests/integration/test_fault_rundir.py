"""Fault injection on the run directory (issue 11, case 5): a user's folder is never written into,
and one run at a time holds a run directory."""

from __future__ import annotations

import fcntl
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import read_jsonl, run_objm

ARGS = ["dataset=toy", "matcher=colour_hist", "n_way=3", "n_problems=5", "plots=false"]


def test_a_users_folder_is_refused_and_left_untouched(cli, toy_plugins, tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "results.json").write_text('{"my": "numbers"}\n')
    (folder / "notes.txt").write_text("keep\n")
    code, out, err = cli("run", *ARGS, f"hydra.run.dir={folder}")
    assert code == 2
    line = err.strip().splitlines()[-1]
    assert f"hydra.run.dir={folder} is a non-empty folder that is not an objm run directory" in line
    assert "(it holds notes.txt, results.json)" in line and "choose a new or empty directory" in line
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt", "results.json"]  # not even .hydra/
    assert (folder / "results.json").read_text() == '{"my": "numbers"}\n'


def test_a_folder_with_a_config_yaml_of_its_own_is_refused(cli, toy_plugins, tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.yaml").write_text("- not\n- objm\n")
    code, _, err = cli("run", *ARGS, f"hydra.run.dir={folder}")
    assert code == 2 and "holds a config.yaml that is not an objm run's config" in err
    assert (folder / "config.yaml").read_text() == "- not\n- objm\n"


@pytest.mark.slow
def test_empty_folder_hydra_leftovers_and_objm_run_directories_are_accepted(cli, toy_plugins, tmp_path):
    from objm.runs.rundir import refuse_foreign_dir

    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli("run", *ARGS, f"hydra.run.dir={empty}")[0] == 0
    assert cli("run", *ARGS, f"hydra.run.dir={empty}")[0] == 0  # its own run directory: resumes
    leftovers = tmp_path / "crashed"
    (leftovers / ".hydra").mkdir(parents=True)
    (leftovers / "run.log").write_text("started\n")
    refuse_foreign_dir(leftovers)  # what Hydra writes before objm's first file is not foreign
    assert cli("run", *ARGS, f"hydra.run.dir={leftovers}")[0] == 0
    assert not (empty / ".objm.lock").exists()  # the lock goes with its run


def _hold(run_dir: Path, holder: dict) -> int:
    """Take the run directory's lock in this process, as another run would, recording ``holder``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(run_dir / ".objm.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.write(fd, json.dumps(holder).encode())
    return fd


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_held_directory_is_refused_naming_the_holder(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    holder = {"pid": os.getpid(), "host": socket.gethostname(), "started": "2026-12-12T10:00:00+0000",
              "command": "objm run n_problems=300"}
    fd = _hold(run_dir, holder)
    try:
        code, _, err = cli("run", *ARGS, f"hydra.run.dir={run_dir}")
    finally:
        os.close(fd)
    assert code == 1
    line = err.strip().splitlines()[-1]
    assert (f"the run directory {run_dir} is in use by another objm run (pid {os.getpid()} on host "
            f"{socket.gethostname()}, started 2026-12-12T10:00:00+0000, command: objm run n_problems=300)") in line
    assert "wait for it to finish, or choose another hydra.run.dir" in line
    assert not (run_dir / "problems.jsonl").exists() and not (run_dir / "config.yaml").exists()


def test_a_stale_lock_of_a_dead_pid_is_taken_over(cli, toy_plugins, tmp_path):
    # Still flocked (a child that inherited it), but recorded by a pid that no longer runs here.
    run_dir = tmp_path / "run"
    fd = _hold(run_dir, {"pid": _dead_pid(), "host": socket.gethostname(), "started": "x", "command": "objm run"})
    try:
        code, _, err = cli("run", *ARGS, f"hydra.run.dir={run_dir}")
    finally:
        os.close(fd)
    assert code == 0, err
    assert json.loads((run_dir / "results.json").read_text())["n_problems"] == 5


def test_a_lock_file_left_by_a_killed_run_does_not_block(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / ".objm.lock").write_text(json.dumps({"pid": os.getpid(), "host": "elsewhere"}))  # no flock held
    code, _, err = cli("run", *ARGS, f"hydra.run.dir={run_dir}")
    assert code == 0, err


@pytest.mark.slow
def test_two_runs_into_one_directory_at_once(toy_plugins, tmp_path):
    """The second of two concurrent runs stops at once; the first does all the work, once."""
    run_dir = tmp_path / "run"
    args = ["run", "dataset=toy", "matcher=colour_hist", "n_problems=60", "dataset.delay=0.15", "plots=false",
            f"hydra.run.dir={run_dir}"]
    exe = Path(sys.executable).with_name("objm")
    first = subprocess.Popen([str(exe), *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "COLUMNS": "200"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (run_dir / "problems.jsonl").exists():
        time.sleep(0.05)
    second = run_objm(*args)
    _, err_first = first.communicate(timeout=300)
    assert first.returncode == 0, err_first
    assert second.returncode == 1
    assert f"is in use by another objm run (pid {first.pid} on host {socket.gethostname()}" in second.stderr
    assert len(read_jsonl(run_dir / "problems.jsonl")) == 60  # not 119
