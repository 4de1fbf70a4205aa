"""Layering enforced by import-linter (pyproject's [tool.importlinter]) and the command plugins.

The contracts: the core imports no plugin, dataset or robot package; plugins, datasets and
robots import only the core's public modules; the core's sub-packages form layers with no
cycles. ``objm rearrange`` reaches the CLI through the ``objm.commands`` entry points.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_import_contracts_are_kept():
    lint = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    proc = subprocess.run([lint, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert "BROKEN" not in out and proc.returncode == 0, out[-4000:]
    assert "Contracts: 5 kept, 0 broken." in out


def test_contracts_declared():
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    by_id = {c["id"]: c for c in cfg["contracts"]}
    assert by_id["core-imports-no-extension"]["forbidden_modules"] == ["objm_plugins", "objm_datasets", "objm_robots"]
    assert {"objm.cli", "objm.commands"} <= set(by_id["extensions-use-public-core"]["forbidden_modules"])
    assert by_id["core-layers"]["layers"][:2] == ["cli", "commands"]
    assert by_id["core-acyclic"]["type"] == "acyclic_siblings"


def _app():
    import importlib

    app_module = importlib.import_module("objm.cli.app")
    app_module._plugin_command.cache_clear()
    return app_module


def test_help_lists_rearrange_from_entry_point():
    from importlib.metadata import entry_points

    assert [ep.value for ep in entry_points(group="objm.commands") if ep.name == "rearrange"] == \
        ["objm_robots.cli:register"]
    app_module = _app()
    result = CliRunner().invoke(app_module.app, ["--help"])
    assert result.exit_code == 0, result.output
    assert "│ rearrange " in result.output and "Simulated rearrangement (the paper" in result.output
    result = CliRunner().invoke(app_module.app, ["rearrange", "--help"])
    assert result.exit_code == 0, result.output
    assert "Rearrange a simulated table" in result.output
    assert "--multirun" in result.output and "scene.n_objects" in result.output


def test_broken_command_plugin_is_reported_not_fatal(fake_plugins):
    fake_plugins("objm-broken-cmd", "0.1", {"objm.commands": {"shatter": "broken_cmd_mod:register"}},
                 {"broken_cmd_mod.py": "raise RuntimeError('boom at import')\n"})
    app_module = _app()
    result = CliRunner().invoke(app_module.app, ["--help"])
    assert result.exit_code == 0, result.output
    assert "│ shatter " in result.output and "From objm-broken-cmd" in result.output  # listed, not imported
    assert "rearrange" in result.output  # the other commands are still there
    assert app_module.main(["shatter", "x=1"]) == 2
    assert app_module.main(["run", "--help"]) == 0


def test_broken_command_message(fake_plugins, capsys):
    fake_plugins("objm-broken-cmd2", "0.1", {"objm.commands": {"shatter2": "broken_cmd_mod2:register"}},
                 {"broken_cmd_mod2.py": "raise RuntimeError('boom at import')\n"})
    app_module = _app()
    assert app_module.main(["shatter2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "error: command 'shatter2' (broken_cmd_mod2:register, from distribution objm-broken-cmd2) " \
           "cannot be loaded: RuntimeError: boom at import" in err


@pytest.mark.slow
def test_core_imports_no_extension_package_at_run_time():
    code = ("import sys, objm, objm.cli.app, objm.prompts.tuning, objm.weights.resolve;"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('objm_plugins', 'objm_datasets', 'objm_robots')); print(bad)")
    env = {**os.environ, "PYTHONPATH": ""}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd="/",
                         timeout=120)
    assert out.stdout.strip() == "[]", out.stderr[-2000:]
