"""Fault injection on objm's caches: damaged entries are detected and recomputed, cache-folder faults are one line.

Every case asserts by value: the vectors / pixels / metric after the fault equal the clean
ones, and the damaged entries count as recomputed, not as cache hits.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

import objm.paths
from objm.embedding.cache import SEGMENT_MAGIC, CachedEmbedder, EmbeddingCache
from objm.errors import ConfigError
from tiny_models import TINY_CLIP, make_crop

SIG = {"extractor": "test", "model": "fault", "weights": "w#1", "preprocess": {}}
SMALL = dict(image_size=(128, 96), min_area=16, n_problems=3, n_way=4)


@pytest.fixture(autouse=True)
def _fresh_warnings(monkeypatch):
    """Each test sees objm.paths' once-per-process warnings afresh."""
    monkeypatch.setattr(objm.paths, "_warned", set())


def encode(crops) -> np.ndarray:
    """A tiny deterministic encoder: mean and spread of each channel, plus one (never all zeros)."""
    return np.stack([np.concatenate([c.image.reshape(-1, 3).mean(0), c.image.reshape(-1, 3).std(0), [1.0]])
                     for c in crops]).astype(np.float32)


def _crops(n: int = 6):
    return [make_crop(["red", "green", "blue"][i % 3], f"c/{i}", seed=i) for i in range(n)]


def _header_end(path: Path) -> int:
    with open(path, "rb") as fh:
        version = np.lib.format.read_magic(fh)
        getattr(np.lib.format, f"read_array_header_{version[0]}_{version[1]}")(fh)
        return fh.tell()


def corrupt_npy(path: Path, how: str) -> None:
    """Damage a .npy file as a power loss or a bad disk would."""
    data = bytearray(path.read_bytes())
    start = _header_end(path)
    rng = np.random.default_rng(0)
    if how == "zeros":
        data[start:] = bytes(len(data) - start)
    elif how == "random":
        data[start:] = rng.integers(0, 256, len(data) - start, dtype=np.uint8).tobytes()
    elif how == "random_file":
        data[:] = rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()
    elif how == "truncated":
        del data[start + 4:]
    path.write_bytes(bytes(data))


def disk_full(real_atomic_open):
    """``atomic_open`` whose file fails its first write with ENOSPC (as a full disk does)."""

    class Full:
        def __init__(self, fh):
            self._fh = fh

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self._fh, name)

    @contextlib.contextmanager
    def opener(path, mode="w", **kwargs):
        with real_atomic_open(path, mode, **kwargs) as fh:
            yield Full(fh)

    return opener


# ----------------------------------------------------------------------------- embedding cache

@pytest.mark.parametrize("how", ["zeros", "random", "random_file", "truncated"])
def test_damaged_segment_is_dropped_logged_once_and_recomputed(tmp_path, cache_log, how):
    crops = _crops()
    clean = encode(crops)
    first = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path))
    first(crops[:3])
    first(crops[3:])  # two segments
    segments = sorted(first.cache.path.glob("seg-*.npy"))
    assert len(segments) == 2
    for seg in segments:
        corrupt_npy(seg, how)

    second = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path))
    out = second(crops)
    np.testing.assert_array_equal(out, clean)
    assert (second.embedded, second.hits) == (6, 0)  # recomputed, not cache hits
    assert (second.cache.dropped_segments, second.cache.dropped_entries) == (2, 6)
    assert len(cache_log) == 1 and "failed its integrity check" in cache_log[0]
    assert not any(p.exists() for p in segments)  # dropped: the next run does not see them again

    third = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path))
    np.testing.assert_array_equal(third(crops), clean)
    assert (third.embedded, third.hits) == (0, 6)
    assert len(cache_log) == 1


def test_segment_without_checksum_header_is_not_served(tmp_path, cache_log):
    cache = EmbeddingCache(SIG, root=tmp_path)
    cache.put_many(["a", "b"], np.ones((2, 3), np.float32))
    keys_file = next(cache.path.glob("seg-*.keys"))
    keys_file.write_text("a\nb\n")  # the layout before checksums: keys only
    again = EmbeddingCache(SIG, root=tmp_path)
    assert again.get_many(["a", "b"]) == ({}, [0, 1])
    assert len(cache_log) == 1 and "no checksum header" in cache_log[0]


def test_a_header_for_another_array_fails(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path)
    cache.put_many(["a"], np.ones((1, 3), np.float32))
    cache.put_many(["b"], np.full((1, 3), 2.0, np.float32))
    one, two = sorted(cache.path.glob("seg-*.npy"))
    one.write_bytes(two.read_bytes())  # a valid array, but not the one the checksum covers
    found, missing = EmbeddingCache(SIG, root=tmp_path).get_many(["a", "b"])
    assert missing == [0] and found[1].tolist() == [2.0, 2.0, 2.0]


def test_non_finite_and_all_zero_vectors_are_never_served(tmp_path):
    vecs = np.array([[1, 2, 3], [np.nan, 1, 1], [0, 0, 0], [np.inf, 0, 1], [4, 5, 6]], np.float32)
    keys = list("abcde")
    cache = EmbeddingCache(SIG, root=tmp_path)
    cache.put_many(keys, vecs)  # the bad rows are not stored
    for c in (cache, EmbeddingCache(SIG, root=tmp_path)):  # neither from memory nor from disk
        found, missing = c.get_many(keys)
        assert missing == [1, 2, 3] and found[0].tolist() == [1, 2, 3] and found[4].tolist() == [4, 5, 6]
    # A segment with a valid checksum that holds bad rows (written by another tool): still misses.
    from objm.io.checksums import file_digest

    seg = cache.path / "seg-99999999999999999999-00000000"
    np.save(f"{seg}.npy", vecs)
    Path(f"{seg}.keys").write_text(f"{SEGMENT_MAGIC} rows=5 dim=3 blake2b={file_digest(f'{seg}.npy')}\n"
                                   + "\n".join(f"x{k}" for k in keys) + "\n")
    found, missing = EmbeddingCache(SIG, root=tmp_path).get_many([f"x{k}" for k in keys])
    assert missing == [1, 2, 3] and sorted(found) == [0, 4]


def test_disk_full_skips_the_segment_with_one_warning(tmp_path, monkeypatch, cache_log):
    import objm.embedding.cache as ec

    monkeypatch.setattr(ec, "atomic_open", disk_full(ec.atomic_open))
    crops = _crops()
    emb = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path))
    np.testing.assert_array_equal(emb(crops[:3]), encode(crops[:3]))
    np.testing.assert_array_equal(emb(crops), encode(crops))  # the run goes on
    assert emb.embedded == 6
    assert len(cache_log) == 1 and "No space left on device" in cache_log[0] and "skipped" in cache_log[0]
    assert not list(emb.cache.path.glob("seg-*")) and not list(emb.cache.path.glob(".*.tmp"))


# ----------------------------------------------------------------------------- render cache

def _crop_values(problems) -> list:
    return [[(c.key, c.image.tobytes(), c.mask.tobytes()) for c in p.source + p.target] for p in problems]


def _rewrite(path: Path, how: str, other: Path) -> None:
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    comment = zipfile.ZipFile(path).comment
    if how == "other_pixels":  # a plain np.savez of valid arrays with other pixels
        np.savez(path, **{**arrays, "rgb": arrays["rgb"][::-1].copy()})
    elif how == "other_pixels_same_comment":
        with zipfile.ZipFile(path, "w") as zf:
            for name, arr in {**arrays, "rgb": 255 - arrays["rgb"]}.items():
                with zf.open(f"{name}.npy", "w") as fh:
                    np.lib.format.write_array(fh, arr)
            zf.comment = comment
    elif how == "missing_arrays":
        np.savez(path, rgb=arrays["rgb"])
    elif how == "another_entry":  # a valid entry, but of another key
        path.write_bytes(other.read_bytes())
    elif how == "garbage":
        path.write_bytes(b"PK\x03\x04 not really a zip")


@pytest.mark.parametrize("how", ["other_pixels", "other_pixels_same_comment", "missing_arrays",
                                 "another_entry", "garbage"])
@pytest.mark.slow
def test_damaged_render_entry_is_rendered_again(isolated_caches, cache_log, how):
    from objm_datasets.sim import SimDataset

    first = SimDataset(**SMALL)
    clean = _crop_values(first.problems(seed=3))
    files = sorted(Path(os.environ["OBJM_CACHE_DIR"], "sim", "renders").rglob("*.npz"))
    assert first.renders == 6 and len(files) == 6
    for f, other in zip(files, files[1:] + files[:1]):
        _rewrite(f, how, other)

    second = SimDataset(**SMALL)
    assert _crop_values(second.problems(seed=3)) == clean  # the re-rendered pixels are the clean ones
    assert (second.renders, second.cache_hits, second._cache.damaged) == (6, 0, 6)
    assert len(cache_log) == 1 and "damaged" in cache_log[0]
    third = SimDataset(**SMALL)  # the damaged files were replaced
    assert _crop_values(third.problems(seed=3)) == clean and (third.renders, third.cache_hits) == (0, 6)


def test_render_cache_disk_full_renders_on(isolated_caches, monkeypatch, cache_log):
    import objm_robots.world.cache as rc
    from objm_datasets.sim import SimDataset

    clean = _crop_values(SimDataset(**SMALL, cache=False).problems(seed=4))

    monkeypatch.setattr(rc, "atomic_open", disk_full(rc.atomic_open))
    ds = SimDataset(**SMALL)
    assert _crop_values(ds.problems(seed=4)) == clean and ds.renders == 6
    assert len(cache_log) == 1 and "No space left on device" in cache_log[0]
    assert not [p for p in Path(os.environ["OBJM_CACHE_DIR"]).rglob("*") if p.is_file()]  # no entry, no temp file


# ----------------------------------------------------------------------------- cache folder faults

def test_cache_dir_that_is_a_file_is_one_config_error(tmp_path, monkeypatch):
    target = tmp_path / "not-a-folder"
    target.write_text("mine\n")
    monkeypatch.setenv("OBJM_CACHE_DIR", str(target))
    for fn in (objm.paths.cache_dir, objm.paths.writable_cache_dir):
        with pytest.raises(ConfigError, match=r"OBJM_CACHE_DIR=.*not-a-folder is a file, not a folder; set OBJM_CACHE_DIR"):
            fn("embeddings")
    assert target.read_text() == "mine\n"


def test_unwritable_cache_dir_means_no_cache_with_one_warning(tmp_path, monkeypatch, cache_log):
    from objm_datasets.sim import SimDataset

    root = tmp_path / "ro-cache"
    monkeypatch.setenv("OBJM_CACHE_DIR", str(root))
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if str(p).startswith(str(root))
                        else real_access(p, mode, **kw))
    clean = _crop_values(SimDataset(**SMALL, cache=False).problems(seed=6))
    ds = SimDataset(**SMALL)
    assert _crop_values(ds.problems(seed=6)) == clean and ds.renders == 6
    crops = _crops(3)
    emb = CachedEmbedder(encode, EmbeddingCache(SIG))
    np.testing.assert_array_equal(emb(crops), encode(crops))
    assert emb.cache.path is None
    assert len(cache_log) == 1 and "not writable" in cache_log[0] and "OBJM_CACHE_DIR" in cache_log[0]
    assert not [p for p in root.rglob("*") if p.is_file()]


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="permissions do not bind root")
def test_read_only_cache_dir_for_real(tmp_path, monkeypatch, cache_log):
    root = tmp_path / "ro"
    root.mkdir(mode=0o555)
    monkeypatch.setenv("OBJM_CACHE_DIR", str(root))
    try:
        assert objm.paths.writable_cache_dir("embeddings") is None
        assert len(cache_log) == 1 and "not writable" in cache_log[0]
    finally:
        root.chmod(0o755)


# ----------------------------------------------------------------------------- end to end (CLI)

RUN = ["run", "matcher=clip_visual", f"matcher.model={TINY_CLIP}", "matcher.pretrained=null",
       "matcher.allow_random_weights=true", "dataset=sim", "n_way=4", "n_problems=3", "dataset.min_area=16",
       "dataset.image_size=[128,96]", "dataset.difficulty=hardest", "device=cpu"]


@pytest.mark.slow
@pytest.mark.parametrize("what", ["embeddings", "renders"])
def test_run_after_cache_corruption_equals_the_clean_run(cli, tiny_clip, isolated_caches, what):
    tmp = isolated_caches
    code, _, err = cli(*RUN, f"hydra.run.dir={tmp / 'clean'}")
    assert code == 0, err
    clean = json.loads((tmp / "clean" / "results.json").read_text())
    cache = Path(os.environ["OBJM_CACHE_DIR"])
    if what == "embeddings":
        segments = list((cache / "embeddings").rglob("seg-*.npy"))
        assert segments
        for seg in segments:
            corrupt_npy(seg, "zeros")
    else:
        for f in (cache / "sim" / "renders").rglob("*.npz"):
            with np.load(f) as z:
                arrays = {k: z[k] for k in z.files}
            np.savez(f, **{**arrays, "rgb": np.roll(arrays["rgb"], 17, axis=1)})
    code, out, err = cli(*RUN, f"hydra.run.dir={tmp / 'again'}")
    assert code == 0, err
    again = json.loads((tmp / "again" / "results.json").read_text())
    assert again["metrics"] == clean["metrics"]
    if what == "embeddings":  # every crop embedded again, none served from the damaged segments
        assert (again["crops_embedded"], again["cache_hits"]) == (clean["crops_embedded"], clean["cache_hits"])
    else:  # re-rendered crops are byte-identical to the clean ones: their embeddings are all cache hits
        assert (again["crops_embedded"], again["cache_hits"]) == (0, clean["crops_embedded"] + clean["cache_hits"])
    assert "Traceback" not in out + err


def test_cli_cache_dir_is_a_file(cli, isolated_caches, monkeypatch):
    target = isolated_caches / "file"
    target.write_text("x")
    monkeypatch.setenv("OBJM_CACHE_DIR", str(target))
    code, out, err = cli("run", "matcher=colour_hist", "n_problems=1", "dataset.image_size=[128,96]",
                         f"hydra.run.dir={isolated_caches / 'r'}")
    assert code == 2
    assert "OBJM_CACHE_DIR=" in err and "is a file, not a folder" in err and "Traceback" not in out + err
    assert target.read_text() == "x"
    assert not (isolated_caches / "r" / "problems.jsonl").exists()  # refused before any work
