"""Building ``sim`` problems through the problem cache: identical problems, verified entries, keys that cover everything.

The pinned digests were computed with objm before the problem cache existed (planning,
reading renders and cutting crops for every problem): the cached path must give the same
ids, crop keys, labels, instances, boxes, pixels and masks.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
from pathlib import Path

import numpy as np
import pytest

import objm.paths
from objm_datasets.sim import SimDataset

SMALL = dict(image_size=(128, 96), min_area=16, n_problems=3, n_way=4)
CONFIGS = {
    "default": {},
    "cross_hardest": dict(setting="cross_instance", difficulty="hardest"),
    "square_fill_medium": dict(square=True, background=[0, 0, 0], difficulty="medium", padding=0.2),
    "open_world_hard": dict(distractors=2, missing=[0, 1], difficulty="hard"),
}
# problem_digest of problems 0, 1, 2 (seed 7) of each config, computed before the problem cache was added.
PINNED = {
    "default": ["7776c959f9e9b3ff", "a5df836175b54c91", "f7cf7b8dfc065300"],
    "cross_hardest": ["2483748972ef7edf", "030571af65bc4dd6", "7aa0863b4e1be74b"],
    "square_fill_medium": ["affec1b004c87298", "1ae945d9ca130b6c", "125816e832fd0cfb"],
    "open_world_hard": ["1a90b1453ddf6131", "35d55a5bb4e2153a", "7734f32ad3df82db"],
}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(objm.paths, "_warned", set())


def problem_digest(p) -> str:
    """Everything a problem holds: id, match_by, meta, labels, and per crop its key, label, instance, box and pixels."""
    h = hashlib.sha256()
    h.update(json.dumps([p.id, p.match_by, p.meta, list(p.labels)], sort_keys=True).encode())
    for side in (p.source, p.target):
        h.update(b"|side|")
        for c in side:
            h.update(json.dumps([c.key, c.label, c.instance, list(c.box) if c.box else None,
                                 list(c.image.shape), str(c.image.dtype), str(c.mask.dtype)]).encode())
            h.update(c.image.tobytes())
            h.update(c.mask.tobytes())
    return h.hexdigest()[:16]


def _problem_files() -> list[Path]:
    return sorted(Path(os.environ["OBJM_CACHE_DIR"], "sim", "problems").rglob("*.problem"))


@pytest.mark.parametrize("config", list(CONFIGS))
def test_problems_are_identical_cold_warm_and_from_the_problem_cache(config):
    settings = {**SMALL, **CONFIGS[config]}
    assert [problem_digest(p) for p in SimDataset(**settings, cache=False).problems(seed=7)] == PINNED[config]
    first = SimDataset(**settings)  # renders (or reads renders), cuts, stores the problems
    assert [problem_digest(p) for p in first.problems(seed=7)] == PINNED[config]
    assert first.problems_from_cache == 0 and len(_problem_files()) == 3
    second = SimDataset(**settings)
    problems = list(second.problems(seed=7))
    assert [problem_digest(p) for p in problems] == PINNED[config]
    assert (second.renders, second.cache_hits, second.problems_from_cache) == (0, 6, 3)
    alone = SimDataset(**settings).problem(2, seed=7)  # random access reads the same entry
    assert problem_digest(alone) == PINNED[config][2]
    crop = problems[0].source[0]
    crop.image[0, 0] = 0  # served arrays are writable, as freshly cut ones are
    assert crop.mask.dtype == np.bool_ and crop.image.flags.writeable


def test_problem_cache_is_not_used_without_the_cache():
    ds = SimDataset(**SMALL, cache=False)
    list(ds.problems(seed=7))
    assert not _problem_files() and ds.problems_from_cache == 0


def _damage(path: Path, how: str, other: Path) -> None:
    data = bytearray(path.read_bytes())
    if how == "zeros":  # the payload (past the header) zeroed, as a power loss leaves it
        data[200:] = bytes(len(data) - 200)
    elif how == "random":
        data[:] = np.random.default_rng(0).integers(0, 256, len(data), dtype=np.uint8).tobytes()
    elif how == "truncated":
        data = data[: len(data) // 2]
    elif how == "bit_flip":  # one bit of one pixel
        data[len(data) - 100] ^= 0x01
    elif how == "another_entry":  # a valid entry, but of another key
        data = bytearray(other.read_bytes())
    elif how == "empty":
        data = bytearray()
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("how", ["zeros", "random", "truncated", "bit_flip", "another_entry", "empty"])
def test_damaged_problem_entry_is_rebuilt_with_one_warning(cache_log, how):
    clean = [problem_digest(p) for p in SimDataset(**SMALL).problems(seed=7)]
    assert clean == PINNED["default"]
    files = _problem_files()
    for f, other in zip(files, files[1:] + files[:1]):
        _damage(f, how, other)
    second = SimDataset(**SMALL)
    assert [problem_digest(p) for p in second.problems(seed=7)] == clean  # never served: rebuilt
    # Rebuilt from the (intact) render cache: nothing rendered, no problem read from the cache.
    assert (second.renders, second.cache_hits, second.problems_from_cache, second._problems.damaged) == (0, 6, 0, 3)
    assert len(cache_log) == 1 and "problem cache entry" in cache_log[0] and "damaged" in cache_log[0]
    third = SimDataset(**SMALL)  # the damaged entries were replaced
    assert [problem_digest(p) for p in third.problems(seed=7)] == clean
    assert (third.renders, third.problems_from_cache, third._problems.damaged) == (0, 3, 0)


def test_an_entry_whose_digest_matches_but_whose_payload_does_not_is_damaged(cache_log):
    """An entry sealed by the right key but describing other bytes (a future or broken writer) is rebuilt."""
    ds = SimDataset(**SMALL)
    clean = problem_digest(ds.problem(0, seed=7))
    key = ds.problem_key(0, seed=7)
    path = _problem_files()[0]
    body = path.read_bytes()[:-32]
    n = int.from_bytes(body[15:23], "little")
    header = json.loads(body[23:23 + n])
    header["source"][0][3] += 1  # one more row of pixels than the payload holds
    new_header = json.dumps(header, separators=(",", ":")).encode()
    forged = body[:15] + len(new_header).to_bytes(8, "little") + new_header + body[23 + n:]
    seal = hashlib.blake2b(key.encode() + b"\0", digest_size=16)
    seal.update(forged)
    path.write_bytes(forged + seal.hexdigest().encode())
    again = SimDataset(**SMALL)
    assert problem_digest(again.problem(0, seed=7)) == clean and again._problems.damaged == 1
    assert len(cache_log) == 1 and "payload size" in cache_log[0]


def test_a_problem_follows_the_render_entries_it_was_cut_from(cache_log):
    clean = [problem_digest(p) for p in SimDataset(**SMALL).problems(seed=7)]
    renders = sorted(Path(os.environ["OBJM_CACHE_DIR"], "sim", "renders").rglob("*.npz"))
    renders[0].unlink()  # one scene's render removed: its problem is rebuilt (and that scene rendered again)
    ds = SimDataset(**SMALL)
    assert [problem_digest(p) for p in ds.problems(seed=7)] == clean
    assert (ds.renders, ds.problems_from_cache) == (1, 2) and not cache_log  # stale, not damaged: no warning


def test_problem_cache_write_failure_goes_on_with_one_warning(monkeypatch, cache_log):
    import errno

    import objm_datasets.sim_problem_cache as pc

    real = pc.atomic_open

    def full(path, mode="w", **kw):
        if str(path).endswith(".problem"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, mode, **kw)

    monkeypatch.setattr(pc, "atomic_open", full)
    ds = SimDataset(**SMALL)
    assert [problem_digest(p) for p in ds.problems(seed=7)] == PINNED["default"]
    assert not _problem_files() and ds.renders == 6
    assert len(cache_log) == 1 and "No space left on device" in cache_log[0]


def test_problem_key_covers_every_setting_but_size_cache_and_device():
    base = SimDataset(**SMALL)
    key = base.problem_key(1, seed=7)
    assert key == SimDataset(**{**SMALL, "n_problems": 50}, device="cpu").problem_key(1, seed=7)
    assert key != base.problem_key(2, seed=7) and key != base.problem_key(1, seed=8)
    changed = {"setting": "cross_instance", "difficulty": "hard", "n_way": 5, "image_size": (128, 64),
               "padding": 0.2, "background": [0, 0, 0], "square": True, "min_area": 20, "camera_distance": 0.9,
               "fov": 45.0, "elevation": (30.0, 60.0), "view_change": 25.0, "shadows": False, "distractors": 1,
               "missing": 1}
    params = set(inspect.signature(SimDataset.__init__).parameters) - {"self"}
    # Every constructor argument either changes the key or is one of those that cannot change a problem.
    assert params == set(changed) | {"n_problems", "cache", "device", "catalogue"}
    for name, value in changed.items():
        assert SimDataset(**{**SMALL, name: value}).problem_key(1, seed=7) != key, name


def test_a_catalogue_change_changes_the_key(tmp_path):
    import pybullet_data

    mesh = Path(pybullet_data.getDataPath()) / "cube.obj"
    extra = tmp_path / "extra.yaml"
    extra.write_text("version: 1\nclasses:\n  crate:\n    instances:\n"
                     f"      teal: {{asset: {mesh}, colour: teal, rgba: [0.1, 0.6, 0.6], texture: none, scale: 0.06}}\n"
                     f"      grey: {{asset: {mesh}, colour: grey, rgba: [0.5, 0.5, 0.5], texture: none, scale: 0.05}}\n")
    assert SimDataset(**SMALL, catalogue=str(extra)).problem_key(0, 7) != SimDataset(**SMALL).problem_key(0, 7)


def test_without_readable_source_code_there_is_no_problem_cache(monkeypatch):
    import objm_datasets.sim as sim

    monkeypatch.setattr(sim, "source_digest", lambda modules: None)
    ds = SimDataset(**SMALL)
    assert ds.problem_key(0, seed=7) is None
    assert [problem_digest(p) for p in ds.problems(seed=7)] == PINNED["default"] and not _problem_files()


def test_source_digest_follows_the_code(tmp_path, monkeypatch):
    from objm_datasets.sim_problem_cache import source_digest

    (tmp_path / "objm_probe_mod_a.py").write_text("X = 1\n")
    (tmp_path / "objm_probe_mod_b.py").write_text("X = 1  # the same code, another file\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    a, b = source_digest(("objm_probe_mod_a",)), source_digest(("objm_probe_mod_b",))
    assert a is not None and b is not None and a != b
    assert source_digest(("objm_no_such_module_anywhere",)) is None


@pytest.mark.slow
def test_run_after_problem_cache_corruption_equals_the_clean_run(cli, tmp_path):
    args = ["run", "matcher=colour_hist", "n_way=4", "n_problems=3", "dataset.min_area=16",
            "dataset.image_size=[128,96]", "plots=false"]
    code, _, err = cli(*args, f"hydra.run.dir={tmp_path / 'clean'}")
    assert code == 0, err
    clean = json.loads((tmp_path / "clean" / "results.json").read_text())
    for f in _problem_files():
        _damage(f, "zeros", f)
    code, out, err = cli(*args, f"hydra.run.dir={tmp_path / 'again'}")
    assert code == 0, err
    again = json.loads((tmp_path / "again" / "results.json").read_text())
    assert again["metrics"] == clean["metrics"]
    clean_lines = (tmp_path / "clean" / "problems.jsonl").read_text().splitlines()
    again_lines = (tmp_path / "again" / "problems.jsonl").read_text().splitlines()
    assert [json.loads(x)["source"] for x in again_lines] == [json.loads(x)["source"] for x in clean_lines]
    assert err.count("problem cache entry") == 1 and "damaged" in err and "Traceback" not in out + err
