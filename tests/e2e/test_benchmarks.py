"""The performance report's machinery (``benchmarks/run_all.py``) on fake benchmarks, and
``benchmarks/gpu_check.py``'s CPU fallback: scripts run as users run them, files read back.
No test here asserts a time: figures are whatever the fakes say, or only checked to exist."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

pytestmark = pytest.mark.slow  # subprocesses (each benchmark runs in its own)

RUN_ALL = REPO / "benchmarks" / "run_all.py"

FAKE = '''
from _common import Goal, Record


def run(quick: bool):
    return [Record("stage time", 2.0 if quick else 3.0, "s", Goal("< 5 s", 5.0, "<"), ratio=0.4,
                   ratio_of="time / goal", notes="fake | piped"),
            Record("throughput", 100.0, "crops/s", Goal("objm / bare >= 0.9", 0.9, ">=", "ratio"), ratio=0.5,
                   ratio_of="objm / bare")]


if __name__ == "__main__":
    from _common import print_records

    print_records(run(quick=True))
'''
NEEDS_DEPENDENCY = "def run(quick: bool):\n    import objm_no_such_module_xyz  # noqa: F401\n"
BROKEN = "def run(quick: bool):\n    raise RuntimeError('the fake broke')\n"
SKIPS = "from _common import Skip\n\n\ndef run(quick):\n    raise Skip('no CUDA device: GPU figures unmeasured')\n"
NOT_A_BENCHMARK = "def measure():\n    return []\n"


def _run_all(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(RUN_ALL), *args], capture_output=True, text=True, timeout=300,
                          cwd=str(REPO))


@pytest.fixture
def fakes(tmp_path: Path) -> Path:
    folder = tmp_path / "bench"
    folder.mkdir()
    for name, text in (("fake_speed", FAKE), ("needs_dep", NEEDS_DEPENDENCY), ("broken", BROKEN),
                       ("gpu_only", SKIPS), ("helper_module", NOT_A_BENCHMARK), ("_private", FAKE)):
        (folder / f"{name}.py").write_text(text)
    return folder


def _rows(markdown: str) -> dict[str, list[str]]:
    """Table rows by their first cell (the header and the rule left out)."""
    rows = {}
    for line in markdown.splitlines():
        if line.startswith("| ") and not line.startswith(("| benchmark", "|---")):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            rows[cells[0]] = cells[1:]
    return rows


def test_run_all_runs_every_script_with_run_reports_skips_and_failures_and_writes_json_and_markdown(fakes, tmp_path):
    out = tmp_path / "results"
    proc = _run_all("--quick", "--benchmarks", str(fakes), "--out", str(out))
    assert proc.returncode == 1, proc.stderr  # a benchmark failed: the others still ran and were written
    (json_path,) = out.glob("*.json")
    md_path = json_path.with_suffix(".md")
    report = json.loads(json_path.read_text())
    assert report["mode"] == "quick" and json_path.name == f"{report['date']}.json"
    assert set(report["benchmarks"]) == {"broken", "fake_speed", "gpu_only", "needs_dep"}  # not _private, helper
    assert report["benchmarks"]["fake_speed"]["status"] == "ok"
    assert report["benchmarks"]["needs_dep"] == {**report["benchmarks"]["needs_dep"], "status": "skipped"}
    assert "objm_no_such_module_xyz" in report["benchmarks"]["needs_dep"]["reason"]
    assert report["benchmarks"]["gpu_only"]["reason"] == "no CUDA device: GPU figures unmeasured"
    assert report["benchmarks"]["broken"]["status"] == "failed"
    assert report["benchmarks"]["broken"]["reason"] == "RuntimeError: the fake broke"
    assert {"cpu", "cores", "torch", "threads"} <= set(report["machine"])
    assert report["compared_with"] is None
    by_name = {r["name"]: r for r in report["records"] if r["benchmark"] == "fake_speed"}
    assert by_name["stage time"]["figure"] == 2.0 and by_name["stage time"]["met"] is True  # quick=True reached it
    assert by_name["stage time"]["goal"] == {"text": "< 5 s", "threshold": 5.0, "direction": "<", "on": "figure"}
    assert by_name["throughput"]["ratio"] == 0.5 and by_name["throughput"]["met"] is False

    table = md_path.read_text()
    assert table in proc.stdout  # printed as written
    rows = _rows(table)
    assert rows["fake_speed: stage time"] == ["2.00 s", "< 5 s", "0.400 (time / goal)", "yes", "—", "fake \\| piped"]
    assert rows["fake_speed: throughput"][:4] == ["100 crops/s", "objm / bare >= 0.9", "0.500 (objm / bare)", "**no**"]
    assert rows["needs_dep"][0] == "SKIPPED" and "objm_no_such_module_xyz" in rows["needs_dep"][-1]
    assert rows["broken"] == ["FAILED", "—", "—", "—", "—", "RuntimeError: the fake broke"]
    assert "torch " in table and "CPU(s)" in table  # the machine line


def test_a_rerun_gets_a_suffix_and_a_delta_against_the_last_report_of_its_mode(fakes, tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    old = {"date": "2000-01-01", "mode": "quick", "records": [
        {"benchmark": "fake_speed", "name": "stage time", "figure": 4.0, "unit": "s", "status": "ok"},
        {"benchmark": "fake_speed", "name": "throughput", "figure": 80.0, "unit": "crops/s", "status": "ok"}]}
    full = {"date": "2000-01-02", "mode": "full", "records": [
        {"benchmark": "fake_speed", "name": "stage time", "figure": 1.0, "unit": "s", "status": "ok"}]}
    (out / "2000-01-01.json").write_text(json.dumps(old))
    (out / "2000-01-02.json").write_text(json.dumps(full))  # newer, but another mode: not compared with
    (out / "notes.json").write_text("{}")  # not a report's name: ignored

    first = _run_all("--quick", "--benchmarks", str(fakes), "--out", str(out), "--only", "fake_speed")
    assert first.returncode == 0, first.stderr
    today = sorted(p.name for p in out.glob("*.json") if p.name[:4].isdigit() and not p.name.startswith("2000"))
    assert len(today) == 1
    report = json.loads((out / today[0]).read_text())
    assert report["compared_with"] == "2000-01-01.json" and list(report["benchmarks"]) == ["fake_speed"]
    rows = _rows((out / today[0]).with_suffix(".md").read_text())
    assert rows["fake_speed: stage time"][4] == "-50.0 % (better)"  # 4 s → 2 s, goal "< 5 s"
    assert rows["fake_speed: throughput"][4] == "+25.0 % (better)"  # 80 → 100 crops/s

    second = _run_all("--quick", "--benchmarks", str(fakes), "--out", str(out), "--only", "fake_speed,fake_speed")
    assert second.returncode == 0, second.stderr
    day = report["date"]
    assert (out / f"{day}.json").read_text() == (out / today[0]).read_text()  # the first is kept
    rerun = json.loads((out / f"{day}-2.json").read_text())
    assert rerun["compared_with"] == f"{day}.json" and (out / f"{day}-2.md").is_file()
    assert _rows((out / f"{day}-2.md").read_text())["fake_speed: stage time"][4] == "+0.0 %"


def test_bad_arguments_are_one_line_errors(fakes, tmp_path):
    unknown = _run_all("--quick", "--benchmarks", str(fakes), "--only", "nope", "--out", str(tmp_path / "r"))
    assert unknown.returncode == 2 and unknown.stderr.strip().count("\n") == 0
    assert "no benchmark named 'nope'; known: broken, fake_speed, gpu_only, needs_dep" in unknown.stderr
    no_mode = _run_all("--benchmarks", str(fakes))
    assert no_mode.returncode == 2 and "say --quick" in no_mode.stderr
    assert not (tmp_path / "r").exists()


def test_every_shipped_benchmark_script_is_picked_up():
    proc = _run_all("--list")
    assert proc.returncode == 0, proc.stderr
    listed = {line.split()[0] for line in proc.stdout.splitlines()}
    scripts = {p.stem for p in (REPO / "benchmarks").glob("*.py") if not p.name.startswith("_")} - {"run_all"}
    assert listed == scripts  # every script defines run(quick); a new one must too
    assert {"embedding_throughput", "matching_speed", "lvis_index", "lvis_scale", "gpu_check"} <= listed


def test_gpu_check_without_cuda_says_so_and_runs_the_same_code_tiny_on_the_cpu():
    proc = subprocess.run([sys.executable, str(REPO / "benchmarks" / "gpu_check.py"), "--device", "cpu"],
                          capture_output=True, text=True, timeout=600, cwd=str(REPO))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    assert out.splitlines()[0] == "no CUDA device: GPU figures unmeasured"
    records = [line[len("RECORD "):] for line in out.splitlines() if line.startswith("RECORD ")]
    names = [r.split(":")[0] for r in records]
    assert names == ["CLIP bf16 vs fp32, min cosine", "CLIP objm extractor, bf16", "CLIP bare open_clip, bf16",
                     "CLIP objm extractor, fp32", "UOIS run, bf16", "UOIS run, fp32",
                     "UOIS DSN bf16 vs fp32, output cosine", "GG-CNN predict, bf16 (autocast)", "GG-CNN predict, fp32",
                     "GG-CNN bf16 vs fp32, quality map cosine"]
    assert "goal >= 0.999: met" in records[0]
    assert all("FAILED" not in r for r in records)
    assert "(objm has no precision option for GG-CNN)" in records[7]
    assert "GPU check: 3 of 3 paths ran; 1 of 1 agreement checks met (cosine >= 0.999)" in out
