"""The open-vocabulary side of CLIP-SemFeat and CLIP-Discrete: ``labels=vocabulary`` and ``labels=auto``.

:class:`OpenVocabularyLabels` is mixed into :class:`~objm_plugins.matchers.clip_semfeat.ClipSemFeatMatcher`
(and so CLIP-Discrete). It loads the vocabulary (:func:`objm_plugins.data.load_vocabulary`), computes
its text features once when the matcher is built (in steps of :data:`TEXT_STEP` prompts, a progress
stage; through the label-feature cache, so a later run reads them from disk), chooses
``labels=auto``'s per-problem label set (:func:`objm.method.vocabulary.auto_label_indices`) and
scores a chunk of problems that way. The rules are in :mod:`objm_plugins.matchers.clip_semfeat`'s
docstring.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from objm.embedding.matcher import STEP_BYTES
from objm.errors import ConfigError
from objm.method.similarity import l2_normalise
from objm.method.vocabulary import Vocabulary, auto_label_indices, auto_label_scores, top_auto_labels
from objm.types import Crop, MatchingProblem

__all__ = ["OpenVocabularyLabels", "OPEN_LABEL_SETS", "TEXT_STEP"]

log = logging.getLogger("objm.matcher")

#: The label sets that come from a vocabulary rather than the dataset.
OPEN_LABEL_SETS = ("vocabulary", "auto")
#: Prompts embedded per step when a vocabulary's text features are computed (one progress step).
TEXT_STEP = 256


class OpenVocabularyLabels:
    """Mixin: the vocabulary, its text features, and ``labels=auto``'s choice and scoring.

    The host sets ``labels``, ``extractor``, ``label_features(labels)``, ``features(crops)`` and
    ``_products(c_t, c_s)`` (batched ``C_t C_sᵀ``), then calls :meth:`_setup_vocabulary`.
    """

    labels: str
    auto_top: int
    auto_per_crop: int

    def _setup_vocabulary(self, vocabulary: Any, auto_top: int, auto_per_crop: int) -> None:
        """Load the vocabulary (open modes only) and embed its labels' text once."""
        self.auto_top, self.auto_per_crop = int(auto_top), int(auto_per_crop)
        self._auto_problems = self._auto_labels = self._auto_crops = self._auto_named = 0
        self._vocabulary: Vocabulary | None = None
        self._vocab_matrix = np.zeros((0, 0), dtype=np.float32)
        if self.labels not in OPEN_LABEL_SETS:
            return
        from objm_plugins.data import load_vocabulary

        self._vocabulary = vocabulary if isinstance(vocabulary, Vocabulary) else load_vocabulary(vocabulary)
        # Now, once: a bad prompt or absent weights fail before any work.
        self._vocab_matrix = l2_normalise(self.label_features(self._vocabulary.names))

    # --- text side ------------------------------------------------------------------------------

    def _encode_texts(self, texts: list[str]) -> np.ndarray:
        """``encode_texts``; a vocabulary's many prompts in steps of :data:`TEXT_STEP`, reported as the
        ``vocabulary texts`` progress stage (:mod:`objm.runs.progress`: a bar on a terminal, plain
        lines elsewhere, a line in ``run.log``)."""
        if len(texts) <= TEXT_STEP:
            return self.extractor.encode_texts(texts)
        from objm.runs.progress import Stages

        log.info("embedding the text of %d prompts once (later runs read them from the embedding cache)", len(texts))
        parts = []
        with Stages(show=True) as stages:  # joins the command's own display where one is open
            st = stages.stage("vocabulary texts", total=len(texts), unit="prompts").start()
            for a in range(0, len(texts), TEXT_STEP):
                parts.append(np.asarray(self.extractor.encode_texts(texts[a:a + TEXT_STEP]), dtype=np.float32))
                st.advance(len(parts[-1]))
            st.finish()
        return np.concatenate(parts)

    @property
    def open_vocabulary(self) -> Vocabulary | None:
        """The vocabulary of ``labels=vocabulary|auto``, None for the dataset's labels (``present``, ``all``)."""
        return self._vocabulary

    def vocabulary_labels(self, crops: Iterable[Crop] = (), chunk_size: int = 256) -> list[str]:
        """The labels ``crops`` are scored against: every vocabulary name, or (``auto``) their auto set.

        Args:
            crops: the crops (a problem's targets and sources, or all of ``objm classify``'s); only
                ``labels=auto`` reads them, only their pixels, ``chunk_size`` at a time (the pool
                of :func:`~objm.method.vocabulary.auto_label_scores` merges exactly).
            chunk_size: crops embedded at a time.

        Raises:
            ConfigError: the matcher has no open vocabulary (``labels=present|all``).
        """
        if self._vocabulary is None:
            raise ConfigError(f"labels={self.labels} takes the dataset's labels: there is no open vocabulary",
                              hint="use matcher.labels=vocabulary or matcher.labels=auto")
        if self.labels == "vocabulary":
            return list(self._vocabulary.names)
        pooled = np.full(len(self._vocabulary), -np.inf)
        chunk: list[Crop] = []
        for crop in itertools.chain(crops, [None]):  # None: the end (the last chunk)
            if crop is not None:
                chunk.append(crop)
            if chunk and (crop is None or len(chunk) >= chunk_size):
                scores = self._vocabulary_scores(self.features(chunk))
                pooled = np.maximum(pooled, auto_label_scores(scores, self.auto_per_crop))
                chunk = []
        return [self._vocabulary.names[i] for i in top_auto_labels(pooled, self.auto_top)]

    def _label_matrix(self, y: Sequence[str]) -> np.ndarray:
        """``s`` of a label set: the vocabulary's matrix as computed once, or ``label_features``."""
        return self._vocab_matrix if self._vocabulary is not None and y is self._vocabulary.names \
            else self.label_features(y)

    # --- labels=auto ----------------------------------------------------------------------------

    def _vocabulary_scores(self, features: np.ndarray) -> np.ndarray:
        """``C`` of unit image features against the whole vocabulary, in float64 (the auto choice must
        not hang on BLAS summation order)."""
        return np.asarray(features, dtype=np.float64) @ self._vocab_matrix.astype(np.float64).T

    def _auto_indices(self, scores: np.ndarray) -> np.ndarray:
        return auto_label_indices(scores, self.auto_per_crop, self.auto_top)

    def _auto_chosen(self, c: np.ndarray, crops: Sequence[Crop]) -> np.ndarray:
        """The auto labels of a problem from ``C`` of its crops, counted for ``stats()``.

        The count of labelled crops that the chosen labels name is reported only: the choice
        above read no label.
        """
        idx = self._auto_indices(c)
        chosen = set(idx.tolist())
        labelled = [crop.label for crop in crops if crop.label is not None]
        self._auto_problems += 1
        self._auto_labels += len(idx)
        self._auto_crops += len(labelled)
        self._auto_named += sum(self._vocabulary.naming(lab) in chosen for lab in labelled)
        return idx

    def _auto_labels_of(self, target: Sequence[Crop], source: Sequence[Crop]) -> list[str]:
        """The auto label names of one problem (counted)."""
        crops = [*target, *source]
        idx = self._auto_chosen(self._vocabulary_scores(self.features(crops)), crops)
        return [self._vocabulary.names[i] for i in idx]

    def _auto_similarity(self, c: np.ndarray, n_t: int, crops: Sequence[Crop]) -> np.ndarray:
        """``S = C_t C_sᵀ`` over the auto labels, from ``C`` over the vocabulary of targets then sources."""
        idx = self._auto_chosen(c, crops)
        return self._products(c[None, :n_t][:, :, idx], c[None, n_t:][:, :, idx])[0]

    def _many_auto(self, problems: Sequence[MatchingProblem], feats: np.ndarray, groups: list) -> list[np.ndarray]:
        """``labels=auto`` for a chunk: ``C`` over the vocabulary per step of problems, then each problem's own."""
        out: list[np.ndarray] = [np.zeros((0, 0), np.float32)] * len(problems)
        width = max(1, len(self._vocabulary))
        for members, t_idx, s_idx in groups:
            n_t, n_s = t_idx.shape[1], s_idx.shape[1]
            if n_t == 0 or n_s == 0:
                for i in members:
                    out[i] = np.zeros((n_t, n_s), dtype=np.float32)
                continue
            rows = np.concatenate([t_idx, s_idx], axis=1)
            step = max(1, STEP_BYTES // max(1, (n_t + n_s) * width * 8))
            for a in range(0, len(members), step):
                c = self._vocabulary_scores(feats[rows[a:a + step]])  # (P, n_t + n_s, V)
                for j, i in enumerate(members[a:a + step]):
                    p = problems[i]
                    out[i] = self._auto_similarity(c[j], n_t, [*p.target, *p.source])
        return out

    def _vocabulary_stats(self) -> dict[str, Any]:
        """The open modes' part of ``stats()``."""
        out: dict[str, Any] = {}
        if self._vocabulary is not None:
            out["vocabulary"] = self._vocabulary.describe()
        if self.labels == "auto":
            n = self._auto_problems
            out.update(auto_problems=n, auto_labels_mean=round(self._auto_labels / n, 4) if n else None,
                       auto_label_coverage=round(self._auto_named / self._auto_crops, 4) if self._auto_crops else None)
        return out
