"""The README's commands and code are the real ones (STYLE: README commands are run by tests or CI)."""

from __future__ import annotations

import re
import shlex
import tomllib

import pytest

from conftest import REPO, run_objm

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes

README = (REPO / "README.md").read_text()


def _block_after(heading: str, lang: str = "bash") -> str:
    section = README.split(f"## {heading}", 1)[1]
    match = re.search(rf"```{lang}\n(.*?)```", section, re.S)
    assert match, f"no ```{lang} block under '## {heading}'"
    return match.group(1).strip()


def test_ci_runs_the_readme_setup_and_test_commands():
    ci = (REPO / ".ci" / "run").read_text()
    assert _block_after("Set up") in ci
    assert _block_after("Test") in ci


def test_plugin_example_in_readme_is_the_tested_package():
    code = _block_after("Writing a plugin", "python")
    assert code == (REPO / "tests/plugin_example/objm_example_plugin/__init__.py").read_text().strip()
    toml_block = _block_after("Writing a plugin", "toml")
    table = tomllib.loads(toml_block)["project"]["entry-points"]["objm.matchers"]
    example = tomllib.loads((REPO / "tests/plugin_example/pyproject.toml").read_text())
    assert table == example["project"]["entry-points"]["objm.matchers"]


def test_readme_names_every_shipped_option_of_its_groups():
    """The override table lists what ships: no option missing, none invented."""
    for group in ("dataset", "matcher", "assigner", "prompts", "experiment"):
        row = next(line for line in README.splitlines() if line.startswith(f"| `{group}` |"))
        listed = set(re.findall(r"`([a-z0-9_]+)`", row.split("|")[2]))
        shipped = {p.stem for p in (REPO / "conf" / group).glob("*.yaml")}
        assert listed == shipped, group


def test_quick_start_commands_parse_as_objm_commands():
    block = _block_after("Quick start (offline)")
    commands = [shlex.split(line.split("#")[0]) for line in block.splitlines() if line.strip()]
    assert commands[0] == ["objm", "run", "matcher=colour_hist"]
    for cmd in commands:
        assert cmd[0] == "objm"


@pytest.mark.parametrize("command", ["objm --help", "objm plugins list", "objm config groups",
                                     "objm config show matcher=colour_hist n_way=20"])
def test_inspection_commands_in_readme_run(command):
    assert command in README
    proc = run_objm(*shlex.split(command)[1:])
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()


def test_smoke_experiment_runs_on_the_embedded_dataset(tmp_path):
    proc = run_objm("run", "experiment=smoke", "matcher=colour_hist", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 0, proc.stderr
    assert f"results: {tmp_path / 'run'}/results.json" in proc.stdout
