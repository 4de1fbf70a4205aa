"""The one results header (objm.runs.header) and the one stage timer (objm.runs.timer)."""

from __future__ import annotations

import os
import socket
import time
from types import SimpleNamespace

import pytest

from objm.runs.header import results_header, weights_identity
from objm.runs.provenance import provenance
from objm.runs.rundir import RESULTS_SCHEMA_VERSION
from objm.runs.timer import StageTimer


class _Model:
    weights_identity = "sha256:abc"


class _Untrained:
    weights_identity = None


def test_weights_identity_reads_model_backed_plugins_and_says_none_otherwise():
    assert weights_identity(_Model()) == "sha256:abc"
    assert weights_identity(_Untrained()) == "none"
    assert weights_identity(object()) == "none"
    assert weights_identity(None) == "none"


def test_header_holds_every_key_with_pid_and_host(tmp_path):
    header = results_header("run", seed=7, model=_Model(), choices={"matcher": "colour_hist"}, config_hash="h1",
                            run_dir=tmp_path / "r", device="cpu", timings={"total": 1.5})
    assert list(header) == ["schema_version", "command", "status", "config_hash", "seed", "device", "choices",
                            "weights", "timings_s", "run_dir", "created", "provenance"]
    assert header["schema_version"] == RESULTS_SCHEMA_VERSION and header["command"] == "run"
    assert header["status"] == "complete" and header["config_hash"] == "h1" and header["seed"] == 7
    assert header["choices"] == {"matcher": "colour_hist"} and header["weights"] == "sha256:abc"
    assert header["timings_s"] == {"total": 1.5} and header["run_dir"] == str((tmp_path / "r").resolve())
    time.strptime(header["created"], "%Y-%m-%dT%H:%M:%S%z")
    prov = header["provenance"]
    assert prov["pid"] == os.getpid() and prov["host"] == socket.gethostname()
    assert {k: prov[k] for k in ("versions", "git_revision", "python", "platform")} == provenance()


def test_header_leaves_out_what_a_command_does_not_have():
    header = results_header("rearrange", seed=0)
    assert "device" not in header and "timings_s" not in header and "config_hash" not in header
    assert "run_dir" not in header and header["choices"] == {} and header["weights"] == "none"


def test_stage_timer_sums_laps_blocks_and_added_seconds(monkeypatch):
    clock = iter([0.0, 2.0, 3.0, 10.0, 10.5, 20.0, 21.0, 22.0, 30.0])
    monkeypatch.setattr("objm.runs.timer.time", SimpleNamespace(perf_counter=lambda: next(clock)))
    timer = StageTimer(("prepare",))  # made at 0
    timer.lap("problems")  # 0 → 2
    timer.lap("scoring")  # 2 → 3
    timer.restart_lap()  # at 10: 3 → 10 counts to no stage
    timer.lap("problems")  # 10 → 10.5
    with timer.time("plots"):  # 20 → 21
        pass
    timer.add("problems", 0.25)
    assert timer.seconds == {"prepare": 0.0, "problems": 2.75, "scoring": 1.0, "plots": 1.0}
    assert timer.elapsed() == 22.0
    assert StageTimer().rounded() == {}


def test_stage_timer_block_counts_when_it_raises():
    timer = StageTimer()
    with pytest.raises(ValueError), timer.time("embed"):
        raise ValueError("x")
    assert set(timer.seconds) == {"embed"} and timer.seconds["embed"] >= 0
