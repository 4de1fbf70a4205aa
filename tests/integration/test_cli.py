"""The command line: help and version, ``plugins list``, ``config show|groups``, and ``run``'s
one-line errors. Most tests run in-process (the ``cli`` fixture); those about what a user
sees on the terminal (stderr, exit code, imports) run the real console script."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
import yaml

from conftest import REPO, builtin_entry_points, read_jsonl, run_objm
from objm.registry import KINDS

VERSION = version("objm")
BUILTINS = builtin_entry_points()


@pytest.fixture(autouse=True)
def _wide_console_and_scratch_cwd(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Tables are not folded at 80 columns, and a stray run never writes into the checkout."""
    from objm import console

    monkeypatch.setattr(console.out, "_width", 200)
    monkeypatch.setattr(console.err, "_width", 200)
    monkeypatch.chdir(tmp_path)


def table_rows(text: str) -> list[list[str]]:
    """The cells of every body row of a rich table."""
    return [[cell.strip() for cell in line.strip().strip("│").split("│")]
            for line in text.splitlines() if line.strip().startswith("│")]


def error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.strip()]


def assert_one_line_error(code: int, stderr: str, expected_code: int = 2) -> str:
    assert code == expected_code, stderr
    assert "Traceback" not in stderr
    lines = error_lines(stderr)
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    return lines[0]


# --- help, version, start-up cost ------------------------------------------------------------


def test_help_lists_the_commands(cli):
    code, out, _ = cli("--help")
    assert code == 0
    for command in ("run", "config", "plugins"):
        assert f"│ {command} " in out
    code, out, _ = cli()  # no arguments: the help (Click exits 2 there, as for a usage error)
    assert code in (0, 2) and "Usage: objm" in out and "│ run " in out


@pytest.mark.slow
def test_help_imports_neither_hydra_nor_plugins():
    code = (
        "import json, sys\n"
        "from objm.cli import app, main\n"
        "try:\n"
        "    main(['--help'])\n"
        "finally:\n"
        "    heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('hydra', 'omegaconf', 'torch', "
        "'objm_plugins', 'objm_datasets', 'objm_robots', 'cv2', 'scipy', 'pybullet'))\n"
        "    sys.stderr.write('HEAVY=' + json.dumps(heavy))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Usage" in proc.stdout
    assert json.loads(proc.stderr.rpartition("HEAVY=")[2]) == []


@pytest.mark.slow
def test_version_from_package_metadata(cli):
    code, out, _ = cli("--version")
    assert (code, out.strip()) == (0, f"objm {VERSION}")
    proc = run_objm("--version")
    assert (proc.returncode, proc.stdout.strip()) == (0, f"objm {VERSION}")


def test_unknown_command_is_a_usage_error(cli):
    code, _, err = cli("benchmark")
    assert code == 2
    assert "No such command 'benchmark'" in err


# --- plugins list ----------------------------------------------------------------------------


def test_plugins_list_shows_every_builtin(cli):
    code, out, _ = cli("plugins", "list")
    assert code == 0
    rows = {(r[0], r[1]): r for r in table_rows(out)}
    for kind, name, _ in BUILTINS:
        assert rows[(name, kind)][2:] == [f"objm=={VERSION}", "registered"]


def test_plugins_list_kind_filter(cli):
    code, out, _ = cli("plugins", "list", "--kind", "matcher")
    assert code == 0
    rows = table_rows(out)
    assert {r[1] for r in rows} == {"matcher"}
    assert {r[0] for r in rows} >= {name for kind, name, _ in BUILTINS if kind == "matcher"}
    code, _, err = cli("plugins", "list", "--kind", "matchers")
    line = assert_one_line_error(code, err)
    assert "unknown plugin kind 'matchers'" in line and "matcher" in line


@pytest.mark.slow
def test_plugins_list_check_reports_a_broken_distribution(fake_plugins):
    site = fake_plugins("objm-fake-broken", "0.7",
                        {"objm.matchers": {"shattered": "objm_fake_broken:Matcher"}},
                        {"objm_fake_broken.py": "raise RuntimeError('cannot import me')\n"})
    proc = run_objm("plugins", "list", "--check", env={"PYTHONPATH": str(site)})
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    rows = {(r[0], r[1]): r for r in table_rows(proc.stdout)}
    broken = rows[("shattered", "matcher")]
    assert broken[2] == "objm-fake-broken==0.7"
    assert broken[3].startswith("error: ")
    assert "cannot import me" in broken[3] and "objm-fake-broken" in broken[3]
    for kind, name, _ in BUILTINS:
        if kind != "dataset":  # the sim dataset may be half-written while this runs
            assert rows[(name, kind)][2:] == [f"objm=={VERSION}", "ok"]
    assert "plugin(s) cannot be used" in proc.stdout
    # Without --check nothing is imported, so the broken plugin is merely registered.
    proc = run_objm("plugins", "list", env={"PYTHONPATH": str(site)})
    assert proc.returncode == 0
    assert {(r[0], r[1]): r for r in table_rows(proc.stdout)}[("shattered", "matcher")][3] == "registered"


def test_plugins_list_marks_duplicates(fake_plugins, cli):
    for n in ("one", "two"):
        fake_plugins(f"objm-fake-{n}", "1.0", {"objm.matchers": {"twin": f"objm_fake_{n}:Twin"}})
    code, out, _ = cli("plugins", "list", "--kind", "matcher")
    assert code == 0
    twins = [r for r in table_rows(out) if r[0] == "twin"]
    assert sorted(r[2] for r in twins) == ["objm-fake-one==1.0", "objm-fake-two==1.0"]
    assert all(r[3].startswith("duplicate name") for r in twins)


# --- config ----------------------------------------------------------------------------------


def test_config_show_prints_yaml(cli, toy_plugins):
    code, out, _ = cli("config", "show", "dataset=toy", "matcher=random")
    assert code == 0
    cfg = yaml.safe_load(out)
    assert cfg["matcher"] == {"_name_": "random", "seed": "${seed}"}
    assert cfg["dataset"]["_name_"] == "toy"
    assert "_name_: random" in out
    assert "hydra" not in cfg


def test_config_show_resolve(cli, toy_plugins):
    code, out, _ = cli("config", "show", "--resolve", "dataset=toy", "matcher=random", "seed=7", "n_way=3")
    assert code == 0
    cfg = yaml.safe_load(out)
    assert cfg["matcher"] == {"_name_": "random", "seed": 7}
    assert cfg["dataset"]["n_way"] == 3
    assert "${" not in "\n".join(line.split(" #")[0] for line in out.splitlines() if not line.lstrip().startswith("#"))


def test_config_show_errors_are_one_line(cli, toy_plugins):
    code, _, err = cli("config", "show", "dataset=toy", "matcher=colour_hsit")
    assert "did you mean 'colour_hist'" in assert_one_line_error(code, err)
    code, _, err = cli("config", "show", "--resolve", "dataset=toy", "n_way=${nope}")
    assert "nope" in assert_one_line_error(code, err)
    code, _, err = cli("config", "show", "--command", "train", "dataset=toy")
    assert "unknown command 'train'" in assert_one_line_error(code, err)


def test_config_groups_lists_kinds_and_marks_entry_point_only_options(cli, toy_plugins):
    code, out, _ = cli("config", "groups")
    assert code == 0
    rows = {r[0]: r[1] for r in table_rows(out)}
    assert set(KINDS) | {"experiment"} <= set(rows)
    options = {group: [o.strip() for o in cell.split(",")] for group, cell in rows.items()}
    assert "toy*" in options["dataset"]
    assert "flaky*" in options["matcher"]
    for kind, name, _ in BUILTINS:
        shipped = (REPO / "conf" / kind / f"{name}.yaml").exists()
        assert (name if shipped else f"{name}*") in options[kind]
    assert options["experiment"] == sorted(p.stem for p in (REPO / "conf" / "experiment").glob("*.yaml"))
    assert "basic" in options["hydra/launcher"]  # Hydra's own: never marked
    assert "* an installed plugin that ships no YAML" in out


# --- run: one-line errors --------------------------------------------------------------------


@pytest.mark.slow
def test_run_unknown_matcher_is_one_line_without_traceback(toy_plugins, tmp_path):
    proc = run_objm("run", "dataset=toy", "matcher=colour_hsit", f"hydra.run.dir={tmp_path / 'run'}")
    line = assert_one_line_error(proc.returncode, proc.stderr)
    assert "did you mean 'colour_hist'" in line
    assert proc.stdout == ""
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_run_n_way_larger_than_the_dataset(toy_plugins, tmp_path):
    proc = run_objm("run", "dataset=toy", "n_way=20", f"hydra.run.dir={tmp_path / 'run'}")
    line = assert_one_line_error(proc.returncode, proc.stderr)
    assert "n_way<=8" in line
    assert not (tmp_path / "run" / "results.json").exists()


def test_run_dir_that_cannot_be_created(cli, toy_plugins, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    target = blocker / "run"
    code, out, err = cli("run", "dataset=toy", "matcher=ground_truth", "n_problems=2", f"hydra.run.dir={target}")
    line = assert_one_line_error(code, err, expected_code=1)
    assert str(target) in line
    assert "hydra.run.dir" in line
    assert out == ""
    assert blocker.read_text() == "not a directory\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_multirun_sweep_dir_that_cannot_be_created(cli, toy_plugins, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    blocker = work / "a-file"
    blocker.write_text("")
    code, out, err = cli("run", "-m", "dataset=toy", "matcher=random,ground_truth", "n_problems=2",
                         f"hydra.sweep.dir={blocker / 'sweep'}")
    line = assert_one_line_error(code, err, expected_code=1)
    assert str(blocker / "sweep") in line and "hydra.sweep.dir" in line
    assert out == ""
    assert sorted(p.name for p in work.iterdir()) == ["a-file"]


@pytest.mark.parametrize(("override", "expected"), [
    ("n_way=[", "invalid override 'n_way=['"),
    ("matcher.bogus=1", "matcher.bogus"),
    ("n_way=abc", "n_way must be an integer"),
    ("device=tpu", "device must be"),
])
def test_run_bad_override_is_one_line(cli, toy_plugins, tmp_path, override, expected):
    code, out, err = cli("run", "dataset=toy", override, f"hydra.run.dir={tmp_path / 'run'}")
    assert expected in assert_one_line_error(code, err)
    assert not (tmp_path / "run" / "results.json").exists()


def test_run_without_a_required_group_is_one_line(cli, toy_plugins, tmp_path):
    code, _, err = cli("run", "dataset=toy", "~matcher", f"hydra.run.dir={tmp_path / 'run'}")
    assert "'matcher'" in assert_one_line_error(code, err)
    assert "Error executing job" not in err


def test_run_broken_or_ambiguous_plugin_is_one_line(cli, toy_plugins, fake_plugins, tmp_path):
    fake_plugins("objm-fake-broken", "0.7", {"objm.matchers": {"shattered": "objm_fake_broken:Matcher"}},
                 {"objm_fake_broken.py": "raise RuntimeError('cannot import me')\n"})
    for n in ("one", "two"):
        fake_plugins(f"objm-fake-{n}", "1.0", {"objm.matchers": {"twin": f"objm_fake_{n}:Twin"}})
    code, _, err = cli("run", "dataset=toy", "matcher=shattered", f"hydra.run.dir={tmp_path / 'a'}")
    line = assert_one_line_error(code, err)
    assert "objm-fake-broken==0.7" in line and "RuntimeError: cannot import me" in line
    code, _, err = cli("run", "dataset=toy", "matcher=twin", f"hydra.run.dir={tmp_path / 'b'}")
    line = assert_one_line_error(code, err)
    assert "objm-fake-one==1.0" in line and "objm-fake-two==1.0" in line
    # Listing still works, and names the broken one only when asked to check.
    code, out, _ = cli("config", "groups")
    assert code == 0 and "shattered*" in out and "twin*" in out
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_run_unknown_parameter_added_with_plus(cli, toy_plugins, tmp_path):
    code, _, err = cli("run", "dataset=toy", "matcher=colour_hist", "+matcher.nope=1",
                       f"hydra.run.dir={tmp_path / 'run'}")
    line = assert_one_line_error(code, err)
    assert "matcher 'colour_hist' has no parameter(s) nope" in line
    assert "its parameters are: hue_bins, pixels, saturation_bins" in line
    assert not (tmp_path / "run" / "results.json").exists()


@pytest.mark.slow
def test_run_bad_override_in_the_console_script(toy_plugins, tmp_path):
    for override in ("n_way=[", "matcher.bogus=1"):
        proc = run_objm("run", "dataset=toy", override, f"hydra.run.dir={tmp_path / 'run'}")
        assert override.split("=")[0] in assert_one_line_error(proc.returncode, proc.stderr)


# --- run: success ----------------------------------------------------------------------------


def test_run_ground_truth_is_perfect(cli, toy_plugins, tmp_path):
    run_dir = tmp_path / "gt"
    code, out, err = cli("run", "matcher=ground_truth", "dataset=toy", "n_problems=6", "n_way=3",
                         f"hydra.run.dir={run_dir}")
    assert code == 0, err
    assert "100.0%" in out and "(18/18)" in out
    results_lines = [line for line in out.splitlines() if line.startswith("results: ")]
    assert len(results_lines) == 1
    results_path = Path(results_lines[0].removeprefix("results: "))
    assert results_path.is_file()
    assert results_path == run_dir.resolve() / "results.json"
    results = json.loads(results_path.read_text())
    assert {k: results["metrics"][k] for k in ("accuracy", "correct", "valid", "f1", "no_match_rate")} == {
        "accuracy": 1.0, "correct": 18, "valid": 18, "f1": 1.0, "no_match_rate": None}
    assert results["choices"]["matcher"] == "ground_truth"
    assert len(read_jsonl(run_dir / "problems.jsonl")) == 6
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["matcher"] == {"_name_": "ground_truth", "by": "auto"}


@pytest.mark.slow
def test_run_console_script_end_to_end(toy_plugins, tmp_path):
    run_dir = tmp_path / "gt"
    proc = run_objm("run", "matcher=ground_truth", "dataset=toy", "n_problems=3", f"hydra.run.dir={run_dir}")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "100.0%" in proc.stdout
    assert f"results: {run_dir.resolve() / 'results.json'}" in proc.stdout
    assert (run_dir / "results.json").is_file()
