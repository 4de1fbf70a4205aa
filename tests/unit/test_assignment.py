"""Argmax and Hungarian assignment: hand-worked cases and brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from objm.method.assignment import argmax_assignment, hungarian_assignment
from objm.errors import ConfigError, DataError
from objm_plugins.assigners import ArgmaxAssigner, HungarianAssigner

# Greedy argmax takes column 0 for rows 0 and 1 (a collision), and a greedy
# one-to-one pass (row 0 takes 0, row 1 then 1, row 2 then 2) totals 9+2+1 = 12.
# The optimum is row0→1, row1→0, row2→2: 8 + 7 + 1 = 16 (all six permutations are
# listed in test_hungarian_hand_worked_3x3_beats_greedy).
S3 = np.array(
    [
        [9.0, 8.0, 0.0],
        [7.0, 2.0, 0.0],
        [0.0, 3.0, 1.0],
    ]
)


def _total(s, assignment):
    return sum(s[i, j] for i, j in enumerate(assignment) if j != -1)


def _brute_force_value(s, threshold=None):
    """(number of matched pairs, total) of the best matching, lexicographically."""
    n_t, n_s = s.shape
    best = (0, 0.0)
    targets = range(n_t)
    for k in range(min(n_t, n_s), 0, -1):
        for rows in itertools.combinations(targets, k):
            for cols in itertools.permutations(range(n_s), k):
                vals = [s[r, c] for r, c in zip(rows, cols)]
                if threshold is not None and min(vals) < threshold:
                    continue
                best = max(best, (k, sum(vals)))
        if best[0] == k:
            break
    return best


def test_hungarian_hand_worked_3x3_beats_greedy():
    # All 6 permutations (row0, row1, row2 → cols):
    #   (0,1,2): 9+2+1=12  (0,2,1): 9+0+3=12  (1,0,2): 8+7+1=16
    #   (1,2,0): 8+0+0=8   (2,0,1): 0+7+3=10  (2,1,0): 0+2+0=2
    # Optimum: (1, 0, 2) with total 16.
    got = hungarian_assignment(S3)
    assert got.tolist() == [1, 0, 2]
    assert got.dtype == np.int64
    assert _total(S3, got) == 16.0
    # argmax lets two targets take source 0: not one-to-one.
    assert argmax_assignment(S3).tolist() == [0, 0, 1]


def test_hungarian_rectangular_more_sources():
    # 2 targets × 3 sources: optimum row0→2 (5), row1→0 (4) = 9 vs. e.g. row0→0,row1→2 = 3+1.
    s = np.array([[3.0, 1.0, 5.0], [4.0, 0.0, 4.5]])
    got = hungarian_assignment(s)
    assert got.tolist() == [2, 0]
    assert _total(s, got) == 9.0  # source 1 stays unused


def test_hungarian_rectangular_more_targets():
    # 3 targets × 2 sources: one target is left at -1.
    # Options: t0→0,t1→1 = 1+5=6; t0→0,t2→1 = 1+4=5; t1→0,t2→1 = 6+4=10; t2→0,t1→1 = 2+5=7; ...
    s = np.array([[1.0, 0.0], [6.0, 5.0], [2.0, 4.0]])
    got = hungarian_assignment(s)
    assert got.tolist() == [-1, 0, 1]
    assert _total(s, got) == 10.0


def test_threshold_hungarian_and_argmax():
    s = np.array([[0.9, 0.1], [0.8, 0.2]])
    # Without a threshold row 1 must take source 1 (0.2); with 0.5 it stays unmatched.
    assert hungarian_assignment(s).tolist() == [0, 1]
    assert hungarian_assignment(s, threshold=0.5).tolist() == [0, -1]
    assert argmax_assignment(s, threshold=0.85).tolist() == [0, -1]
    # An entry equal to the threshold is allowed.
    assert argmax_assignment(s, threshold=0.8).tolist() == [0, 0]
    assert hungarian_assignment(s, threshold=1.0).tolist() == [-1, -1]


def test_threshold_hungarian_maximises_allowed_pairs_not_filtered_optimum():
    # Unthresholded optimum: t0→0 (10), t1→1 (-5) = 5, beats t0→1, t1→0 = 1+1 = 2.
    # With threshold 0: (-5) is forbidden; filtering would leave only t0→0 (1 pair),
    # but t0→1, t1→0 uses two allowed pairs.
    s = np.array([[10.0, 1.0], [1.0, -5.0]])
    assert hungarian_assignment(s).tolist() == [0, 1]
    assert hungarian_assignment(s, threshold=0.0).tolist() == [1, 0]


@pytest.mark.parametrize("shape", [(0, 3), (3, 0), (0, 0)])
def test_empty_matrices(shape):
    s = np.zeros(shape)
    for fn in (argmax_assignment, hungarian_assignment):
        got = fn(s)
        assert got.dtype == np.int64
        assert got.tolist() == [-1] * shape[0]


def test_argmax_ties_take_lowest_index():
    assert argmax_assignment(np.array([[1.0, 1.0, 0.0]])).tolist() == [0]


def test_nan_inf_and_shape_errors():
    s = np.array([[np.nan, 1.0], [np.nan, 0.0]])
    for fn in (argmax_assignment, hungarian_assignment):
        with pytest.raises(DataError, match=r"similarity matrix has 2 NaN value\(s\).*matcher produced invalid scores"):
            fn(s)
        with pytest.raises(DataError, match=r"1 infinite value\(s\)"):
            fn(np.array([[np.inf, 1.0]]))
        with pytest.raises(DataError, match=r"must be 2-D \(n_target × n_source\), got shape \(3,\)"):
            fn(np.array([1.0, 2.0, 3.0]))
        with pytest.raises(DataError, match="real numbers"):
            fn(np.array([["a"]]))


@pytest.mark.parametrize("bad", ["0.5", float("nan"), float("inf"), True])
def test_bad_threshold(bad):
    with pytest.raises(ConfigError, match="threshold must be a finite number or null"):
        hungarian_assignment(np.ones((2, 2)), threshold=bad)
    with pytest.raises(ConfigError):
        HungarianAssigner(threshold=bad)
    with pytest.raises(ConfigError):
        ArgmaxAssigner(threshold=bad)


@pytest.mark.parametrize("shape", [(3, 3), (4, 4), (2, 4), (4, 2), (5, 3), (1, 4)])
def test_hungarian_matches_brute_force(shape):
    rng = np.random.default_rng(sum(shape) * 31 + shape[0])
    for _ in range(20):
        s = rng.normal(size=shape)
        got = hungarian_assignment(s)
        matched = got[got != -1]
        assert len(set(matched.tolist())) == len(matched) == min(shape)  # one-to-one, full size
        k, value = _brute_force_value(s)
        assert _total(s, got) == pytest.approx(value)


@pytest.mark.parametrize("shape", [(3, 3), (3, 4), (4, 3)])
def test_hungarian_threshold_matches_brute_force(shape):
    rng = np.random.default_rng(100 + shape[1])
    for _ in range(20):
        s = rng.normal(size=shape)
        got = hungarian_assignment(s, threshold=0.0)
        pairs = [(i, j) for i, j in enumerate(got.tolist()) if j != -1]
        assert all(s[i, j] >= 0.0 for i, j in pairs)
        assert len({j for _, j in pairs}) == len(pairs)
        assert (len(pairs), pytest.approx(_total(s, got))) == _brute_force_value(s, threshold=0.0)


def test_argmax_random_matches_per_row_loop():
    rng = np.random.default_rng(3)
    s = rng.normal(size=(6, 4))
    want = [max(range(4), key=lambda j: s[i, j]) for i in range(6)]
    assert argmax_assignment(s).tolist() == want


def test_assigner_plugins_delegate():
    assert HungarianAssigner().assign(S3).tolist() == [1, 0, 2]
    assert ArgmaxAssigner().assign(S3).tolist() == [0, 0, 1]
    # threshold 7.5 allows only (0,0)=9, (0,1)=8: at most one pair; best total is 9.
    assert HungarianAssigner(threshold=7.5).assign(S3).tolist() == [0, -1, -1]
    assert ArgmaxAssigner(threshold=7.5).assign(S3).tolist() == [0, -1, -1]
    # threshold 6.5 also allows (1,0)=7: two pairs (0→1, 1→0 = 15) beat one (0→0 = 9).
    assert HungarianAssigner(threshold=6.5).assign(S3).tolist() == [1, 0, -1]


# --- assigner.objective=margin (a threshold as the value of leaving a target unmatched) ---

def test_margin_objective_leaves_a_target_unmatched_rather_than_rerouting():
    from objm.method.assignment import hungarian_assignment

    s = np.array([[0.9, 0.55], [0.6, 0.1]])
    # pairs: two allowed pairs beat one, so target 0 is re-routed to its worse source 1 (total 1.15).
    assert hungarian_assignment(s, threshold=0.5).tolist() == [1, 0]
    # margin: {(0,0)} is worth 0.9-0.5 = 0.40 against (0.55-0.5)+(0.6-0.5) = 0.15 for both.
    assert hungarian_assignment(s, threshold=0.5, objective="margin").tolist() == [0, -1]


def test_margin_objective_equals_brute_force_and_plain_hungarian_without_threshold():
    import itertools

    from objm.method.assignment import hungarian_assignment

    rng = np.random.default_rng(3)
    for _ in range(200):
        n_t, n_s = rng.integers(1, 5, size=2)
        s = rng.random((n_t, n_s))
        t = float(rng.random())
        got = hungarian_assignment(s, threshold=t, objective="margin")
        value = sum(s[i, j] - t for i, j in enumerate(got) if j >= 0)
        assert all(s[i, j] >= t for i, j in enumerate(got) if j >= 0)
        assert len({j for j in got if j >= 0}) == sum(1 for j in got if j >= 0)
        # brute force: every partial injective map target -> source over allowed pairs
        best = 0.0
        options = [[-1] + [j for j in range(n_s) if s[i, j] >= t] for i in range(n_t)]
        for combo in itertools.product(*options):
            used = [j for j in combo if j >= 0]
            if len(used) == len(set(used)):
                best = max(best, sum(s[i, j] - t for i, j in enumerate(combo) if j >= 0))
        assert value == pytest.approx(best)
        assert hungarian_assignment(s, objective="margin").tolist() == hungarian_assignment(s).tolist()


def test_unknown_objective_is_a_one_line_error():
    from objm.errors import ConfigError
    from objm.method.assignment import hungarian_assignment

    with pytest.raises(ConfigError, match="unknown assigner objective 'most'.*pairs, margin"):
        hungarian_assignment(np.eye(2), threshold=0.5, objective="most")
