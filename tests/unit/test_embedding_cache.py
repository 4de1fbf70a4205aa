"""The on-disk embedding cache: keys, persistence, stale content, concurrency, crash safety, scale."""

from __future__ import annotations

import numpy as np
import pytest

from objm.embedding.cache import CachedEmbedder, EmbeddingCache, crop_digest, entry_key, namespace_of
from tiny_models import make_crop

SIG = {"extractor": "test", "model": "m", "weights": "w#1", "preprocess": {}}


def _vecs(n: int, d: int = 8, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, d)).astype(np.float32)


def test_put_get_roundtrip_and_persistence(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path)
    keys = [f"k{i}" for i in range(5)]
    vecs = _vecs(5)
    cache.put_many(keys, vecs)
    found, missing = cache.get_many(["k1", "nope", "k4"])
    assert missing == [1] and set(found) == {0, 2}
    np.testing.assert_array_equal(found[0], vecs[1])
    # A new instance (another run) reads the segments from disk, not from memory.
    again = EmbeddingCache(SIG, root=tmp_path)
    found, missing = again.get_many(keys)
    assert missing == [] and len(again) == 5
    np.testing.assert_array_equal(np.stack([found[i] for i in range(5)]), vecs)
    assert (again.hits, again.misses) == (5, 0)


def test_namespace_separates_models_weights_and_preprocessing(tmp_path):
    a = EmbeddingCache(SIG, root=tmp_path)
    a.put_many(["k"], _vecs(1))
    for change in ({"weights": "w#2"}, {"model": "m2"}, {"preprocess": {"background": "mask"}}):
        other = EmbeddingCache({**SIG, **change}, root=tmp_path)
        assert other.namespace != a.namespace
        assert other.get_many(["k"])[1] == [0]
    assert namespace_of(dict(reversed(list(SIG.items())))) == a.namespace  # key order does not matter


def test_changed_crop_under_the_same_key_is_not_served_stale():
    crop = make_crop("red", "lvis:ann/1", seed=1)
    changed = make_crop("red", "lvis:ann/1", seed=2)
    masked = make_crop("red", "lvis:ann/1", seed=1, mask_fraction=0.5)
    assert crop_digest(crop) == crop_digest(make_crop("red", "lvis:ann/1", seed=1))
    assert len({crop_digest(crop), crop_digest(changed), crop_digest(masked)}) == 3
    assert entry_key(crop.key, crop_digest(crop)) != entry_key("other", crop_digest(crop))


def test_cached_embedder_embeds_each_unique_crop_once(tmp_path):
    calls = []

    def encode(crops):
        calls.append([c.key for c in crops])
        # key + 1: an all-zero vector is never cached (see test_invalid_vectors_are_never_served).
        return np.stack([np.full(4, float(int(c.key.split("/")[1])) + 1, np.float32) for c in crops])

    crops = [make_crop("red", f"c/{i}", seed=i) for i in range(4)]
    emb = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path))
    out = emb([crops[0], crops[1], crops[0]])  # a duplicate inside one call
    assert calls == [["c/0", "c/1"]] and out[2, 0] == 1.0 and out[1, 0] == 2.0
    out = emb(crops)
    assert calls[-1] == ["c/2", "c/3"]
    np.testing.assert_array_equal(out[:, 0], [1, 2, 3, 4])
    assert (emb.embedded, emb.hits) == (4, 3)
    # Another run: everything from disk.
    fresh = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path))
    np.testing.assert_array_equal(fresh(crops), out)
    assert (fresh.embedded, fresh.hits, len(calls)) == (0, 4, 2)
    # cache=False embeds everything every time.
    nocache = CachedEmbedder(encode, None)
    nocache(crops)
    assert nocache.embedded == 4 and calls[-1] == [c.key for c in crops]


def test_two_writers_share_a_namespace(tmp_path):
    a, b = EmbeddingCache(SIG, root=tmp_path), EmbeddingCache(SIG, root=tmp_path)
    a.get_many(["x"])  # both have opened (indexed) the namespace before the other writes
    b.get_many(["x"])
    a.put_many(["a1", "a2"], _vecs(2, seed=1))
    b.put_many(["b1"], _vecs(1, seed=2))
    found, missing = a.get_many(["a1", "b1"])  # a finds b's segment by rescanning on a miss
    assert missing == [] and len(found) == 2


def test_a_crash_mid_write_leaves_no_entry(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path)
    cache.put_many(["ok"], _vecs(1))
    # A segment whose keys file was never written (killed between the two renames).
    np.save(cache.path / "seg-99999999999999999999-deadbeef.npy", _vecs(1))
    # And a keys file whose array is unreadable: its entries are misses, not errors.
    (cache.path / "seg-99999999999999999998-deadbeef.keys").write_text("broken\n")
    (cache.path / "seg-99999999999999999998-deadbeef.npy").write_bytes(b"not an npy")
    again = EmbeddingCache(SIG, root=tmp_path)
    found, missing = again.get_many(["ok", "broken"])
    assert list(found) == [0] and missing == [1]
    assert not list(cache.path.glob(".*.tmp"))


def test_memory_lru_is_bounded(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path, memory_bytes=10 * 8 * 4)
    cache.put_many([f"k{i}" for i in range(50)], _vecs(50))
    assert cache._lru_bytes <= 10 * 8 * 4 and len(cache._lru) == 10
    found, missing = cache.get_many([f"k{i}" for i in range(50)])  # the rest still come from disk
    assert missing == [] and len(found) == 50


def test_compaction_keeps_every_entry(tmp_path, monkeypatch):
    import objm.embedding.cache as ec

    monkeypatch.setattr(ec, "COMPACT_AFTER", 4)
    cache = EmbeddingCache(SIG, root=tmp_path)
    vecs = _vecs(12)
    for i in range(6):
        cache.put_many([f"k{2 * i}", f"k{2 * i + 1}"], vecs[2 * i: 2 * i + 2])
    assert len(list(cache.path.glob("seg-*.keys"))) == 6
    again = EmbeddingCache(SIG, root=tmp_path)  # opening compacts
    found, missing = again.get_many([f"k{i}" for i in range(12)])
    assert missing == [] and len(list(cache.path.glob("seg-*.keys"))) == 1
    np.testing.assert_array_equal(np.stack([found[i] for i in range(12)]), vecs)


def test_100k_entries_in_few_files(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path)
    n, d = 100_000, 4
    keys = [entry_key(f"lvis:ann/{i}", "0" * 32) for i in range(n)]
    vecs = np.arange(n * d, dtype=np.float32).reshape(n, d)
    for a in range(0, n, 25_000):  # four runs' chunks
        cache.put_many(keys[a:a + 25_000], vecs[a:a + 25_000])
    assert len(list(cache.path.iterdir())) == 4 * 2 + 1  # segments (.npy + .keys) and meta.json
    again = EmbeddingCache(SIG, root=tmp_path)
    probe = list(range(0, n, 997))
    found, missing = again.get_many([keys[i] for i in probe])
    assert missing == []
    np.testing.assert_array_equal(np.stack([found[j] for j in range(len(probe))]), vecs[probe])


def test_length_mismatch_is_an_error(tmp_path):
    with pytest.raises(ValueError):
        EmbeddingCache(SIG, root=tmp_path).put_many(["a", "b"], _vecs(1))
