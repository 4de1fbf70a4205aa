"""objm report names the real command that finishes a run it leaves out (not "rerun the same command")."""

from __future__ import annotations

from pathlib import Path

from objm.reports.collect import load_run


def _run_dir(tmp_path: Path, overrides: str) -> Path:
    d = tmp_path / "my run"
    d.mkdir()
    (d / "config.yaml").write_text("n_way: 8\n")
    (d / "overrides.yaml").write_text(overrides)
    (d / "problems.jsonl").write_text("")
    return d


def test_unfinished_run_is_skipped_with_its_resume_command(tmp_path):
    d = _run_dir(tmp_path, "- matcher=colour_hist\n- n_problems=300\n")
    skipped = load_run(d)
    assert skipped.reason == (f"no results.json (unfinished or killed): run objm run matcher=colour_hist "
                              f"n_problems=300 'hydra.run.dir={d}' to resume it")


def test_truncated_results_names_the_command_that_recomputes_it(tmp_path):
    d = _run_dir(tmp_path, "- matcher=random\n")
    (d / "results.json").write_text('{"metrics": {"accur')
    assert f"run objm run matcher=random 'hydra.run.dir={d}' to recompute it" in load_run(d).reason


def test_without_overrides_it_falls_back_to_the_advice(tmp_path):
    d = tmp_path / "bare"
    d.mkdir()
    (d / "problems.jsonl").write_text("")
    assert "rerun the same command (same hydra.run.dir" in load_run(d).reason


def test_an_interrupted_job_names_its_own_command_line(tmp_path):
    from objm.runs import runlog

    runlog.log_job("run", ["matcher=colour_hist", "-m"], ["matcher=colour_hist"], tmp_path / "0")
    assert runlog.resume_hint(tmp_path / "0") == f"run objm run matcher=colour_hist hydra.run.dir={tmp_path / '0'}"
    # another directory than the recorded job's: only the directory is known
    assert runlog.resume_hint(tmp_path / "x") == f"rerun with hydra.run.dir={tmp_path / 'x'}"


def test_commands_without_a_hydra_job_log_warnings_like_run(capsys):
    import logging

    from objm.runs.runlog import console_logging

    root = logging.getLogger()
    saved = list(root.handlers)
    for h in saved:
        root.removeHandler(h)
    try:
        with console_logging():
            logging.getLogger("objm.test").warning("random weights: not a pretrained result")
            logging.getLogger("objm.test").info("building the matcher")
        logging.getLogger("objm.test").warning("after")  # handler gone again: Python's last resort
        assert root.handlers == []
    finally:
        for h in saved:
            root.addHandler(h)
    err = capsys.readouterr().err.splitlines()
    assert err[:2] == ["warning: random weights: not a pretrained result", "building the matcher"]
