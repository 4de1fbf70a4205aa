"""Built-in plugins that need no weights: colour histograms, RandomGuess, the
ground-truth oracle, assigners, template prompts, and their config files."""

from __future__ import annotations

import hashlib
import inspect
import itertools
from collections import Counter
from importlib.metadata import entry_points
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from objm.method.cropping import crop_from_mask
from objm.errors import ConfigError, DataError
from objm.method.metrics import AccuracyAccumulator, score_problem
from objm.types import Crop, MatchingProblem
from objm_plugins.assigners import ArgmaxAssigner, HungarianAssigner
from objm_plugins.extractors.colour_hist import ColourHistExtractor
from objm_plugins.matchers.colour_hist import ColourHistMatcher
from objm_plugins.matchers.ground_truth import GroundTruthMatcher
from objm_plugins.matchers.random_guess import RandomGuessMatcher, key_hash
from objm_plugins.prompts.template import TemplatePrompts, clean_label

ROOT = Path(__file__).resolve().parents[2]
RED, GREEN, BLUE, WHITE = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)


def solid_object(key, colour, background, size=8, label=None, instance=None):
    """A square object of one colour in the middle of a background of another."""
    image = np.zeros((size, size, 3), dtype=np.uint8)
    image[:] = background
    mask = np.zeros((size, size), dtype=bool)
    mask[2:6, 2:6] = True
    image[mask] = colour
    return crop_from_mask(image, mask, key=key, label=label, instance=instance, padding=0.5)


def tag(key, label=None, instance=None):
    return Crop(np.zeros((1, 1, 3), np.uint8), np.ones((1, 1), bool), label, instance, key)


# --------------------------------------------------------------------------- colour hist


def test_red_object_on_blue_background_puts_all_hue_mass_in_red_bin():
    crop = solid_object("red", RED, BLUE)
    assert (~crop.mask).any()  # the padded box does hold blue background pixels
    feat = ColourHistExtractor(hue_bins=30, saturation_bins=32, pixels="mask").encode_images([crop])
    assert feat.shape == (1, 62) and feat.dtype == np.float32
    hue, sat = feat[0, :30], feat[0, 30:]
    # Red: OpenCV H=0 → bin 0. Blue would be H=120 → bin 120*30//180 = 20: must stay empty.
    assert hue[0] == 1.0 and hue.sum() == 1.0 and hue[20] == 0.0
    # Pure colours have S=255 → bin 255*32//256 = 31.
    assert sat[31] == 1.0 and sat.sum() == 1.0


def test_histogram_values_by_hand():
    # Object: 2 red, 1 green, 1 white pixel; background (never counted): blue.
    image = np.array([[RED, RED, BLUE], [GREEN, WHITE, BLUE]], dtype=np.uint8)
    mask = np.array([[True, True, False], [True, True, False]])
    crop = Crop(image, mask, None, None, "hand")
    feat = ColourHistExtractor(hue_bins=6, saturation_bins=4, pixels="mask").encode_images([crop])[0]
    # HSV (OpenCV uint8): red (0, 255), green (60, 255), white (0, 0), blue (120, 255).
    # Hue bins of 30 units: red, white → 0; green → 2; (blue → 4, masked out).
    np.testing.assert_allclose(feat[:6], [0.75, 0, 0.25, 0, 0, 0])
    # Saturation bins of 64 units: 255 → 3 (three pixels), 0 → 0 (white).
    np.testing.assert_allclose(feat[6:], [0.25, 0, 0, 0.75])


@pytest.mark.parametrize("pixels", ["crop", "mask"])
def test_histogram_matches_cv2_calchist_on_random_image(pixels):
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(20, 24, 3), dtype=np.uint8)
    mask = rng.random((20, 24)) < 0.4
    crop = Crop(image, mask, None, None, "rand")
    feat = ColourHistExtractor(hue_bins=30, saturation_bins=32, pixels=pixels).encode_images([crop])[0]
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    m8 = mask.astype(np.uint8) if pixels == "mask" else None
    hue = cv2.calcHist([hsv], [0], m8, [30], [0, 180]).ravel()
    sat = cv2.calcHist([hsv], [1], m8, [32], [0, 256]).ravel()
    np.testing.assert_allclose(feat, np.concatenate([hue / hue.sum(), sat / sat.sum()]), rtol=1e-6)


def test_empty_mask_names_the_crop():
    crop = Crop(np.zeros((3, 3, 3), np.uint8), np.zeros((3, 3), bool), "cup", None, "lvis:ann/42")
    with pytest.raises(DataError, match=r"crop 'lvis:ann/42': empty mask"):
        ColourHistExtractor(pixels="mask").encode_images([crop])
    # The paper's whole-crop histogram needs no mask: 9 black pixels, H=S=0.
    feat = ColourHistExtractor(hue_bins=2, saturation_bins=2).encode_images([crop])[0]
    np.testing.assert_array_equal(feat, [1, 0, 1, 0])
    with pytest.raises(ConfigError, match="pixels must be 'crop'.*'mask'"):
        ColourHistExtractor(pixels="object")


def test_no_crops_gives_empty_features():
    assert ColourHistExtractor().encode_images([]).shape == (0, 62)


@pytest.mark.parametrize("kwargs", [{"hue_bins": 0}, {"hue_bins": 181}, {"saturation_bins": 2.5}, {"hue_bins": True}])
def test_bad_bins(kwargs):
    with pytest.raises(ConfigError, match="must be an integer"):
        ColourHistExtractor(**kwargs)


def test_colour_hist_matcher_cosine_by_hand():
    red_on_blue = solid_object("a", RED, BLUE)
    red_on_green = solid_object("b", RED, GREEN)
    blue_on_red = solid_object("c", BLUE, RED)
    s = ColourHistMatcher(pixels="mask").similarity([red_on_green, blue_on_red], [red_on_blue], labels=[])
    # Same object colour, different background: identical histograms → 1.
    # Red vs blue object: hue parts disjoint, saturation parts equal (bin 31):
    # (e_0 + e_sat31) · (e_20 + e_sat31) / (√2 √2) = 1/2.
    assert s.shape == (1, 2)
    np.testing.assert_allclose(s, [[1.0, 0.5]], atol=1e-6)


# --------------------------------------------------------------------------- random guess


def keyed(prefix, n):
    return [tag(f"{prefix}/{i}") for i in range(n)]


@pytest.mark.parametrize("n_t, n_s", [(3, 3), (5, 5), (2, 4), (4, 2), (1, 1), (0, 3), (3, 0)])
def test_random_is_one_to_one_under_both_assigners(n_t, n_s):
    m = RandomGuessMatcher(seed=3)
    for p in range(20):
        s = m.similarity(keyed(f"p{p}/s", n_s), keyed(f"p{p}/t", n_t), labels=[])
        assert s.shape == (n_t, n_s) and s.dtype == np.float32
        hung = HungarianAssigner().assign(s)
        arg = ArgmaxAssigner().assign(s)
        matched = hung[hung != -1]
        assert len(matched) == min(n_t, n_s) and len(set(matched.tolist())) == len(matched)
        # Argmax agrees on every paired target; only unpaired ones (n_t > n_s) differ.
        paired = hung != -1
        assert (arg[paired] == hung[paired]).all()
        if n_t <= n_s:
            assert (arg == hung).all()


def test_random_is_reproducible_from_seed_and_keys():
    src, tgt = keyed("s", 4), keyed("t", 4)
    a = RandomGuessMatcher(seed=5).similarity(src, tgt, [])
    b = RandomGuessMatcher(seed=5).similarity(src, tgt, [])
    np.testing.assert_array_equal(a, b)
    # Calling again (as a resumed run would, after other problems) changes nothing.
    m = RandomGuessMatcher(seed=5)
    m.similarity(keyed("other", 3), keyed("x", 3), [])
    np.testing.assert_array_equal(m.similarity(src, tgt, []), a)
    assert not np.array_equal(RandomGuessMatcher(seed=6).similarity(src, tgt, []), a)
    assert not np.array_equal(RandomGuessMatcher(seed=5).similarity(keyed("s2", 4), tgt, []), a)
    # Swapping source and target keys is a different problem.
    assert not np.array_equal(RandomGuessMatcher(seed=5).similarity(tgt, src, []), a)


def test_key_hash_is_stable():
    # blake2b-32 of the UTF-8 key, little-endian: fixed across processes and machines.
    assert key_hash("lvis:ann/1") == key_hash("lvis:ann/1")
    assert 0 <= key_hash("x") < 2**32
    want = int.from_bytes(hashlib.blake2b(b"sim:scene/0/obj/1", digest_size=4).digest(), "little")
    assert key_hash("sim:scene/0/obj/1") == want


def test_random_permutations_are_uniform():
    m = RandomGuessMatcher(seed=0)
    n_problems = 1200
    counts = Counter()
    for p in range(n_problems):
        s = m.similarity(keyed(f"p{p}/s", 3), keyed(f"p{p}/t", 3), [])
        counts[tuple(HungarianAssigner().assign(s).tolist())] += 1
    assert set(counts) == set(itertools.permutations(range(3)))
    expected = n_problems / 6
    chi2 = sum((c - expected) ** 2 / expected for c in counts.values())
    # 5 degrees of freedom: P(chi2 > 20.5) = 0.001 for a uniform draw (deterministic seeds here).
    assert chi2 < 20.5, counts


@pytest.mark.parametrize("assigner", [HungarianAssigner(), ArgmaxAssigner()])
def test_random_expected_accuracy_is_one_over_n(assigner):
    n, n_problems = 5, 1000
    m = RandomGuessMatcher(seed=1)
    acc = AccuracyAccumulator()
    labels = [f"c{i}" for i in range(n)]
    for p in range(n_problems):
        src = [tag(f"p{p}/s{i}", labels[i]) for i in range(n)]
        tgt = [tag(f"p{p}/t{i}", labels[(i + p) % n]) for i in range(n)]
        prob = MatchingProblem(id=f"p{p}", source=src, target=tgt, labels=labels)
        acc.add(score_problem(prob, assigner.assign(m.similarity(src, tgt, labels))))
    # Expected 1 fixed point per problem: 1/N. Std of the mean ≈ 1/sqrt(5000) ≈ 0.0045 → 6σ bound.
    assert acc.valid == n * n_problems
    assert abs(acc.accuracy - 1 / n) < 0.03


def test_random_bad_seed():
    with pytest.raises(ConfigError, match="seed must be a non-negative integer"):
        RandomGuessMatcher(seed=-1)
    with pytest.raises(ConfigError):
        RandomGuessMatcher(seed="0")


# --------------------------------------------------------------------------- ground truth


def _accuracy(matcher, problem, assigner=None):
    s = matcher.similarity(problem.source, problem.target, problem.labels)
    score = score_problem(problem, (assigner or HungarianAssigner()).assign(s))
    return score.correct, score.valid


def test_ground_truth_same_instance_with_duplicate_labels():
    src = [tag("s0", "cup", "c1"), tag("s1", "cup", "c2"), tag("s2", "bowl", "b1")]
    tgt = [tag("t0", "cup", "c2"), tag("t1", "bowl", "b1"), tag("t2", "cup", "c1")]
    prob = MatchingProblem("same", src, tgt, ["cup", "bowl"], match_by="instance")
    s = GroundTruthMatcher().similarity(src, tgt, [])
    # auto: 1 (same instance) + 0.5 (same label).
    np.testing.assert_allclose(s, [[0.5, 1.5, 0], [0, 0, 1.5], [1.5, 0.5, 0]])
    for by in ("auto", "instance"):
        assert _accuracy(GroundTruthMatcher(by=by), prob) == (3, 3)
    assert _accuracy(GroundTruthMatcher(), prob, ArgmaxAssigner()) == (3, 3)


def test_ground_truth_cross_instance_with_duplicate_labels():
    src = [tag("s0", "cup", "c1"), tag("s1", "cup", "c2"), tag("s2", "bowl", "b1"), tag("s3", "fork", "f1")]
    tgt = [tag("t0", "cup", "c7"), tag("t1", "bowl", "b5"), tag("t2", "cup", "c8")]
    prob = MatchingProblem("cross", src, tgt, ["cup", "bowl", "fork"], match_by="label")
    for by in ("auto", "label"):
        assert _accuracy(GroundTruthMatcher(by=by), prob) == (3, 3)
    # Without instances at all, auto still matches by label.
    src_n = [tag(c.key, c.label) for c in src]
    tgt_n = [tag(c.key, c.label) for c in tgt]
    prob_n = MatchingProblem("cross-n", src_n, tgt_n, prob.labels)
    assert _accuracy(GroundTruthMatcher(), prob_n) == (3, 3)


def test_ground_truth_errors():
    with pytest.raises(ConfigError, match="by must be one of auto, instance, label, got 'class'"):
        GroundTruthMatcher(by="class")
    with pytest.raises(DataError, match="source crop 'lvis:ann/7' has no instance"):
        GroundTruthMatcher(by="instance").similarity([tag("lvis:ann/7", "cup")], [tag("t", "cup", "i")], [])
    with pytest.raises(DataError, match="target crop 't' has no label"):
        GroundTruthMatcher(by="label").similarity([tag("s", "cup")], [tag("t", None, "i")], [])
    with pytest.raises(DataError, match="target crop 't' has neither a label nor an instance"):
        GroundTruthMatcher().similarity([tag("s", "cup")], [tag("t")], [])


# --------------------------------------------------------------------------- prompts


@pytest.mark.parametrize(
    "name, want",
    [
        ("bow_(weapon)", "bow"),
        ("teddy_bear", "teddy bear"),
        ("cap_(headwear)", "cap"),
        ("  hot   dog ", "hot dog"),
        ("ice_pop__(frozen)", "ice pop"),
        ("Mug", "Mug"),
        ("(misc)", "(misc)"),
        ("salad_plate", "salad plate"),
    ],
)
def test_clean_label(name, want):
    assert clean_label(name) == want


def test_clean_label_empty():
    with pytest.raises(DataError, match="empty after cleaning"):
        clean_label(" _ ")


def test_template_prompts():
    assert TemplatePrompts().prompts("bow_(weapon)") == ["A picture of a bow"]
    assert TemplatePrompts(template="a photo of the {}.").prompts("teddy_bear") == ["a photo of the teddy bear."]
    assert TemplatePrompts(clean_labels=False).prompts("teddy_bear") == ["A picture of a teddy_bear"]
    assert TemplatePrompts(template="{{literal}} {}").prompts("cup") == ["{literal} cup"]


@pytest.mark.parametrize("template", ["A picture of a", "{} and {}", "a {0}", "a {label}", "bad {"])
def test_template_needs_exactly_one_placeholder(template):
    with pytest.raises(ConfigError, match="template"):
        TemplatePrompts(template=template)


# --------------------------------------------------------------------------- configs


CONFIGS = {
    "matchers": ["matcher/colour_hist.yaml", "matcher/random.yaml", "matcher/ground_truth.yaml"],
    "assigners": ["assigner/hungarian.yaml", "assigner/argmax.yaml"],
    "extractors": ["extractor/colour_hist.yaml"],
    "prompts": ["prompts/template.yaml"],
}


@pytest.mark.parametrize("group, rel", [(g, r) for g, rels in CONFIGS.items() for r in rels])
def test_config_files_match_entry_points_and_constructors(group, rel):
    path = ROOT / "conf" / rel
    text = path.read_text()
    from omegaconf import OmegaConf

    from objm.config.compose import option_config

    # The composed option, as a run sees it (a defaults list may pull shared keys in).
    data = OmegaConf.to_container(option_config(path.parent.name, path.stem), resolve=False)
    assert list(data)[0] == "_name_" and data["_name_"] == path.stem
    eps = {ep.name: ep for ep in entry_points(group=f"objm.{group}")}
    cls = eps[path.stem].load()
    kwargs = {k: v for k, v in data.items() if not k.startswith("_")}
    params = inspect.signature(cls).parameters
    assert set(kwargs) == {p for p in params}, "every constructor keyword has a config line"
    for line in text.splitlines():
        if line and not line.startswith(("_name_", "#")):
            assert " # " in line, f"{rel}: no comment on {line!r}"
    # Interpolated knobs (random's seed: ${seed}) are resolved by Hydra; elsewhere
    # the YAML repeats the constructor default, so a plugin without YAML behaves alike.
    kwargs = {k: (0 if v == "${seed}" else fidelity_fallback(v)) for k, v in kwargs.items()}
    for k, v in kwargs.items():
        assert v == params[k].default, f"{rel}: {k} differs from the constructor default"
    cls(**kwargs)


def fidelity_fallback(value):
    """``${oc.select:fidelity.KEY,DEFAULT}`` (a paper choice from base.yaml): DEFAULT, equal to base.yaml's."""
    import re

    m = re.fullmatch(r"\$\{oc\.select:fidelity\.(\w+),(\w+)\}", str(value))
    if m is None:
        return value
    base = yaml.safe_load((ROOT / "conf" / "base.yaml").read_text())
    assert base["fidelity"][m.group(1)] == m.group(2)
    return m.group(2)


def test_random_config_uses_top_level_seed():
    data = yaml.safe_load((ROOT / "conf" / "matcher" / "random.yaml").read_text())
    assert data["seed"] == "${seed}"
