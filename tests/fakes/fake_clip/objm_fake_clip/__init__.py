"""Test-only CLIP stand-in whose embeddings the test chooses, and two matchers on it.

Installed by tests of the open-vocabulary modes and the fused matcher (a local fixture copies
this folder — the package and its ``objm_fake_clip-1.0.dist-info``, entry points ``fake_clip`` in
``objm.extractors``, ``fake_visual`` and ``fake_semfeat`` in ``objm.matchers`` — into the test's
tmp folder and puts it on ``sys.path``).

- :class:`FakeClipExtractor`: ``encode_images`` returns ``IMAGES[crop.key]`` and ``encode_texts``
  ``TEXTS[text]`` (a test fills the two tables; anything else gets a fixed vector derived from its
  key or text); each instance counts its calls and items. Its ``signature`` hashes the tables, so
  changed embeddings never meet cached ones.
- :class:`FakeVisualMatcher`: ``S = v_t v_sᵀ`` on it (an :class:`~objm.embedding.matcher.EmbeddingMatcher`).
- :class:`FakeSemFeatMatcher`: CLIP-SemFeat on it (every ``labels`` mode; prompts "{}", the label itself).
"""

import hashlib
import json

import numpy as np

from objm.embedding.matcher import EmbeddingMatcher
from objm.method.similarity import visual_similarity
from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

#: crop key -> image embedding; text -> text embedding (set by tests).
IMAGES: dict = {}
TEXTS: dict = {}
DIM = 4


def _derived(text, dim):
    seed = int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")
    return np.random.default_rng(seed).normal(size=dim)


class FakeClipExtractor:
    """Image and text embeddings from the module's tables (see the module docstring)."""

    def __init__(self, dim: int = DIM):
        self.dim = dim
        self.image_calls = self.images_encoded = self.text_calls = self.texts_encoded = 0

    @property
    def signature(self):
        tables = json.dumps([sorted((k, list(map(float, v))) for k, v in IMAGES.items()),
                             sorted((k, list(map(float, v))) for k, v in TEXTS.items())])
        return {"extractor": "fake_clip", "dim": self.dim, "tables": hashlib.sha256(tables.encode()).hexdigest()}

    def encode_images(self, crops):
        self.image_calls += 1
        self.images_encoded += len(crops)
        return np.array([IMAGES.get(c.key, _derived(c.key, self.dim)) for c in crops], dtype=np.float32)

    def encode_texts(self, texts):
        self.text_calls += 1
        self.texts_encoded += len(texts)
        return np.array([TEXTS.get(t, _derived(t, self.dim)) for t in texts], dtype=np.float32)


class FakeVisualMatcher(EmbeddingMatcher):
    """Cosine of the fake image embeddings."""

    def __init__(self, cache: bool = True):
        super().__init__(FakeClipExtractor(), cache=cache)

    def similarity(self, source, target, labels):
        return visual_similarity(self.features(source), self.features(target))


class FakeSemFeatMatcher(ClipSemFeatMatcher):
    """CLIP-SemFeat over :class:`FakeClipExtractor`, each label's prompt the label itself."""

    def __init__(self, labels: str = "present", present: str = "both", vocabulary: str | None = None,
                 auto_top: int = 16, auto_per_crop: int = 3, cache: bool = True):
        self._check_labels(labels, present, vocabulary, auto_top, auto_per_crop)
        from objm_plugins.matchers.clip_semfeat import make_prompt_set

        self._setup(FakeClipExtractor(), labels, make_prompt_set({"_name_": "template", "template": "{}",
                                                                  "clean_labels": False}),
                    False, cache, present, vocabulary=vocabulary, auto_top=auto_top, auto_per_crop=auto_per_crop)
