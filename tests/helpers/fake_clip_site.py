"""The ``fake_clip`` fixture: installs tests/fakes/fake_clip (a CLIP stand-in with chosen embeddings).

A test module imports the fixture by name (``from fake_clip_site import fake_clip``); the fixture
copies the fake distribution into the test's tmp folder, puts it first on ``sys.path`` (its
``fake_clip`` extractor and ``fake_visual``/``fake_semfeat`` matchers are then registered plugins),
gives the test an isolated objm cache, and returns the ``objm_fake_clip`` module with empty
``IMAGES``/``TEXTS`` tables for the test to fill.
"""

from __future__ import annotations

import importlib
import shutil
import sys
from pathlib import Path

import pytest

FAKE_CLIP = Path(__file__).resolve().parents[1] / "fakes" / "fake_clip"


@pytest.fixture
def fake_clip(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """The installed ``objm_fake_clip`` module (see the module docstring)."""
    from objm.registry import default_registry

    site = tmp_path / "fake-clip-site"
    shutil.copytree(FAKE_CLIP, site, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    sys.modules.pop("objm_fake_clip", None)
    importlib.invalidate_caches()
    default_registry.cache_clear()
    module = importlib.import_module("objm_fake_clip")
    yield module
    default_registry.cache_clear()
    sys.modules.pop("objm_fake_clip", None)
