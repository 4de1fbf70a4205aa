"""A real third-party plugin (tests/plugin_example), installed with pip and used through the
real console script: no YAML, only an entry point, yet listed, selectable and configurable."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import REPO, run_objm

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """tests/plugin_example, pip-installed once into its own folder."""
    tmp = tmp_path_factory.mktemp("third-party")
    # Build from a copy: an in-tree build would leave build/ and *.egg-info in the checkout.
    source = shutil.copytree(REPO / "tests" / "plugin_example", tmp / "src",
                             ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    site = tmp / "site"
    pip = [sys.executable, "-m", "pip", "install", "--no-deps", "--disable-pip-version-check", "--quiet",
           "--target", str(site)]
    # Offline first, with the environment's setuptools; an environment without one builds
    # in isolation (setuptools from PyPI).
    proc = subprocess.run([*pip, "--no-build-isolation", "--no-index", str(source)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        shutil.rmtree(site, ignore_errors=True)
        proc = subprocess.run([*pip, str(source)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (site / "objm_example_plugin" / "__init__.py").is_file()
    return site


@pytest.fixture
def env(plugin_site: Path, toy_plugins: Path) -> dict[str, str]:
    """PYTHONPATH with the installed plugin and the toy dataset."""
    return {"PYTHONPATH": os.pathsep.join([str(plugin_site), str(toy_plugins)])}


def _rows(text: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("│").split("│")]
            for line in text.splitlines() if line.strip().startswith("│")]


def test_plugins_list_shows_the_installed_plugin(env):
    proc = run_objm("plugins", "list", "--kind", "matcher", env=env)
    assert proc.returncode == 0, proc.stderr
    assert ["mask_area", "matcher", "objm-example-plugin==0.1.0", "registered"] in _rows(proc.stdout)
    proc = run_objm("plugins", "list", "--kind", "matcher", "--check", env=env)
    assert proc.returncode == 0, proc.stderr
    assert ["mask_area", "matcher", "objm-example-plugin==0.1.0", "ok"] in _rows(proc.stdout)


def test_config_groups_marks_it_entry_point_only(env):
    proc = run_objm("config", "groups", env=env)
    assert proc.returncode == 0, proc.stderr
    options = [o.strip() for o in dict(_rows(proc.stdout))["matcher"].split(",")]
    assert "mask_area*" in options
    assert "colour_hist" in options  # shipped YAML: no mark


def test_config_show_uses_its_constructor_defaults(env):
    proc = run_objm("config", "show", "matcher=mask_area", "dataset=toy", env=env)
    assert proc.returncode == 0, proc.stderr
    assert yaml.safe_load(proc.stdout)["matcher"] == {"_name_": "mask_area", "power": 1.0}


def test_run_with_the_plugin_and_an_override(env, tmp_path):
    run_dir = tmp_path / "run"
    proc = run_objm("run", "matcher=mask_area", "matcher.power=2", "dataset=toy", "n_problems=5",
                    f"hydra.run.dir={run_dir}", env=env)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"results: {run_dir.resolve() / 'results.json'}" in proc.stdout
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert config["matcher"] == {"_name_": "mask_area", "power": 2}
    results = json.loads((run_dir / "results.json").read_text())
    assert results["choices"]["matcher"] == "mask_area"
    assert results["matcher"] == "mask_area"
    assert results["n_problems"] == 5
    # The toy dataset's crops all have the same mask area: every pair scores 1, so the
    # matcher is a (deterministic) coin toss; accuracy is a real fraction of valid targets.
    metrics = results["metrics"]
    assert metrics["valid"] == 5 * config["n_way"]
    assert 0 <= metrics["correct"] <= metrics["valid"]
    assert metrics["accuracy"] == pytest.approx(metrics["correct"] / metrics["valid"])


def test_unknown_plugin_parameter_is_one_line(env, tmp_path):
    proc = run_objm("run", "matcher=mask_area", "matcher.nope=1", "dataset=toy", "n_problems=2",
                    f"hydra.run.dir={tmp_path / 'run'}", env=env)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert "matcher.nope" in lines[0]
    assert not (tmp_path / "run" / "results.json").exists()
