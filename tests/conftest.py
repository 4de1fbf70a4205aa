"""Shared fixtures: an isolated objm cache, a CLI runner, fake plugin distributions."""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
# Shared test helpers (tiny models, a local HTTP server, dataset fixtures) import by name;
# test modules never import each other. Fake plugin distributions live under tests/fakes/.
if str(TESTS / "helpers") not in sys.path:
    sys.path.insert(0, str(TESTS / "helpers"))
FAKES = TESTS / "fakes"


@pytest.fixture(scope="session", autouse=True)
def _objm_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every test session gets its own cache (renders are shared between tests)."""
    path = tmp_path_factory.mktemp("objm-cache")
    os.environ["OBJM_CACHE_DIR"] = str(path)
    # Tests never reach the network for weights; tests of downloading use 127.0.0.1 servers
    # and unset this themselves.
    os.environ["OBJM_OFFLINE"] = "1"
    return path


@pytest.fixture
def isolated_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Own objm, Hugging Face and torch-hub caches for one test (under its tmp_path), offline."""
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("OBJM_OFFLINE", "1")
    return tmp_path


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory: pytest.TempPathFactory):
    """A tiny open_clip architecture registered for the module's tests (random weights)."""
    from tiny_models import register_tiny_clip

    return register_tiny_clip(tmp_path_factory.mktemp("open_clip_cfg"))


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]):
    """Run ``objm ARGS…`` in-process; returns (exit code, stdout, stderr)."""
    from objm.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        code = main(list(args))
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


def run_objm(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None,
             timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run the installed ``objm`` console script in a subprocess (as a user would)."""
    full_env = {**os.environ, **(env or {}), "COLUMNS": "200"}
    exe = Path(sys.executable).with_name("objm")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "objm"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, env=full_env, cwd=cwd, timeout=timeout)


def make_fake_distribution(site: Path, name: str, version: str, entry_points: dict[str, dict[str, str]],
                           modules: dict[str, str] | None = None) -> Path:
    """Write a minimal installed distribution (``*.dist-info``) into ``site``.

    Args:
        site: a folder to put on ``sys.path`` / ``PYTHONPATH``.
        name: distribution name.
        version: its version.
        entry_points: group → {entry-point name: "module:attr"}.
        modules: module file name → source, written beside it.
    """
    site.mkdir(parents=True, exist_ok=True)
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = []
    for group, eps in entry_points.items():
        lines.append(f"[{group}]")
        lines.extend(f"{k} = {v}" for k, v in eps.items())
        lines.append("")
    (info / "entry_points.txt").write_text("\n".join(lines))
    for filename, source in (modules or {}).items():
        (site / filename).write_text(source)
    return info


def read_jsonl(path: Path) -> list[dict]:
    """Every line of a JSON-lines file."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def read_png(path: Path):
    """A PNG's pixels as an ``(h, w, 3)`` int array (failing unless the file is a PNG)."""
    import numpy as np
    from PIL import Image

    with Image.open(path) as img:
        assert img.format == "PNG", path
        return np.asarray(img.convert("RGB")).astype(int)


@pytest.fixture
def toy_plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Install (on sys.path and PYTHONPATH) a fake distribution with the `toy` dataset and `flaky` matcher.

    The distribution is tests/fakes/toy_plugins (the ``objm_toy_plugins`` package and its
    ``*.dist-info``), copied to ``tmp_path / "site"``, which is returned; tests may add
    more fake distributions there (:func:`make_fake_distribution`).
    """
    from objm.registry import default_registry

    site = tmp_path / "site"
    shutil.copytree(FAKES / "toy_plugins", site, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    default_registry.cache_clear()
    yield site
    default_registry.cache_clear()
    sys.modules.pop("objm_toy_plugins", None)


def builtin_entry_points() -> list[tuple[str, str, str]]:
    """objm's own plugins as (kind, name, "module:attr"), read from pyproject.toml (one source of truth)."""
    import tomllib

    from objm.registry import KINDS

    kind_of = {group: kind for kind, group in KINDS.items()}
    tables = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["entry-points"]
    return sorted((kind_of[group], name, value) for group, eps in tables.items() if group in kind_of
                  for name, value in eps.items())


@pytest.fixture
def fake_plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A function that writes fake distributions into one folder on sys.path and PYTHONPATH.

    ``add(name, version, entry_points, modules=None)`` as :func:`make_fake_distribution`;
    the registry cache is cleared after each call and at teardown, and the fake modules
    are dropped from ``sys.modules`` so tests do not see each other's imports.
    """
    from objm.registry import default_registry

    site = tmp_path / "fake-site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    written: list[str] = []

    def add(name: str, version: str, entry_points: dict[str, dict[str, str]],
            modules: dict[str, str] | None = None) -> Path:
        make_fake_distribution(site, name, version, entry_points, modules)
        written.extend(Path(f).stem for f in (modules or {}))
        import importlib

        importlib.invalidate_caches()
        default_registry.cache_clear()
        return site

    add.site = site  # type: ignore[attr-defined]
    yield add
    default_registry.cache_clear()
    for module in written:
        sys.modules.pop(module, None)


@pytest.fixture
def cache_log():
    """Messages logged on ``objm.cache`` at WARNING or above during the test."""
    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record.getMessage())

    logger = logging.getLogger("objm.cache")
    handler, old = Keep(logging.WARNING), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    yield records
    logger.removeHandler(handler)
    logger.setLevel(old)
