"""Fault injection on resume state (issue 11, case 2 and disk full): nothing reused is believed unchecked.

Each test damages a finished run's files as a user, a copy or a full disk could, reruns,
and checks by value that the result equals a clean run's or that the rerun refuses in
one line, leaving the victim file unchanged.
"""

from __future__ import annotations

import errno
import json
from pathlib import Path

import pytest

from conftest import read_jsonl

ARGS = ["dataset=toy", "matcher=flaky", "n_way=4", "n_problems=12", "plots=false"]


def _run(cli, run_dir: Path, *extra: str) -> dict:
    code, _, err = cli("run", *ARGS, *extra, f"hydra.run.dir={run_dir}")
    assert code == 0, err
    return json.loads((run_dir / "results.json").read_text())


def _edit_line(path: Path, index: int, **changes) -> None:
    lines = path.read_text().splitlines()
    record = json.loads(lines[index])
    record.update(changes)
    lines[index] = json.dumps(record, separators=(",", ":"))
    path.write_text("\n".join(lines) + "\n")


def test_lines_are_sealed_with_the_config_and_a_checksum(cli, toy_plugins, tmp_path):
    from objm.runs.resume import seal_ok

    _run(cli, tmp_path / "a")
    _run(cli, tmp_path / "b", "seed=7")
    a, b = read_jsonl(tmp_path / "a" / "problems.jsonl"), read_jsonl(tmp_path / "b" / "problems.jsonl")
    assert all(seal_ok(r) for r in a + b)
    assert len({r["config_hash"] for r in a}) == 1 and a[0]["config_hash"] != b[0]["config_hash"]
    assert a[0]["config_knobs"]["seed"] == 0 and b[0]["config_knobs"]["seed"] == 7
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    assert results["config_hash"] == a[0]["config_hash"]


@pytest.mark.slow
def test_foreign_problems_file_is_refused_in_one_line_naming_both_configs(cli, toy_plugins, tmp_path):
    _run(cli, tmp_path / "s7", "seed=7")
    victim = tmp_path / "s0"
    _run(cli, victim, "seed=0")
    (victim / "problems.jsonl").write_bytes((tmp_path / "s7" / "problems.jsonl").read_bytes())
    (victim / "results.json").unlink()
    before = (victim / "problems.jsonl").read_bytes()

    code, out, err = cli("run", *ARGS, "seed=0", f"hydra.run.dir={victim}")
    assert code == 2
    line = err.strip().splitlines()[-1]
    assert "problems.jsonl holds problems of another config (seed: 7 (file) vs 0 (this run)" in line
    assert "move problems.jsonl away or choose a new hydra.run.dir" in line
    assert (victim / "problems.jsonl").read_bytes() == before  # refused, not rewritten
    assert not (victim / "results.json").exists()  # seed 7's numbers are never reported as seed 0's


@pytest.mark.slow
@pytest.mark.parametrize("edit", ["counts", "consistent_forgery", "labels"])
def test_edited_line_is_rescored_to_the_clean_metrics(cli, toy_plugins, tmp_path, edit):
    from objm.runs.resume import seal

    clean = _run(cli, tmp_path / "clean")
    run_dir = tmp_path / "run"
    _run(cli, run_dir)
    jsonl = run_dir / "problems.jsonl"
    if edit == "counts":  # a hand edit: the checksum no longer holds
        _edit_line(jsonl, 3, correct=99, valid=99)
    else:  # a forgery that re-seals the line: only re-deriving the counts catches it
        lines = jsonl.read_text().splitlines()
        record = json.loads(lines[3])
        if edit == "consistent_forgery":
            record.update(correct=record["valid"] + 1, valid=record["valid"] + 1)
        else:  # relabelled targets: no target has a partner any more, so the claimed counts are false
            record["target_labels"] = ["zz"] * len(record["target"])
        lines[3] = json.dumps(seal(record, record["config_hash"], record["config_knobs"]))
        jsonl.write_text("\n".join(lines) + "\n")
    (run_dir / "results.json").unlink()

    results = _run(cli, run_dir)
    assert results["metrics"] == clean["metrics"]
    assert results["problems_reused"] == 11 and results["problems_scored"] == 1
    lines = read_jsonl(jsonl)
    assert len(lines) == 12 and len({r["id"] for r in lines}) == 12  # the bad line replaced, not duplicated
    assert sum(r["correct"] for r in lines) == clean["metrics"]["correct"]


@pytest.mark.slow
def test_lines_of_an_older_objm_are_untrusted_and_rescored(cli, toy_plugins, tmp_path):
    clean = _run(cli, tmp_path / "clean")
    run_dir = tmp_path / "run"
    _run(cli, run_dir)
    jsonl = run_dir / "problems.jsonl"
    old = [{k: v for k, v in r.items() if k not in ("config_hash", "config_knobs", "check")} for r in read_jsonl(jsonl)]
    old[0]["correct"] = old[0]["valid"] = 4  # an old file's claims are not believed
    jsonl.write_text("".join(json.dumps(r) + "\n" for r in old))
    (run_dir / "results.json").unlink()
    results = _run(cli, run_dir)
    assert results["metrics"] == clean["metrics"]
    assert results["problems_scored"] == 12 and results["problems_reused"] == 0


def test_results_json_is_reused_only_under_the_same_config_hash(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "run"
    first = _run(cli, run_dir)
    assert _run(cli, run_dir)["reused"] is True
    results = json.loads((run_dir / "results.json").read_text())
    results["config_hash"] = "0" * 16
    (run_dir / "results.json").write_text(json.dumps(results))
    again = _run(cli, run_dir)
    assert "reused" not in again  # recomputed from the verified problems.jsonl instead
    assert again["metrics"] == first["metrics"] and again["config_hash"] == first["config_hash"]


def _record(**changes):
    """A consistent 3-way problems.jsonl line (targets a, b, c; sources c, a, b)."""
    rec = {"id": "toy:00001", "source": ["s0", "s1", "s2"], "target": ["t0", "t1", "t2"],
           "source_labels": ["c", "a", "b"], "target_labels": ["a", "b", "c"],
           "source_instances": [None, None, None], "target_instances": [None, None, None], "match_by": "label",
           "assignment": [1, 0, 0], "target_correct": [True, False, True], "correct": 2, "valid": 3}
    rec.update(changes)
    return rec


@pytest.mark.parametrize("changes, why", [
    ({}, None),
    ({"id": "toy:99999"}, "problem id not generated by this config"),
    ({"correct": 3, "target_correct": [True, True, True]}, "counts do not follow from the assignment"),
    ({"correct": 4, "valid": 3}, "counts out of range"),
    ({"correct": 3, "valid": 4}, "counts out of range"),  # valid > targets
    ({"correct": -1}, "counts out of range"),
    ({"assignment": [1, 0, 3]}, "assignment does not fit the problem"),
    ({"assignment": [1, 0]}, "assignment does not fit the problem"),
    ({"source": ["s0", "s0", "s2"]}, "bad crop keys"),
    ({"target_labels": ["a", "b"]}, "labels do not line up with the crop keys"),
    ({"target_correct": [True, True, False]}, "counts do not follow from the assignment"),
])
def test_verify_problem_record(changes, why):
    from objm.runs.resume import verify_problem_record

    assert verify_problem_record(_record(**changes), ids={"toy:00000", "toy:00001"}) == why


def test_verify_problem_record_scored_per_source():
    from objm.runs.resume import verify_problem_record

    # Sources c, a, b choose targets 2, 0, 0: c and a right, b wrong (counts are sources').
    rec = _record(source_assignment=[2, 0, 0], source_correct=[True, True, False], correct=2, valid=3)
    assert verify_problem_record(rec) is None
    assert verify_problem_record({**rec, "correct": 3}) == "counts do not follow from the assignment"
    assert verify_problem_record({**rec, "source_assignment": [2, 0, 5]}) == "assignment does not fit the problem"


def test_predictions_are_sealed_and_verified(tmp_path):
    from objm.commands.classify import _read_predictions
    from objm.errors import ConfigError
    from objm.runs.resume import config_hash, config_knobs, seal

    classes = ["a", "b", "c"]
    mine = {"seed": 0, "matcher": {"_name_": "clip_semfeat"}}
    tie = (config_hash(mine), config_knobs(mine))
    good = {"key": "k1", "label": "b", "rank": 2,
            "predictions": [{"label": "a", "score": 0.9}, {"label": "b", "score": 0.5}, {"label": "c", "score": 0.1}]}
    bad_rank = {**good, "key": "k2", "rank": 1}  # rank 1 but its top prediction is "a"
    unsealed = {**good, "key": "k3"}
    path = tmp_path / "predictions.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in (seal(good, *tie), seal(bad_rank, *tie), unsealed)))
    assert list(_read_predictions(path, classes, tie)) == ["k1"]
    assert len(read_jsonl(path)) == 1  # the others dropped, to be classified again

    other = {"seed": 3, "matcher": {"_name_": "clip_semfeat"}}
    path.write_text(json.dumps(seal(good, config_hash(other), config_knobs(other))) + "\n")
    before = path.read_bytes()
    with pytest.raises(ConfigError, match=r"predictions of another config \(seed: 3 \(file\) vs 0 \(this run\)"):
        _read_predictions(path, classes, tie)
    assert path.read_bytes() == before


def test_episodes_are_tied_to_the_config(tmp_path):
    from objm.errors import ConfigError
    from objm.runs.resume import config_hash, config_knobs, seal
    from objm_robots.runner import read_episodes

    mine, other = {"seed": 0, "episodes": 2}, {"seed": 1, "episodes": 2}
    tie = (config_hash(mine), config_knobs(mine))
    ep = {"episode": 0, "n_objects": 2, "objects_in_place": 1, "matching": {"correct": 2, "valid": 2},
          "objects": [{"success": True}, {"success": False}]}
    path = tmp_path / "episodes.jsonl"
    rows = [seal(ep, *tie), seal({**ep, "episode": 1, "objects_in_place": 2}, *tie), {**ep, "episode": 2}]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert list(read_episodes(path, tie)) == [0]  # 1 does not add up, 2 is unsealed: both run again
    path.write_text(json.dumps(seal(ep, config_hash(other), config_knobs(other))) + "\n")
    with pytest.raises(ConfigError, match=r"episodes of another config \(seed: 1 \(file\) vs 0 \(this run\)"):
        read_episodes(path, tie)


def _enospc_after(monkeypatch, calls: int):
    """Make the ``calls``+1-th log write fail half way with ENOSPC (a full disk)."""
    import os

    import objm.io.atomic

    real = objm.io.atomic.write_all
    seen = {"n": 0}

    def write_all(fd, data):
        seen["n"] += 1
        if seen["n"] > calls:
            os.write(fd, data[: len(data) // 2])  # a torn, partial write
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    monkeypatch.setattr(objm.io.atomic, "write_all", write_all)
    return real


def test_disk_full_while_writing_problems_is_one_line_and_loses_nothing(cli, toy_plugins, tmp_path, monkeypatch):
    import objm.io.atomic
    import objm.runs.rundir

    clean = _run(cli, tmp_path / "clean")
    run_dir = tmp_path / "run"
    monkeypatch.setattr(objm.runs.rundir, "FLUSH_EVERY", 4)
    monkeypatch.setattr(objm.runs.rundir, "FLUSH_SECONDS", 1e9)  # batches by count only, however slow the machine
    real = _enospc_after(monkeypatch, 2)  # 8 problems saved, the third batch hits a full disk
    code, _, err = cli("run", *ARGS, f"hydra.run.dir={run_dir}")
    assert code == 1
    line = err.strip().splitlines()[-1]
    assert f"cannot write {run_dir / 'problems.jsonl'}: no space left on device; nothing already saved is lost" in line
    assert "Traceback" not in err
    assert len(read_jsonl(run_dir / "problems.jsonl")) == 8  # whole lines only: the torn batch was cut off
    assert not (run_dir / "results.json").exists()

    monkeypatch.setattr(objm.io.atomic, "write_all", real)  # space freed: the same command resumes
    results = _run(cli, run_dir)
    assert results["metrics"] == clean["metrics"]
    assert results["problems_reused"] == 8 and results["problems_scored"] == 4


def test_disk_full_while_writing_results_is_one_line_and_loses_nothing(cli, toy_plugins, tmp_path, monkeypatch):
    import objm.runs.rundir

    clean = _run(cli, tmp_path / "clean")
    run_dir = tmp_path / "run"

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    real = objm.runs.rundir.atomic_write_json
    monkeypatch.setattr(objm.runs.rundir, "atomic_write_json", full)
    code, _, err = cli("run", *ARGS, f"hydra.run.dir={run_dir}")
    assert code == 1
    line = err.strip().splitlines()[-1]
    assert f"cannot write {run_dir / 'results.json'}: no space left on device; nothing scored is lost" in line
    assert len(read_jsonl(run_dir / "problems.jsonl")) == 12

    monkeypatch.setattr(objm.runs.rundir, "atomic_write_json", real)
    results = _run(cli, run_dir)
    assert results["metrics"] == clean["metrics"] and results["problems_scored"] == 0


def test_append_line_on_a_full_disk_keeps_whole_lines(tmp_path, monkeypatch):
    from objm.errors import OutputError
    from objm.io.atomic import append_line

    path = tmp_path / "episodes.jsonl"
    append_line(path, '{"episode": 0}')
    _enospc_after(monkeypatch, 0)
    with pytest.raises(OutputError, match=r"episodes.jsonl: no space left on device; the lines written before"):
        append_line(path, '{"episode": 1, "objects": []}')
    assert path.read_text() == '{"episode": 0}\n'
