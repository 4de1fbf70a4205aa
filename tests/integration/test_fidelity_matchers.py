"""Issue 12: the matchers and the assignment as the paper states them, by hand-computed cases.

- CLIP-Discrete's "same label = match" (rule=paper) vs objm's earlier Hungarian variant;
- ColourHist over the whole crop (the paper's "all pixels in an image") vs the mask only;
- CLIP-SemFeat-N's label set: the objects present in both scenes vs the target's;
- the argmax read per source (the paper's Fig. 5) and its accuracy;
- segments with no label (a real segmenter's spurious regions) never raise.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import read_jsonl
from objm.method.assignment import SelfAssigningMatcher, SourceAssigner, assign_problem, targets_from_sources
from objm.errors import ConfigError, DataError
from objm.method.metrics import score_problem
from objm.types import Crop, MatchingProblem
from objm_plugins.assigners import ArgmaxAssigner, HungarianAssigner
from objm_plugins.extractors.colour_hist import ColourHistExtractor
from objm_plugins.matchers.clip_discrete import ClipDiscreteMatcher
from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher
from objm_plugins.matchers.colour_hist import ColourHistMatcher

LABELS = ["apple", "bowl", "cup", "dog"]
RED, GREEN, BLUE, WHITE = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)


class FakeClip:
    """Test-only CLIP: each crop's image embedding is chosen by hand (by key); label ``k``'s
    text embedding is the unit vector ``e_k``, so ``C[x, k] = v(x)_k / |v(x)|``."""

    def __init__(self, vectors: dict[str, list[float]]) -> None:
        self.vectors = vectors

    def encode_images(self, crops):
        return np.array([self.vectors[c.key] for c in crops], dtype=np.float32)

    def encode_texts(self, texts):
        return np.eye(len(LABELS), dtype=np.float32)[[LABELS.index(t) for t in texts]]


class LabelPrompts:
    """The label itself as its one prompt (so FakeClip can read it back)."""

    def prompts(self, label):
        return [label]


def crop(key: str, label: str | None, instance: str | None = None) -> Crop:
    return Crop(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), bool), label, instance or key, key)


def matcher(cls, vectors, **kw):
    return cls.from_extractor(FakeClip(vectors), prompts=LabelPrompts(), cache=False, **kw)


# --- 1. CLIP-Discrete ------------------------------------------------------------------------------

# Unit vectors over (apple, bowl, cup, dog): the argmax of each is its predicted label.
DISCRETE = {
    "t0": [0.8, 0.6, 0, 0],  # truly an apple, predicted apple
    "t1": [0.6, 0.8, 0, 0],  # truly a bowl, predicted bowl: no source is predicted bowl
    "t2": [0, 0.6, 0.8, 0],  # truly a cup, predicted cup
    "s0": [0, 0, 1, 0],      # truly a cup, predicted cup
    "s1": [1, 0, 0, 0],      # truly an apple, predicted apple (C_apple = 1.0)
    "s2": [0.8, 0.6, 0, 0],  # truly a bowl, predicted apple (C_apple = 0.8)
}


def discrete_problem() -> MatchingProblem:
    return MatchingProblem(id="d", source=[crop("s0", "cup"), crop("s1", "apple"), crop("s2", "bowl")],
                           target=[crop("t0", "apple"), crop("t1", "bowl"), crop("t2", "cup")], labels=LABELS)


def test_discrete_paper_rule_by_hand_whatever_the_assigner():
    p = discrete_problem()
    m = matcher(ClipDiscreteMatcher, DISCRETE)
    assert m.rule == "paper" and isinstance(m, SelfAssigningMatcher)
    assert m.predicted_labels(p.target, ["apple", "bowl", "cup"]) == ["apple", "bowl", "cup"]
    assert m.predicted_labels(p.source, ["apple", "bowl", "cup"]) == ["cup", "apple", "apple"]
    s = m.similarity(p.source, p.target, p.labels)
    # t0 (apple): sources predicted apple are s1 (C=1.0) and s2 (C=0.8) -> s1, the higher score.
    # t1 (bowl): no source is predicted bowl -> unmatched. t2 (cup) -> s0.
    for assigner in (HungarianAssigner(), ArgmaxAssigner(), ArgmaxAssigner(direction="source")):
        assignment, by_source = assign_problem(m, assigner, s)
        assert assignment.tolist() == [1, -1, 0] and by_source is None
    score = score_problem(p, np.array([1, -1, 0]))
    # t1 has a valid partner (s2 is a bowl), so its -1 counts wrong: 2 of 3.
    assert (score.correct, score.valid, score.per_target) == (2, 3, [True, False, True])
    assert m.stats()["rule"] == "paper" and m.stats()["assignment"].startswith("matcher")


def test_discrete_hungarian_rule_is_the_old_variant_by_hand():
    p = discrete_problem()
    m = matcher(ClipDiscreteMatcher, DISCRETE, rule="hungarian")
    s = m.similarity(p.source, p.target, p.labels)
    assert m.matcher_assignment(s) is None  # the assigner decides
    # Tie-breaks b = ((C_s[j, a_t(i)] + C_t[i, a_s(j)]) / 2 + 1) / 2, scale 1/4:
    # t0-s1: ((1.0 + 0.8)/2 + 1)/2 = 0.95, t0-s2: ((0.8 + 0.8)/2 + 1)/2 = 0.90,
    # t1-s1: ((0.0 + 0.6)/2 + 1)/2 = 0.65, t1-s2: ((0.6 + 0.6)/2 + 1)/2 = 0.80.
    np.testing.assert_allclose(s[0, 1:], [1 + 0.95 / 4, 1 + 0.90 / 4], rtol=1e-6)
    np.testing.assert_allclose(s[1, 1:], [0.65 / 4, 0.80 / 4], rtol=1e-6)
    # Two same-label pairs either way; {t0-s1, t1-s2} has the larger tie-break (1.75 > 1.55).
    assignment, _ = assign_problem(m, HungarianAssigner(), s)
    assert assignment.tolist() == [1, 2, 0]
    assert score_problem(p, assignment).correct == 3


def test_discrete_paper_rule_is_not_one_to_one():
    vectors = {"t0": [1, 0, 0, 0], "t1": [0.9, 0.1, 0, 0], "s0": [0.1, 0.9, 0, 0], "s1": [0.6, 0.4, 0, 0],
               "s2": [0.95, 0.05, 0, 0]}
    p = MatchingProblem(id="n", source=[crop("s0", "bowl"), crop("s1", "apple"), crop("s2", "apple")],
                        target=[crop("t0", "apple"), crop("t1", "bowl")], labels=LABELS)
    m = matcher(ClipDiscreteMatcher, vectors)
    # Both targets are predicted apple; both take the source most like an apple (s2).
    assert m.matcher_assignment(m.similarity(p.source, p.target, p.labels)).tolist() == [2, 2]
    with pytest.raises(ConfigError, match="rule must be 'paper'.*matcher.rule=hungarian"):
        matcher(ClipDiscreteMatcher, vectors, rule="greedy")


# --- 2. ColourHist ---------------------------------------------------------------------------------


def red_on(background) -> Crop:
    """A 4×4 crop: a 2×2 red object (the mask) on 12 background pixels of one colour."""
    image = np.zeros((4, 4, 3), np.uint8)
    image[:] = background
    mask = np.zeros((4, 4), bool)
    mask[1:3, 1:3] = True
    image[mask] = RED
    return Crop(image, mask, "thing", None, f"red_on_{background}")


def test_colour_hist_whole_crop_by_hand_and_mask_only():
    c = red_on(BLUE)
    # HSV (OpenCV uint8): red (0, 255), blue (120, 255). Hue bins of 30 units: red -> 0, blue -> 4;
    # saturation bins of 64: 255 -> 3.
    crop_feat = ColourHistExtractor(hue_bins=6, saturation_bins=4).encode_images([c])[0]
    np.testing.assert_allclose(crop_feat, [4 / 16, 0, 0, 0, 12 / 16, 0, 0, 0, 0, 1])
    mask_feat = ColourHistExtractor(hue_bins=6, saturation_bins=4, pixels="mask").encode_images([c])[0]
    np.testing.assert_allclose(mask_feat, [1, 0, 0, 0, 0, 0, 0, 0, 0, 1])
    # A white background: hue 0 (bin 0, with red), saturation 0 (bin 0).
    white = ColourHistExtractor(hue_bins=6, saturation_bins=4).encode_images([red_on(WHITE)])[0]
    np.testing.assert_allclose(white, [1, 0, 0, 0, 0, 0, 12 / 16, 0, 0, 4 / 16])


def test_colour_hist_matcher_sees_the_background_by_default():
    a, b = red_on(BLUE), red_on(GREEN)  # green: H=60 -> bin 2
    # Whole crop: hue (4, 0, 0, 0, 12, 0)/16 vs (4, 0, 12, 0, 0, 0)/16, saturation (0, 0, 0, 1) both:
    # dot = 16/256 + 1, |.|² = 160/256 + 1, cosine = (17/16) / (26/16) = 17/26.
    s = ColourHistMatcher(hue_bins=6, saturation_bins=4).similarity([b], [a], [])
    np.testing.assert_allclose(s, [[17 / 26]], rtol=1e-6)
    m = ColourHistMatcher(hue_bins=6, saturation_bins=4, pixels="mask")
    np.testing.assert_allclose(m.similarity([b], [a], []), [[1.0]], rtol=1e-6)  # same object colour
    assert ColourHistMatcher().stats() == {"pixels": "crop"} and m.stats() == {"pixels": "mask"}


# --- 3. CLIP-SemFeat-N's label set -----------------------------------------------------------------

SEMFEAT = {"t0": [0.8, 0.6, 0, 0], "t1": [0.6, 0.8, 0, 0], "s0": [1, 0, 0, 0], "s1": [0, 0, 0.6, 0.8]}


def semfeat_problem() -> MatchingProblem:
    # The bowl (t1) is in the goal only; the cup (s1) in the current scene only.
    return MatchingProblem(id="y", source=[crop("s0", "apple"), crop("s1", "cup")],
                           target=[crop("t0", "apple"), crop("t1", "bowl")], labels=LABELS)


@pytest.mark.parametrize("present, want", [
    # target: Y = (apple, bowl): C_t = [[.8, .6], [.6, .8]], C_s = [[1, 0], [0, 0]] (s1 has no apple/bowl).
    ("target", [[0.8, 0.0], [0.6, 0.0]]),
    # both: Y = (apple): C_t = [[.8], [.6]], C_s = [[1], [0]].
    ("both", [[0.8, 0.0], [0.6, 0.0]]),
])
def test_semfeat_label_sets_by_hand(present, want):
    p = semfeat_problem()
    m = matcher(ClipSemFeatMatcher, SEMFEAT, present=present)
    np.testing.assert_allclose(m.similarity(p.source, p.target, p.labels), want, atol=1e-6)


def test_semfeat_target_and_both_differ_by_hand():
    vectors = dict(SEMFEAT, s1=[0, 0.6, 0.8, 0])  # the cup looks a little like a bowl
    p = semfeat_problem()
    m_t, m_b = (matcher(ClipSemFeatMatcher, vectors, present=x) for x in ("target", "both"))
    assert m_t.problem_labels(p.target, p.labels, p.source) == ["apple", "bowl"]
    assert m_b.problem_labels(p.target, p.labels, p.source) == ["apple"]
    # target: C_s = [[1, 0], [0, .6]] -> S = [[.8, .36], [.6, .48]]; both: C_s = [[1], [0]] -> [[.8, 0], [.6, 0]].
    s_t = m_t.similarity(p.source, p.target, p.labels)
    s_b = m_b.similarity(p.source, p.target, p.labels)
    np.testing.assert_allclose(s_t, [[0.8, 0.36], [0.6, 0.48]], atol=1e-6)
    np.testing.assert_allclose(s_b, [[0.8, 0.0], [0.6, 0.0]], atol=1e-6)
    # The batched path agrees, for both choices.
    for m, want in ((m_t, s_t), (m_b, s_b)):
        m.prepare([*p.source, *p.target])
        np.testing.assert_allclose(m.similarity_many([p])[0], want, atol=1e-6)
    assert m_t.stats()["label_set"] == "present/target" and m_b.stats()["label_set"] == "present/both"


# --- 4. the argmax read per source -----------------------------------------------------------------


def test_argmax_per_source_and_its_accuracy_by_hand():
    s = np.array([[0.9, 0.8, 0.5, 0.1],
                  [0.2, 0.3, 0.4, 0.7]])
    p = MatchingProblem(id="a", source=[crop("s0", "apple"), crop("s1", "apple"), crop("s2", "bowl"),
                                        crop("s3", "cup")],
                        target=[crop("t0", "apple"), crop("t1", "bowl")], labels=LABELS)
    per_target = ArgmaxAssigner()
    per_source = ArgmaxAssigner(direction="source")
    assert isinstance(per_source, SourceAssigner) and not isinstance(HungarianAssigner(), SourceAssigner)
    assert per_target.assign(s).tolist() == [0, 3]
    # Columns: s0 -> t0 (.9), s1 -> t0 (.8), s2 -> t0 (.5 > .4), s3 -> t1 (.7): t0 gets three sources.
    assert per_source.assign_sources(s).tolist() == [0, 0, 0, 1]
    # The (n_target,) view: t0 -> the best of s0, s1, s2 (s0); t1 -> s3.
    assert per_source.assign(s).tolist() == [0, 3]
    assignment, by_source = assign_problem(None, per_source, s)
    assert assignment.tolist() == [0, 3] and by_source.tolist() == [0, 0, 0, 1]
    score = score_problem(p, assignment, source_assignment=by_source)
    # Per source: s0 ✓, s1 ✓ (apple -> apple), s2 ✗ (a bowl sent to the apple), s3 not valid (no cup goal).
    assert (score.correct, score.valid) == (2, 3)
    assert score.per_source == [True, True, False, None] and score.source_assignment == [0, 0, 0, 1]
    assert score.per_target == [True, False]  # the target view, for plots
    # Per target: t0 -> s0 ✓, t1 -> s3 ✗ (a cup): 1 of 2.
    assert (score_problem(p, per_target.assign(s)).correct, score_problem(p, per_target.assign(s)).valid) == (1, 2)


def test_argmax_per_source_threshold_and_errors():
    s = np.array([[0.9, 0.1], [0.2, 0.3]])
    assert ArgmaxAssigner(threshold=0.5, direction="source").assign_sources(s).tolist() == [0, -1]
    assert targets_from_sources(s, np.array([0, -1])).tolist() == [0, -1]
    with pytest.raises(ConfigError, match="assigner.direction must be 'target'.*'source'"):
        ArgmaxAssigner(direction="both")
    p = MatchingProblem(id="e", source=[crop("s0", "a")], target=[crop("t0", "a")], labels=["a"])
    with pytest.raises(DataError, match=r"source_assignment value\(s\) \[1\] out of range; expected a target index"):
        score_problem(p, np.array([0]), source_assignment=np.array([1]))


@pytest.mark.usefixtures("isolated_caches")
def test_run_scores_sources_with_direction_source(cli, toy_plugins, tmp_path):
    code, _, err = cli("run", "matcher=random", "assigner=argmax", "assigner.direction=source", "dataset=toy",
                       "n_way=4", "n_problems=4", f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 0, err
    records = read_jsonl(tmp_path / "run" / "problems.jsonl")
    correct = valid = 0
    for r in records:
        # Recomputed here: a source is valid if its label is among the targets', correct if its choice has it.
        for lab, t in zip(r["source_labels"], r["source_assignment"]):
            if lab in r["target_labels"]:
                valid += 1
                correct += int(t >= 0 and r["target_labels"][t] == lab)
        assert r["source_correct"] is not None and len(r["source_assignment"]) == len(r["source"])
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert (results["metrics"]["correct"], results["metrics"]["valid"]) == (correct, valid) and valid == 16


# --- 8. unlabelled segments ------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [ClipSemFeatMatcher, ClipDiscreteMatcher])
@pytest.mark.parametrize("present", ["both", "target"])
def test_an_unlabelled_goal_segment_takes_part_and_never_raises(cls, present):
    vectors = dict(DISCRETE, u=[0, 0, 0, 1.0])
    p = discrete_problem()
    target = [*p.target, crop("u", None, "spurious:goal/3")]
    m = matcher(cls, vectors, present=present)
    s = m.similarity(p.source, target, p.labels)
    assert s.shape == (4, 3) and np.isfinite(s).all()
    assignment, _ = assign_problem(m, HungarianAssigner(), s)
    score = score_problem(MatchingProblem(id="u", source=p.source, target=target, labels=LABELS), assignment)
    assert score.per_target[3] is None and score.valid == 3  # the spurious segment is never counted
    m.prepare([*p.source, *target])
    np.testing.assert_allclose(m.similarity_many([MatchingProblem(id="u", source=p.source, target=target,
                                                                  labels=LABELS)])[0], s, atol=1e-6)
    # Only unlabelled goal segments: the K labels are used (a count in matcher_stats), still no error.
    only = m.similarity(p.source, [crop("u", None)], p.labels)
    assert only.shape == (1, 3) and m.stats()["label_set_fallbacks"] >= 1
    # ... and with no label anywhere, one line that says so (never a silently flat S).
    with pytest.raises(DataError, match="no label is known for target crop 'u'.*matcher.labels=all"):
        m.similarity(p.source, [crop("u", None)], [])


def test_episode_records_unlabelled_segments():
    from objm_robots.episode import unlabelled_segments

    assert unlabelled_segments([crop("g0", "cup"), crop("g1", None)], [crop("c0", None), crop("c1", "cup")]) == \
        {"goal": [1], "current": [0]}


@pytest.mark.parametrize("cls", [ClipSemFeatMatcher, ClipDiscreteMatcher])
def test_problems_with_no_crops_on_a_side_give_empty_matrices(cls):
    m = matcher(cls, DISCRETE)
    empty = MatchingProblem(id="e", source=[], target=[], labels=LABELS)
    one_side = MatchingProblem(id="o", source=[crop("s0", "cup")], target=[], labels=LABELS)
    m.prepare([crop("s0", "cup")])
    assert [s.shape for s in m.similarity_many([empty, one_side])] == [(0, 0), (0, 1)]
    m.prepare([])
    assert m.similarity_many([empty])[0].shape == (0, 0) and m.stats()["label_set_fallbacks"] == 0


class HashClip:
    """Test-only CLIP for any crop and any label: mean colour through a fixed projection; a
    pseudo-random vector per text."""

    def __init__(self) -> None:
        self.proj = np.random.default_rng(0).normal(size=(3, 8))

    def encode_images(self, crops):
        return np.array([c.image.reshape(-1, 3).mean(0) / 255 @ self.proj + 0.01 for c in crops], dtype=np.float32)

    def encode_texts(self, texts):
        import hashlib

        return np.array([np.random.default_rng(int(hashlib.sha256(t.encode()).hexdigest()[:8], 16)).normal(size=8)
                         for t in texts], dtype=np.float32)


@pytest.mark.slow
@pytest.mark.parametrize("cls", [ClipSemFeatMatcher, ClipDiscreteMatcher])
def test_an_episode_with_a_spurious_goal_segment_is_matched_and_recorded(cls):
    from objm_plugins.segmenters.sim_ground_truth import SimGroundTruthSegmenter
    from objm_robots.episode import run_episode
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    class SpuriousFirst(SimGroundTruthSegmenter):
        """The goal image (the first call) gets one extra segment: a patch of the image corner."""

        calls = 0

        def masks(self, rgb, depth=None, camera=None, **kw):
            out = super().masks(rgb, depth, camera, **kw)
            SpuriousFirst.calls += 1
            if SpuriousFirst.calls == 1:
                extra = np.zeros(rgb.shape[:2], bool)
                extra[:12, :12] = True
                out.append(extra)
            return out

    env = PandaEnv(image_size=(240, 180), shadows=False)
    try:
        record, _ = run_episode(env, RearrangeTask(n_objects=3), SpuriousFirst(),
                                cls.from_extractor(HashClip(), cache=False), HungarianAssigner(), seed=0, index=0)
    finally:
        env.close()
    assert record["matching"]["error"] is None  # it used to raise, and the episode scored 0
    assert record["unlabelled_segments"] == {"goal": [3], "current": []}
    assert record["segments"]["spurious"] == 1 and record["matching"]["valid"] == 3
