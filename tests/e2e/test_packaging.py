"""Packaging: the explicit package list matches the source tree, the wheel carries the config
tree and the built-in entry points, and a non-editable install finds its config in itself."""

from __future__ import annotations

import configparser
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from conftest import REPO, builtin_entry_points
from objm.registry import KINDS

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes

PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]
SOURCE_ROOTS = ("toolkit", "plugins", "datasets", "robots", "conf")
# Never in a wheel; also left out of the copy we build from.
JUNK = ("build", "dist", "outputs", "*.egg-info", "__pycache__", ".pytest_cache", ".cache", ".git", ".venv", "venv*")


def _packages_in_tree() -> dict[str, Path]:
    """Every package directory (with __init__.py) under the source roots, by import name."""
    folder_to_name = {REPO / folder: name for name, folder in SETUPTOOLS["package-dir"].items()}
    found: dict[str, Path] = {}
    for root in SOURCE_ROOTS:
        for init in sorted((REPO / root).rglob("__init__.py")):
            folder = init.parent
            if "__pycache__" in folder.parts:
                continue
            # The closest mapped folder above (or at) this one gives the import prefix.
            base = next((f for f in [folder, *folder.parents] if f in folder_to_name), None)
            assert base is not None, f"{folder.relative_to(REPO)} is a package outside every package-dir mapping"
            rel = folder.relative_to(base).parts
            found[".".join((folder_to_name[base], *rel))] = folder
    return found


def test_package_dir_maps_each_import_package_to_its_source_root():
    assert SETUPTOOLS["package-dir"] == {
        "objm": "toolkit/objm",
        "objm_plugins": "plugins/objm_plugins",
        "objm_datasets": "datasets/objm_datasets",
        "objm_robots": "robots/objm_robots",
        "objm_conf": "conf",
    }


def test_package_list_matches_the_source_tree():
    in_tree = _packages_in_tree()
    listed = SETUPTOOLS["packages"]
    assert len(listed) == len(set(listed)), "a package is listed twice"
    missing = sorted(set(in_tree) - set(listed))
    stale = sorted(set(listed) - set(in_tree))
    assert not missing, f"add to [tool.setuptools] packages: {missing}"
    assert not stale, f"listed but no such package directory: {stale}"


# --- the wheel -------------------------------------------------------------------------------


def _setuptools_version() -> tuple[int, ...]:
    try:
        from importlib.metadata import version

        return tuple(int(p) for p in version("setuptools").split(".")[:2])
    except Exception:
        return (0,)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """objm's wheel, built (once) from a clean copy of the working tree."""
    tmp = tmp_path_factory.mktemp("wheel")
    # A copy: an in-tree build writes build/ and *.egg-info into the shared checkout, and a
    # stale build/ there could leak removed files into the wheel.
    source = shutil.copytree(REPO, tmp / "src", ignore=shutil.ignore_patterns(*JUNK))
    out = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--disable-pip-version-check", "-q", "-w", str(out)]
    # Build isolation fetches the build requirement (setuptools>=77) from PyPI.
    proc = subprocess.run([*cmd, str(source)], capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        required = PYPROJECT["build-system"]["requires"]
        if _setuptools_version() < (77,):
            pytest.skip(f"cannot build the wheel: isolated build failed (offline?) and the installed setuptools "
                        f"is older than {required}: {proc.stderr.strip().splitlines()[-1:]}")
        proc = subprocess.run([*cmd, "--no-build-isolation", str(source)], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
    wheels = sorted(out.glob("objm-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_wheel_contains_the_config_tree(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"objm_conf/__init__.py", "objm_conf/run.yaml", "objm_conf/base.yaml"} <= names
    shipped = sorted(p.relative_to(REPO / "conf").as_posix() for p in (REPO / "conf").rglob("*.yaml")
                     if "local" not in p.relative_to(REPO / "conf").parts)
    assert any("/" in s for s in shipped)
    missing = [s for s in shipped if f"objm_conf/{s}" not in names]
    assert not missing, f"conf files not in the wheel: {missing}"


def test_wheel_contains_every_package(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in SETUPTOOLS["packages"]:
        assert f"{package.replace('.', '/')}/__init__.py" in names, package


def test_wheel_registers_every_builtin(wheel):
    with zipfile.ZipFile(wheel) as zf:
        info = next(n for n in zf.namelist() if n.endswith(".dist-info/entry_points.txt"))
        parser = configparser.ConfigParser(delimiters=("=",))
        parser.optionxform = str  # entry-point names are case-sensitive
        parser.read_string(zf.read(info).decode())
    for kind, name, value in builtin_entry_points():
        assert parser.get(KINDS[kind], name) == value, (kind, name)
    assert parser.get("console_scripts", "objm") == "objm.cli:main"


def test_wheel_holds_no_tests_or_outputs(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    dist_info = f"objm-{PYPROJECT['project']['version']}.dist-info"
    assert tops == {"objm", "objm_conf", "objm_plugins", "objm_datasets", "objm_robots", dist_info}
    assert not [n for n in names if n.startswith(("tests/", "outputs/")) or "/tests/" in n or "__pycache__" in n]


# --- a non-editable install ------------------------------------------------------------------


@pytest.fixture(scope="module")
def installed(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    site = tmp_path_factory.mktemp("installed") / "site"
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index",
                           "--disable-pip-version-check", "-q", "--target", str(site), str(wheel)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return site


def _run_installed(site: Path, cwd: Path, *args: str, extra_path: Path | None = None):
    # The venv's interpreter, with the wheel's folder first on PYTHONPATH: objm's
    # dependencies (Hydra, typer, numpy…) come from the venv, objm itself from the wheel.
    # The venv's editable install of objm cannot shadow it: setuptools' editable finder is
    # *appended* to sys.meta_path, after the PathFinder that searches PYTHONPATH (the test
    # checks objm.__file__ to prove it). The metadata of the wheel's objm-*.dist-info also
    # comes first on sys.path, so entry points and the version are the wheel's.
    paths = [str(site)] + ([str(extra_path)] if extra_path else [])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths), "COLUMNS": "200"}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_installed_objm_finds_its_config_in_the_wheel(installed, tmp_path):
    code = ("import objm, objm_conf, objm_plugins\n"
            "from objm.paths import config_dir\n"
            "print(config_dir()); print(objm.__file__); print(objm_plugins.__file__); print(objm.__version__)\n")
    proc = _run_installed(installed, tmp_path, "-c", code)
    assert proc.returncode == 0, proc.stderr
    conf, objm_file, plugins_file, version = proc.stdout.split("\n")[:4]
    site = installed.resolve()
    for path in (conf, objm_file, plugins_file):
        assert Path(path).resolve().is_relative_to(site), (path, site)
    assert Path(conf) == site / "objm_conf"
    assert (Path(conf) / "run.yaml").is_file()
    assert version == PYPROJECT["project"]["version"]


def test_installed_objm_composes_and_lists_plugins(installed, tmp_path, toy_plugins):
    # The toy dataset keeps this off the (slow, maybe unwritten) sim dataset.
    proc = _run_installed(installed, tmp_path, "-m", "objm", "config", "show", "dataset=toy", "matcher=random",
                          extra_path=toy_plugins)
    assert proc.returncode == 0, proc.stderr
    assert "_name_: random" in proc.stdout and "_name_: toy" in proc.stdout
    proc = _run_installed(installed, tmp_path, "-m", "objm", "config", "groups")
    assert proc.returncode == 0, proc.stderr
    row = next(line for line in proc.stdout.splitlines() if line.strip().startswith("│ matcher "))
    options = {o.strip() for o in row.strip().strip("│").split("│")[1].split(",")}
    # The shipped YAMLs, found in the wheel: listed without the entry-point-only mark.
    assert {p.stem for p in (REPO / "conf" / "matcher").glob("*.yaml")} <= options
    proc = _run_installed(installed, tmp_path, "-m", "objm", "plugins", "list", "--kind", "matcher", "--check")
    assert proc.returncode == 0, proc.stderr
    for kind, name, _ in builtin_entry_points():
        if kind == "matcher":
            origin = f"objm=={PYPROJECT['project']['version']}"
            assert any(f"│ {name} " in line and origin in line and "│ ok" in line for line in proc.stdout.splitlines())
    assert not list(tmp_path.glob("outputs"))
