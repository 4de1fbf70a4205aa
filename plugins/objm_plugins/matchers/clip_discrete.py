"""CLIP-Discrete: classify each crop on its own (argmax label); the same label is a match.

Each crop gets ``a(x) = argmax_y C[x, y]`` with ``C = v sᵀ`` as in CLIP-SemFeat (``labels:
present`` for -N, the paper's Table III row, with its ``present`` choice; ``all`` for -K; and,
with no oracle, ``vocabulary``: each crop's argmax over the whole open vocabulary, i.e. zero-shot
open-vocabulary classification, or ``auto``: over the problem's auto labels; see
:mod:`objm_plugins.matchers.clip_semfeat`).

``rule: paper`` (default), the paper's "takes same-labelled crops as matched":

- target ``i`` is matched to a source ``j`` with ``a_s(j) = a_t(i)``;
- of several such sources it takes the one CLIP finds most like that label, the highest
  ``C_s[j, a_t(i)]`` (ties, to float32 resolution of ``S``: the lowest source index). The
  paper is silent here; the most confident member of the label group is the choice that
  uses only what the rule itself computes, and it is deterministic;
- no source shares its label → unmatched (-1), which the accuracy counts wrong when the
  target has a valid partner;
- *not* one-to-one: "same label = match" is a relation, and two targets predicted alike
  both match their label's source. Making it one-to-one would need a rule the paper does
  not state (which target loses) and would leave a target unmatched although a source
  with its label exists. (A robot then moves that source to one of the two goals.)

This rule is the assignment: the matcher has the
:class:`objm.method.assignment.SelfAssigningMatcher` capability, so ``objm run`` and ``objm
rearrange`` use it whatever ``assigner`` is configured (``matcher_stats.assignment`` in
results.json says so).

``rule: hungarian`` (objm's variant before issue 12): the configured assigner decides from
``S`` (below); with Hungarian it first maximises the number of same-label pairs and then the
tie-break, one-to-one, so a target whose label no source shares still gets a source.

``S`` is the same under both rules:

``S[i, j] = [a_t(i) = a_s(j)] + b[i, j] / (min(n_t, n_s) + 1)``, with
``b[i, j] = ((C_s[j, a_t(i)] + C_t[i, a_s(j)]) / 2 + 1) / 2 ∈ [0, 1]``,

i.e. how strongly source ``j`` looks like target ``i``'s label and vice versa; a same-label
entry is ``>= 1``, any other ``< 1/2``. Within a same-label row group ``C_t[i, a]`` is
constant, so the largest same-label entry is the source with the highest ``C_s[j, a]``.
Any one matching sums fewer than ``min(n_t, n_s) + 1`` tie-break terms, so their total stays
below 1: the Hungarian assigner first maximises the number of same-label pairs and only
then the tie-break.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from typing import Any

from objm.method.assignment import check_similarity
from objm.errors import ConfigError
from objm.method.similarity import semantic_features
from objm.types import Crop, MatchingProblem
from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

__all__ = ["ClipDiscreteMatcher", "discrete_similarity", "same_label_assignment", "RULES"]

#: Accepted values of ``rule``: the paper's same-label rule, or the configured assigner on ``S``.
RULES = ("paper", "hungarian")
# Same-label entries of S are >= 1, all others < 1/2: anything above this is a same-label pair.
_SAME = 0.75


def discrete_similarity(c_source: np.ndarray, c_target: np.ndarray) -> np.ndarray:
    """CLIP-Discrete's similarity from the semantic features of both sides.

    Args:
        c_source: ``(n_source, k)`` crop-to-label cosines ``C_s``.
        c_target: ``(n_target, k)`` crop-to-label cosines ``C_t``.

    Returns:
        ``(n_target, n_source)`` float32: 1 + tie-break for the same argmax label, tie-break otherwise.
    """
    a_s = np.argmax(c_source, axis=1)
    a_t = np.argmax(c_target, axis=1)
    same = (a_t[:, None] == a_s[None, :]).astype(np.float64)
    source_like_target = c_source[:, a_t].T.astype(np.float64)  # [i, j] = C_s[j, a_t(i)]
    target_like_source = c_target[:, a_s].astype(np.float64)  # [i, j] = C_t[i, a_s(j)]
    tie = ((source_like_target + target_like_source) / 2 + 1) / 2
    scale = 1.0 / (min(len(a_t), len(a_s)) + 1)
    return (same + np.clip(tie, 0.0, 1.0) * scale).astype(np.float32)


def same_label_assignment(similarity: np.ndarray) -> np.ndarray:
    """The paper's rule on a :func:`discrete_similarity` matrix: same label = match.

    Args:
        similarity: ``(n_target, n_source)`` from :func:`discrete_similarity`.

    Returns:
        int64 ``(n_target,)``: per target, the same-label source with the largest entry
        (the highest ``C_s`` for that label; ties: lowest index), or -1 when no source has
        its label. Several targets may take the same source.

    Raises:
        DataError: on an invalid matrix.
    """
    s = check_similarity(similarity)
    out = np.full(s.shape[0], -1, dtype=np.int64)
    if s.size == 0:
        return out
    same = s >= _SAME
    best = np.argmax(np.where(same, s, -np.inf), axis=1)
    has = same.any(axis=1)
    out[has] = best[has]
    return out


class ClipDiscreteMatcher(ClipSemFeatMatcher):
    """CLIP-Discrete (-N with ``labels=present``, -K with ``labels=all``).

    Args:
        rule: ``paper`` (default: same predicted label = match, see the module docstring; the
            matcher assigns) or ``hungarian`` (the configured assigner decides from ``S``).
        Others: the options of :class:`~objm_plugins.matchers.clip_semfeat.ClipSemFeatMatcher`
            (``normalise_semantic`` does not change an argmax and is accepted for symmetry).

    Raises:
        ConfigError: an invalid option.
    """

    def __init__(self, model: str = "ViT-B-32", pretrained: str | None = "openai", labels: str = "present",
                 present: str = "both", vocabulary: str | None = None, auto_top: int = 16, auto_per_crop: int = 3,
                 rule: str = "paper", prompts: dict[str, Any] | str | None = None,
                 normalise_semantic: bool = False, weights: str | None = None, allow_random_weights: bool = False,
                 device: str = "auto", batch_size: int = 64, num_workers: int | None = None,
                 precision: str = "auto", background: str = "keep", cache: bool = True,
                 cache_dtype: str = "float32") -> None:
        self._check_rule(rule)
        self.rule = rule
        super().__init__(model=model, pretrained=pretrained, labels=labels, present=present, vocabulary=vocabulary,
                         auto_top=auto_top, auto_per_crop=auto_per_crop, prompts=prompts,
                         normalise_semantic=normalise_semantic, weights=weights,
                         allow_random_weights=allow_random_weights, device=device, batch_size=batch_size,
                         num_workers=num_workers, precision=precision, background=background, cache=cache,
                         cache_dtype=cache_dtype)

    @staticmethod
    def _check_rule(rule: str) -> None:
        if rule not in RULES:
            raise ConfigError(f"rule must be 'paper' (same predicted label = match) or 'hungarian' (the assigner "
                              f"decides from S), got {rule!r}", hint="e.g. matcher.rule=hungarian")

    def _setup(self, extractor: Any, labels: str, prompt_set: Any, normalise_semantic: bool, cache: bool,
               present: str = "both", rule: str | None = None, **vocabulary: Any) -> None:
        if rule is not None:  # from_extractor(..., rule=...)
            self._check_rule(rule)
            self.rule = rule
        elif not hasattr(self, "rule"):
            self.rule = "paper"
        super()._setup(extractor, labels, prompt_set, normalise_semantic, cache, present, **vocabulary)

    def matcher_assignment(self, similarity: np.ndarray) -> np.ndarray | None:
        """The paper's rule (:func:`same_label_assignment`), or None with ``rule=hungarian``."""
        return same_label_assignment(similarity) if self.rule == "paper" else None

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out.update(rule=self.rule, assignment="matcher: same predicted label" if self.rule == "paper" else "assigner")
        return out

    def similarity(self, source: Sequence[Crop], target: Sequence[Crop], labels: Sequence[str]) -> np.ndarray:
        """Same predicted label scores >= 1, ties broken by the classification scores (:func:`discrete_similarity`).

        Args:
            source: crops of the current scene.
            target: crops of the goal scene.
            labels: the dataset's K labels (used with ``labels=all``).

        Returns:
            ``(len(target), len(source))`` float32.
        """
        if not target or not source:  # nothing to compare (e.g. every object below min_area)
            return np.zeros((len(target), len(source)), dtype=np.float32)
        s = self._label_matrix(self._labels_counted(target, labels, source))
        return discrete_similarity(semantic_features(self.features(source), s),
                                   semantic_features(self.features(target), s))

    def similarity_many(self, problems: Sequence[MatchingProblem]) -> list[np.ndarray]:
        """Per problem (classification is per crop; the matrices are tiny)."""
        return [self.similarity(p.source, p.target, p.labels) for p in problems]

    def predicted_labels(self, crops: Sequence[Crop], labels: Sequence[str]) -> list[str]:
        """Each crop's argmax label among ``labels`` (zero-shot classification).

        Args:
            crops: the crops.
            labels: candidate labels.

        Returns:
            One label per crop.
        """
        labels = list(dict.fromkeys(labels))
        c = semantic_features(self.features(crops), self.label_features(labels))
        return [labels[i] for i in np.argmax(c, axis=1)]
