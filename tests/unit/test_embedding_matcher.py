"""The embedding-matcher base in the core: what a third party subclasses (README, "Writing a plugin")."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from objm import protocols as P
from objm.embedding.matcher import EmbeddingMatcher, build_extractor
from objm.method.similarity import visual_similarity
from objm.types import MatchingProblem
from tiny_models import COLOURS, make_crop


class HueMatcher(EmbeddingMatcher):
    """The README's example, verbatim."""

    def __init__(self, hue_bins: int = 16, cache: bool = True) -> None:
        super().__init__(build_extractor("colour_hist", {"hue_bins": hue_bins}, {}), cache=cache)

    def similarity(self, source, target, labels):
        return visual_similarity(self.features(source), self.features(target))


def _crops(prefix: str, seed: int) -> list:
    return [make_crop(label, f"{prefix}{i}", seed=seed + i) for i, label in enumerate(list(COLOURS)[:3])]


def test_the_plugins_name_is_the_cores_class():
    from objm_plugins.matchers import clip_semfeat, visual

    assert visual.EmbeddingMatcher is EmbeddingMatcher and visual.build_extractor is build_extractor
    assert issubclass(visual.VisualMatcher, EmbeddingMatcher) and issubclass(clip_semfeat.ClipSemFeatMatcher,
                                                                           EmbeddingMatcher)


def test_a_subclass_scores_cosines_of_its_extractors_features(tmp_path, monkeypatch):
    from objm_plugins.extractors.colour_hist import ColourHistExtractor

    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path))
    source, target = _crops("s", 1), _crops("t", 10)
    matcher = HueMatcher()
    matcher.prepare([*source, *target])
    got = matcher.similarity(source, target, list(COLOURS))
    # Independently: the extractor's raw features, normalised by hand, S = v_t v_sᵀ.
    ext = ColourHistExtractor(hue_bins=16)
    v_s, v_t = (np.asarray(ext.encode_images(c), dtype=np.float64) for c in (source, target))
    v_s /= np.linalg.norm(v_s, axis=1, keepdims=True)
    v_t /= np.linalg.norm(v_t, axis=1, keepdims=True)
    np.testing.assert_allclose(got, v_t @ v_s.T, rtol=1e-5, atol=1e-6)
    (many,) = matcher.similarity_many([MatchingProblem("p0", source, target, list(COLOURS))])
    np.testing.assert_allclose(many, got, rtol=1e-5, atol=1e-6)
    assert matcher.stats()["crops_embedded"] == 6 and matcher.weights_identity is None
    # A second matcher with the same settings is served from the on-disk cache.
    again = HueMatcher()
    np.testing.assert_allclose(again.similarity(source, target, []), got, rtol=1e-6)
    assert again.stats()["crops_embedded"] == 0 and again.stats()["cache_hits"] == 6


def test_the_base_gives_a_subclass_its_capabilities():
    matcher = HueMatcher(cache=False)
    got = {p.__name__ for p in (P.Matcher, P.PreparingMatcher, P.BatchingMatcher, P.ReportsStats, P.ModelBacked,
                                P.SemanticMatcher, P.PromptedMatcher, P.SelfAssigningMatcher) if isinstance(matcher, p)}
    assert got == {"Matcher", "PreparingMatcher", "BatchingMatcher", "ReportsStats", "ModelBacked"}


class _Signed:
    signature = {"model": "m", "weights": "w"}
    weights_identity = "w-1"
    load_seconds = 1.25

    def encode_images(self, crops):
        return np.ones((len(crops), 2))


class _Plain:
    def __init__(self) -> None:
        self.bins = 4

    def encode_images(self, crops):
        return np.ones((len(crops), 2))


def test_optional_extractor_capabilities_are_asked_not_probed():
    signed = EmbeddingMatcher(_Signed())
    assert signed._images.cache.signature == _Signed.signature
    assert signed.weights_identity == "w-1" and signed.stats()["model_load_s"] == 1.25
    plain = EmbeddingMatcher(_Plain())
    assert plain._images.cache.signature == {"extractor": f"{__name__}._Plain", "settings": {"bins": 4}}
    assert plain.weights_identity is None and plain.stats()["model_load_s"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("module,heavy", [
    ("objm.protocols", ("scipy", "torch", "numpy", "objm_plugins")),
    ("objm.capabilities", ("scipy", "torch", "numpy", "objm_plugins")),
    ("objm.embedding.matcher", ("scipy", "torch", "objm_plugins")),
])
def test_core_modules_stay_light(module, heavy):
    # numpy may come with the objm package itself (objm.types); never from protocols.py.
    code = (f"import sys, objm; before = set(sys.modules); import {module}; "
            f"print(sorted(m for m in {heavy!r} if m in sys.modules and m not in before))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
