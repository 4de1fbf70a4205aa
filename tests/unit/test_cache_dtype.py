"""The embedding cache's storage precision (issue 17 §4): ``cache_dtype=float16`` halves the disk,
keeps the cache's integrity rules, and serves the numbers a cold run computed with."""

from __future__ import annotations

import numpy as np
import pytest

from objm.embedding.cache import CachedEmbedder, EmbeddingCache, namespace_of
from objm.errors import ConfigError
from objm.io.checksums import DamagedSegment, parse_segment_header

SIG = {"extractor": "test", "model": "m", "weights": "w#1", "preprocess": {}}


def _unit_rows(n: int, d: int = 64, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, d)).astype(np.float32)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _segment(cache: EmbeddingCache, suffix: str):
    return next(cache.path.glob(f"seg-*{suffix}"))


def test_float16_segments_hold_half_precision_and_read_back_as_float32(tmp_path):
    keys, vecs = [f"k{i}" for i in range(10)], _unit_rows(10)
    half = EmbeddingCache(SIG, root=tmp_path, dtype="float16")
    half.put_many(keys, vecs)
    header = _segment(half, ".keys").read_text().splitlines()[0]
    assert header.endswith(" dtype=float16") and header.startswith("#objm-seg 2 rows=10 dim=64 blake2b=")
    assert np.load(_segment(half, ".npy")).dtype == np.float16
    again = EmbeddingCache(SIG, root=tmp_path, dtype="float16")  # another run: from disk
    found, missing = again.get_many(keys)
    assert missing == []
    got = np.stack([found[i] for i in range(10)])
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, vecs.astype(np.float16).astype(np.float32))
    assert np.abs(got - vecs).max() < 1e-3  # half precision of unit-norm features: ~3 decimal digits


def test_float16_halves_the_array_bytes(tmp_path):
    keys, vecs = [f"k{i}" for i in range(200)], _unit_rows(200, d=512)
    sizes = {}
    for dtype in ("float32", "float16"):
        cache = EmbeddingCache(SIG, root=tmp_path / dtype, dtype=dtype)
        cache.put_many(keys, vecs)
        sizes[dtype] = _segment(cache, ".npy").stat().st_size
    assert sizes["float32"] - 128 == 200 * 512 * 4 and sizes["float16"] - 128 == 200 * 512 * 2  # + the .npy header


def test_storage_precision_is_part_of_the_namespace_and_float32_keeps_its_own(tmp_path):
    f32 = EmbeddingCache(SIG, root=tmp_path)
    f16 = EmbeddingCache(SIG, root=tmp_path, dtype="float16")
    assert f32.namespace == namespace_of(SIG)  # caches written before the option stay valid
    assert f16.namespace == namespace_of({**SIG, "cache_dtype": "float16"}) != f32.namespace
    f32.put_many(["k"], _unit_rows(1))
    assert f16.get_many(["k"])[1] == [0]  # float32 features are never served as float16 ones


def test_a_cold_run_computes_with_the_stored_numbers(tmp_path):
    from tiny_models import make_crop

    crops = [make_crop("red", f"r/{i}", seed=i) for i in range(4)]
    vecs = _unit_rows(4, d=16, seed=3)
    encode = lambda items: vecs[[int(c.key.split("/")[1]) for c in items]]  # noqa: E731
    cold = CachedEmbedder(encode, EmbeddingCache(SIG, root=tmp_path, dtype="float16"))(crops)
    warm_cache = EmbeddingCache(SIG, root=tmp_path, dtype="float16")
    warm = CachedEmbedder(encode, warm_cache)(crops)
    assert warm_cache.hits == 4
    np.testing.assert_array_equal(cold, warm)  # just embedded == read back: one set of numbers
    np.testing.assert_array_equal(cold, vecs.astype(np.float16).astype(np.float32))


def test_a_segment_whose_array_is_not_its_headers_dtype_is_dropped(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path, dtype="float16")
    cache.put_many(["a", "b"], _unit_rows(2))
    keys_file = _segment(cache, ".keys")
    lines = keys_file.read_text().splitlines()
    keys_file.write_text("\n".join([lines[0].replace(" dtype=float16", ""), *lines[1:]]) + "\n")  # claims float32
    again = EmbeddingCache(SIG, root=tmp_path, dtype="float16")
    found, missing = again.get_many(["a", "b"])
    assert (found, missing) == ({}, [0, 1])
    assert again.dropped_segments == 1 and not keys_file.exists()


def test_segment_header_parsing():
    digest = "0" * 32
    assert parse_segment_header(f"#objm-seg 2 rows=3 dim=4 blake2b={digest}") == (3, 4, digest)
    assert parse_segment_header(f"#objm-seg 2 rows=3 dim=4 blake2b={digest}", with_dtype=True) == (3, 4, digest,
                                                                                                   "float32")
    assert parse_segment_header(f"#objm-seg 2 rows=3 dim=4 blake2b={digest} dtype=float16",
                                with_dtype=True)[3] == "float16"
    for bad in (f"#objm-seg 2 rows=3 dim=4 blake2b={digest} dtype=int8",
                f"#objm-seg 2 rows=3 dim=4 blake2b={digest} colour=red",
                f"#objm-seg 2 rows=3 dim=4 blake2b={digest} dtype=float16 dtype=float16"):
        with pytest.raises(DamagedSegment):
            parse_segment_header(bad)


def test_unknown_storage_precision_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cache_dtype must be one of float32, float16, got 'bfloat16'"):
        EmbeddingCache(SIG, root=tmp_path, dtype="bfloat16")


def test_a_row_beyond_float16s_range_is_not_stored_and_stays_as_computed(tmp_path):
    cache = EmbeddingCache(SIG, root=tmp_path, dtype="float16")
    vecs = np.array([[1e6, 1.0], [0.5, 0.25]], dtype=np.float32)  # an unnormalised extractor's row
    cache.put_many(["big", "small"], vecs)
    served = cache.as_stored(vecs)
    np.testing.assert_array_equal(served[0], vecs[0])  # not rounded to inf
    found, missing = EmbeddingCache(SIG, root=tmp_path, dtype="float16").get_many(["big", "small"])
    assert missing == [0] and found[1].tolist() == [0.5, 0.25]
