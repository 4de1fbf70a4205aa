"""The paper's similarity formulas, checked against explicit loops and hand values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from objm.errors import DataError
from objm.method.similarity import (
    l2_normalise,
    label_text_features,
    semantic_features,
    semantic_similarity,
    visual_similarity,
)


def _unit(v):
    v = [float(x) for x in v]
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v]


def _dot(a, b):
    return sum(float(x) * float(y) for x, y in zip(a, b))


def test_l2_normalise_values_and_zero_vector():
    x = np.array([[3.0, 4.0], [0.0, 0.0], [0.0, -2.0]])
    out = l2_normalise(x)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.0, 0.0], [0.0, -1.0]], rtol=1e-6)
    assert not np.isnan(out).any()


def test_l2_normalise_axis():
    x = np.array([[3.0, 0.0], [4.0, 5.0]])
    np.testing.assert_allclose(l2_normalise(x, axis=0), [[0.6, 0.0], [0.8, 1.0]], rtol=1e-6)


def test_visual_similarity_is_cosine_targets_by_sources():
    vs = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])  # 3 sources
    vt = np.array([[2.0, 0.0], [0.0, -1.0]])  # 2 targets
    s = visual_similarity(vs, vt)
    assert s.shape == (2, 3) and s.dtype == np.float32
    r = 1 / math.sqrt(2)
    np.testing.assert_allclose(s, [[1.0, r, 0.0], [0.0, -r, -1.0]], atol=1e-6)


def test_visual_similarity_empty_side():
    assert visual_similarity(np.zeros((0, 4)), np.ones((2, 4))).shape == (2, 0)
    assert visual_similarity(np.ones((3, 4)), np.zeros((0, 4))).shape == (0, 3)


@pytest.mark.parametrize(
    "vs, vt, match",
    [
        (np.ones((2, 3)), np.ones((2, 4)), "feature dimension 3 but target features has 4"),
        (np.ones(3), np.ones((2, 3)), r"source features must be a 2-D array.*shape \(3,\)"),
        (np.array([[1.0, np.nan]]), np.ones((1, 2)), "source features has 1 NaN or infinite"),
    ],
)
def test_visual_similarity_bad_input(vs, vt, match):
    with pytest.raises(DataError, match=match):
        visual_similarity(vs, vt)


def test_semantic_features_is_cosine_to_each_prompt():
    v = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    s = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 3.0]])
    c = semantic_features(v, s)
    assert c.shape == (2, 2) and c.dtype == np.float32
    np.testing.assert_allclose(c, [[1.0, 0.0], [1 / math.sqrt(2), 0.0]], atol=1e-6)


def test_semantic_similarity_equals_explicit_loop_over_formula():
    rng = np.random.default_rng(7)
    vs, vt, s = rng.normal(size=(4, 6)), rng.normal(size=(3, 6)), rng.normal(size=(5, 6))
    got = semantic_similarity(vs, vt, s)
    assert got.shape == (3, 4) and got.dtype == np.float32
    # S[i, j] = sum_k C_t[i, k] C_s[j, k],  C[x, k] = <v_x/|v_x|, s_k/|s_k|>
    sn = [_unit(row) for row in s]
    c_t = [[_dot(_unit(v), p) for p in sn] for v in vt]
    c_s = [[_dot(_unit(v), p) for p in sn] for v in vs]
    want = [[_dot(c_t[i], c_s[j]) for j in range(4)] for i in range(3)]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_semantic_similarity_is_not_renormalised_by_default():
    # One label; target and source crops both at cosine 0.5 to it: C = [[0.5]],
    # so S = 0.25 (the paper's formula), and 1.0 only when C is normalised.
    label = np.array([[1.0, 0.0]])
    crop = np.array([[0.5, math.sqrt(0.75)]])
    assert semantic_similarity(crop, crop, label)[0, 0] == pytest.approx(0.25, abs=1e-6)
    assert semantic_similarity(crop, crop, label, normalise_semantic=True)[0, 0] == pytest.approx(1.0, abs=1e-6)


def test_semantic_similarity_dimension_mismatch():
    with pytest.raises(DataError, match="text features has 3"):
        semantic_similarity(np.ones((2, 4)), np.ones((2, 4)), np.ones((5, 3)))


def test_label_text_features_normalised_mean_by_hand():
    # label 0: prompts (3,4) and (0,2) → normalised (0.6,0.8), (0,1) → mean (0.3,0.9)
    #          → /|.| = /sqrt(0.9) → (1/sqrt(10), 3/sqrt(10))
    # label 1: one prompt (−5, 0) → (−1, 0); a 1-D array counts as one prompt.
    out = label_text_features([np.array([[3.0, 4.0], [0.0, 2.0]]), np.array([-5.0, 0.0])])
    assert out.shape == (2, 2) and out.dtype == np.float32
    np.testing.assert_allclose(out, [[1 / math.sqrt(10), 3 / math.sqrt(10)], [-1.0, 0.0]], rtol=1e-6)


def test_label_text_features_differs_from_unnormalised_mean():
    # Plain mean of (10,0) and (0,1) is dominated by the long vector; the paper's is not.
    out = label_text_features([np.array([[10.0, 0.0], [0.0, 1.0]])])
    np.testing.assert_allclose(out, [[1 / math.sqrt(2), 1 / math.sqrt(2)]], rtol=1e-6)


def test_label_text_features_errors():
    with pytest.raises(DataError, match="at least one label"):
        label_text_features([])
    with pytest.raises(DataError, match="label 1 has no prompt"):
        label_text_features([np.ones((1, 3)), np.ones((0, 3))])
    with pytest.raises(DataError, match="label 1 have dimension 4, but label 0's have 3"):
        label_text_features([np.ones((1, 3)), np.ones((2, 4))])
