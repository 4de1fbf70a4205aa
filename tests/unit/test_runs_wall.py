"""``objm runs``' wall time: summed over every invocation a run's ``run.log`` says ended."""

from __future__ import annotations

import json

from objm.reports.runs import logged_wall, read_run

LOG = """[2026-12-01 10:00:00,000][objm.job][INFO] command: objm run n_problems=300
[2026-12-01 10:00:00,001][objm.stages][INFO] stage matching: 192/300 problems in 60.0 s
[2026-12-01 10:01:00,000][objm.job][INFO] interrupted after 61.5 s
[2026-12-01 11:00:00,000][objm.job][INFO] command: objm run n_problems=300
[2026-12-01 11:00:30,000][objm.job][ERROR] failed after 30.0 s: disk full
[2026-12-01 12:00:00,000][objm.job][INFO] command: objm run n_problems=300
[2026-12-01 12:00:00,500][objm.run][WARNING] a note that mentions finished in 99.0 s is not an end line
[2026-12-01 12:00:40,000][objm.job][INFO] finished in 40.25 s
"""


def test_the_wall_time_of_a_resumed_run_sums_its_invocations(tmp_path):
    run = tmp_path / "r"
    run.mkdir()
    (run / "run.log").write_text(LOG)
    assert logged_wall(run / "run.log") == (61.5 + 30.0 + 40.25, 3)
    assert logged_wall(tmp_path / "none.log") == (0.0, 0)
    (run / "results.json").write_text(json.dumps({"command": "run", "timings_s": {"total": 40.2}}))
    info = read_run(run)
    assert info.wall_s == 131.75 and info.invocations == 3  # not the last invocation's 40.2 s


def test_without_a_log_the_results_timing_is_the_wall_time(tmp_path):
    run = tmp_path / "r"
    run.mkdir()
    (run / "results.json").write_text(json.dumps({"command": "run", "timings_s": {"total": 12.5}}))
    info = read_run(run)
    assert info.wall_s == 12.5 and info.invocations is None
