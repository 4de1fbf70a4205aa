"""The fused matcher (issue 15): per-problem normalisation, the weighted sum, parts built through the
registry with their own options, and one embedding pass for parts on the same model — on the fake
CLIP of tests/fakes/fake_clip, whose embeddings are chosen here."""

from __future__ import annotations

import numpy as np
import pytest

from fake_clip_site import fake_clip  # noqa: F401  (the fixture)
from objm.errors import ConfigError
from objm.types import Crop, MatchingProblem
from objm_plugins.matchers.fused import FusedMatcher, fuse, normalise_similarity


def test_zscore_and_minmax_normalise_each_matrix_on_its_own():
    s = np.array([[1.0, 3.0], [5.0, 7.0]])  # mean 4, population std sqrt(5)
    np.testing.assert_allclose(normalise_similarity(s, "zscore"), (s - 4) / np.sqrt(5))
    np.testing.assert_allclose(normalise_similarity(s, "minmax"), [[0, 1 / 3], [2 / 3, 1]])
    np.testing.assert_array_equal(normalise_similarity(s, "none"), s)
    for how in ("zscore", "minmax"):  # no spread, no preference
        np.testing.assert_array_equal(normalise_similarity(np.full((2, 3), 0.4), how), np.zeros((2, 3)))
        np.testing.assert_array_equal(normalise_similarity(np.array([[0.9]]), how), [[0.0]])
    assert normalise_similarity(np.zeros((0, 3))).shape == (0, 3)


def test_fuse_is_the_weighted_sum_of_the_normalised_parts():
    a = np.array([[0.9, 0.1], [0.2, 0.8]])  # mean .5, std sqrt(.125)
    b = np.array([[0.002, 0.004], [0.006, 0.004]])  # mean .004, std sqrt(2e-6)
    za = (a - 0.5) / np.sqrt(0.125)
    zb = (b - 0.004) / np.sqrt(2e-6)
    np.testing.assert_allclose(fuse([a, b], [0.25, 0.75]), 0.25 * za + 0.75 * zb, rtol=1e-6)
    np.testing.assert_allclose(fuse([a, b], [1, 0]), za, rtol=1e-6)
    np.testing.assert_allclose(fuse([a, b], [1, 1], "minmax"),
                               (a - 0.1) / 0.8 + (b - 0.002) / 0.004, rtol=1e-6)


def _crop(key: str, label: str) -> Crop:
    return Crop(image=np.zeros((2, 2, 3), np.uint8), mask=np.ones((2, 2), bool), label=label, instance=key, key=key)


def _problems(fake) -> list[MatchingProblem]:
    fake.TEXTS.update({"cat": [1, 0, 0, 0], "car": [0.6, 0.8, 0, 0], "cup": [0, 0, 0, 1]})
    fake.IMAGES.update({"a/t0": [3, 4, 0, 0], "a/t1": [0, 0, 1, 0], "a/s0": [4, 3, 0, 0], "a/s1": [0, 1, 1, 1],
                        "b/t0": [1, 0, 0, 1], "b/t1": [0, 1, 0, 0], "b/s0": [0, 2, 1, 0], "b/s1": [1, 1, 0, 1]})
    out = []
    for p in ("a", "b"):
        out.append(MatchingProblem(id=p, target=[_crop(f"{p}/t0", "cat"), _crop(f"{p}/t1", "car")],
                                   source=[_crop(f"{p}/s0", "cat"), _crop(f"{p}/s1", "car")], labels=["cat", "car"]))
    return out


def _unit(rows) -> np.ndarray:
    x = np.asarray(rows, dtype=np.float64)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _z(s: np.ndarray) -> np.ndarray:
    return (s - s.mean()) / s.std()


def test_fused_matrix_is_the_hand_computed_weighted_sum_of_z_scored_parts(fake_clip):
    problems = _problems(fake_clip)
    m = FusedMatcher(parts=["fake_visual", "fake_semfeat"], weights=[0.25, 0.75],
                     part_args={"fake_semfeat": {"labels": "all"}})
    text = _unit([fake_clip.TEXTS["cat"], fake_clip.TEXTS["car"]])  # -K: the problem's labels cat, car
    m.prepare([c for p in problems for c in (*p.source, *p.target)])
    got = m.similarity_many(problems)
    for p, fused in zip(problems, got):
        v_t = _unit([fake_clip.IMAGES[c.key] for c in p.target])
        v_s = _unit([fake_clip.IMAGES[c.key] for c in p.source])
        visual = v_t @ v_s.T
        semantic = (v_t @ text.T) @ (v_s @ text.T).T
        want = 0.25 * _z(visual) + 0.75 * _z(semantic)
        np.testing.assert_allclose(fused, want, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(m.similarity(p.source, p.target, p.labels), want, rtol=1e-5, atol=1e-6)
    stats = m.stats()
    assert stats["weights"] == [0.25, 0.75] and stats["normalise"] == "zscore"
    assert set(stats["parts"]) == {"fake_visual", "fake_semfeat"}
    assert stats["parts"]["fake_semfeat"]["label_set"] == "all"


@pytest.mark.parametrize("cache", [True, False])
def test_parts_on_one_model_share_one_forward_pass(fake_clip, cache):
    problems = _problems(fake_clip)
    crops = [c for p in problems for c in (*p.source, *p.target)]
    m = FusedMatcher(parts=["fake_visual", "fake_semfeat"], part_args={"fake_semfeat": {"labels": "vocabulary"}},
                     cache=cache)
    visual, semantic = m.parts
    assert m.shared == [["fake_visual", "fake_semfeat"]]  # the leader first
    assert visual.extractor is semantic.extractor
    m.prepare(crops)
    m.similarity_many(problems)
    # One encode call over the 8 unique crops, for both parts.
    assert (semantic.extractor.image_calls, semantic.extractor.images_encoded) == (1, 8)
    assert m.stats()["crops_embedded"] == 8 and m.stats()["shared_embeddings"] == m.shared
    # Without sharing (and without a cache to read) each part embeds them itself: twice the work.
    alone = [FusedMatcher(parts=["fake_visual"], cache=False), FusedMatcher(parts=["fake_semfeat"], cache=False)]
    for f in alone:
        f.prepare(crops)
        f.similarity_many(problems)
    assert sum(f.parts[0].extractor.images_encoded for f in alone) == 16


def test_a_part_weighted_zero_is_built_but_not_computed_and_random_weights_are_flagged(fake_clip):
    problems = _problems(fake_clip)
    m = FusedMatcher(parts=["fake_visual", "fake_semfeat"], weights=[1, 0])
    m.prepare([c for p in problems for c in (*p.source, *p.target)])
    visual_only = m.similarity_many(problems)
    np.testing.assert_allclose(visual_only[0], _z(m.parts[0].similarity(problems[0].source, problems[0].target, [])),
                               rtol=1e-6)
    assert m.weights_identity is None  # the fake parts have no weights


def test_bad_fused_options_are_refused_in_one_line(fake_clip):
    with pytest.raises(ConfigError, match=r"weights must be 2 number\(s\) >= 0 \(one per part, not all 0\), got \[1\]"):
        FusedMatcher(parts=["fake_visual", "fake_semfeat"], weights=[1])
    with pytest.raises(ConfigError, match="not all 0"):
        FusedMatcher(parts=["fake_visual", "fake_semfeat"], weights=[0, 0])
    with pytest.raises(ConfigError, match="weights must be .* got \\[-1, 2\\]"):
        FusedMatcher(parts=["fake_visual", "fake_semfeat"], weights=[-1, 2])
    with pytest.raises(ConfigError, match="parts names fake_visual more than once"):
        FusedMatcher(parts=["fake_visual", "fake_visual"])
    with pytest.raises(ConfigError, match="normalise must be one of zscore, minmax, none"):
        FusedMatcher(parts=["fake_visual"], normalise="softmax")
    with pytest.raises(ConfigError, match="part_args.fake_visual configures matcher 'fake_semfeat'"):
        FusedMatcher(parts=["fake_visual"], part_args={"fake_visual": {"_name_": "fake_semfeat"}})
    with pytest.raises(ConfigError, match="^fused part fake_semfeat: .*labels must be 'present'"):
        FusedMatcher(parts=["fake_semfeat"], part_args={"fake_semfeat": {"labels": "nope"}})
