"""CLIP-SemFeat, the paper's matcher: compare objects by how they relate to text labels.

``v = F(Φ_v, X)`` (CLIP image embeddings), ``s = F(Φ_s, Y)`` (one text feature per label:
the normalised mean of its prompts' embeddings), ``C = v sᵀ`` and ``S = C_t C_sᵀ``.

- ``labels: present`` (CLIP-SemFeat-N): ``Y`` are the *ground-truth* labels of the objects
  present. The paper says this two ways, and ``present`` chooses:

  - ``present: both`` (default): "the objects known to be present in both scenes" (the
    results section, the experiment behind Table I): the target crops' labels that are also
    among the source crops' labels, in the targets' first-seen order;
  - ``present: target``: "the labels present in the target image" (the method section): every
    target crop's label.

  They differ where a target object is absent from the source scene (APC Hard/Hardest, sim
  hard/hardest with occlusion); in N-way problems with the same labels on both sides they
  are equal. A crop with no label (a segment with no object behind it, e.g. a real
  segmenter's spurious region) contributes no label but takes part in ``S`` like any crop
  (its semantic features over ``Y``); only when no label is known at all (``Y`` empty) are the
  K labels used (with none either: a one-line ``DataError``, never a silently flat ``S``).
- ``labels: all`` (CLIP-SemFeat-K): ``Y`` are all K labels of the dataset (the problem's
  ``labels``).
- ``labels: vocabulary`` (no oracle, not the paper's): ``Y`` is an open vocabulary that comes
  with objm, not with the dataset: LVIS v1's 1,203 categories, then the sim and APC classes they
  do not already name (:func:`objm_plugins.data.shipped_vocabulary`, 1,248 labels), or
  ``vocabulary: FILE`` (:func:`objm.method.vocabulary.read_vocabulary`).
- ``labels: auto`` (no oracle): per problem, the ``auto_top`` (m) vocabulary labels its own crops
  score highest (:func:`objm.method.vocabulary.auto_label_indices`): each crop of the problem,
  target and source alike, contributes its ``auto_per_crop`` (k) best labels by ``C = v sᵀ``
  over the whole vocabulary; each pooled label is scored by the highest ``C`` among the crops
  that chose it, and the m best are kept (ties: the lower vocabulary index). No ground truth is
  read; ``S = C_t C_sᵀ`` over those m labels.

The vocabulary's text features are computed once per (model, weights, prompts), when the matcher
is built (the ``vocabulary texts`` progress stage), and cached on disk like the label features below.

``stats()`` (``matcher_stats`` in results.json) records the label set used
(``label_set``: ``present/both``, ``present/target``, ``all``, ``vocabulary`` or
``auto/top<m>/per_crop<k>``), how many problems fell back to the K labels, and for the open
modes the vocabulary (origin, size, entries per source, sha256) and, with ``auto``, the mean
labels per problem and ``auto_label_coverage``: the fraction of labelled crops whose class (or
a synonym) is among their problem's auto labels. That uses the ground truth only to report, after
the labels were chosen.

Prompts come from the configured prompt set (``prompts`` group; default the template
"A picture of a {}"). Label features are computed once per (model, weights, prompts):
in memory for the run, and in the embedding cache across runs.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from objm.embedding.cache import CachedEmbedder, EmbeddingCache
from objm.embedding.matcher import STEP_BYTES, EmbeddingMatcher, build_extractor
from objm.errors import ConfigError, DataError
from objm.method.similarity import l2_normalise, label_text_features, semantic_similarity
from objm.method.vocabulary import Vocabulary
from objm.protocols import PromptSet, SignedExtractor
from objm.types import Crop, MatchingProblem
from objm_plugins.matchers.open_vocabulary import OPEN_LABEL_SETS, OpenVocabularyLabels

__all__ = ["ClipSemFeatMatcher", "LABEL_SETS", "OPEN_LABEL_SETS", "PRESENT_SETS", "make_prompt_set"]

#: Accepted values of ``labels``: ``present`` (-N), ``all`` (-K), and the open-vocabulary
#: ``vocabulary`` and ``auto`` (no oracle; see the module docstring).
LABEL_SETS = ("present", "all", *OPEN_LABEL_SETS)
#: Accepted values of ``present`` (which labels -N calls present): ``both`` scenes' (the
#: paper's Table I experiment) or the ``target``'s (the paper's method section).
PRESENT_SETS = ("both", "target")


def make_prompt_set(config: dict[str, Any] | str | None) -> Any:
    """The prompt set a config node names (``{_name_: template, template: "A picture of a {}"}``).

    Args:
        config: the node, a prompt-set name, or None (the default template).

    Returns:
        An object with ``prompts(label) -> list[str]``.
    """
    from objm.registry import create_plugin

    if config is None:
        return create_plugin("prompts", "template")
    if isinstance(config, str):
        return create_plugin("prompts", config)
    if isinstance(config, dict) and config.get("_name_"):
        return create_plugin("prompts", str(config["_name_"]),
                             **{k: v for k, v in config.items() if not str(k).startswith("_")})
    raise ConfigError(f"matcher.prompts must be a prompt-set config with _name_, got {config!r}",
                      hint="e.g. prompts=template")


def _label_key(item: tuple[str, tuple[str, ...]]) -> str:
    return item[0]


def _prompts_digest(item: tuple[str, tuple[str, ...]]) -> str:
    # The prompts themselves, not the prompt-set's config: any set that yields the same
    # texts shares the cached feature, and an edited template never meets a stale one.
    return hashlib.sha256("\0".join(item[1]).encode("utf-8")).hexdigest()


class ClipSemFeatMatcher(OpenVocabularyLabels, EmbeddingMatcher):
    """CLIP-SemFeat (-N with ``labels=present``, -K with ``labels=all``; no oracle with ``vocabulary``/``auto``).

    Args:
        model: open_clip architecture, ``hf-hub:org/repo`` or ``local-dir:/path``.
        pretrained: open_clip pretrained tag (the paper's: ``openai``).
        labels: ``present`` (-N: ground-truth labels of the objects present), ``all`` (-K),
            ``vocabulary`` (every label of the open vocabulary) or ``auto`` (per problem, the
            vocabulary labels its crops score highest); see the module docstring.
        present: with ``labels=present``, ``both`` (default: labels of targets that a source
            also has, the paper's Table I) or ``target`` (every target's label, the method section).
        vocabulary: with ``labels=vocabulary|auto``, a vocabulary file (YAML list or text, see
            :mod:`objm.method.vocabulary`); None = objm's own (LVIS v1 + sim + APC).
        auto_top: with ``labels=auto``, the labels kept per problem (m).
        auto_per_crop: with ``labels=auto``, the labels each crop contributes to the pool (k).
        prompts: the prompt-set config (``prompts`` group); None = "A picture of a {}".
        normalise_semantic: L2-normalise each ``C`` row before ``S = C_t C_sᵀ`` (an
            ablation; the paper does not).
        weights: a local checkpoint file or folder; wins over the cache.
        allow_random_weights: random initialisation instead (tests and speed measurements only).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        batch_size: crops (or prompts) per forward pass.
        num_workers: DataLoader preprocessing workers; None = automatic.
        precision: ``auto`` (fp16 on CUDA), ``fp32``, ``fp16`` or ``bf16``.
        background: ``keep`` (the crop as cut) or ``mask`` (non-object pixels → mean colour).
        cache: embed crops and label prompts through the on-disk embedding cache.
        cache_dtype: the crop features' storage precision in that cache, ``float32`` or ``float16``
            (half the disk); label features stay float32.

    Raises:
        WeightsMissingError: the weights are not available (one line, exit code 2).
        ConfigError: an invalid option.
    """

    def __init__(self, model: str = "ViT-B-32", pretrained: str | None = "openai", labels: str = "present",
                 present: str = "both", vocabulary: str | None = None, auto_top: int = 16, auto_per_crop: int = 3,
                 prompts: dict[str, Any] | str | None = None,
                 normalise_semantic: bool = False, weights: str | None = None, allow_random_weights: bool = False,
                 device: str = "auto", batch_size: int = 64, num_workers: int | None = None,
                 precision: str = "auto", background: str = "keep", cache: bool = True,
                 cache_dtype: str = "float32") -> None:
        from objm_plugins.extractors.clip import ClipExtractor

        self._check_labels(labels, present, vocabulary, auto_top, auto_per_crop)
        if labels in OPEN_LABEL_SETS:  # a bad vocabulary file fails before the model is built
            from objm_plugins.data import load_vocabulary

            vocabulary = load_vocabulary(vocabulary)
        prompt_set = make_prompt_set(prompts)
        extractor = build_extractor(ClipExtractor, {"model": model, "pretrained": pretrained}, dict(
            weights=weights, allow_random_weights=allow_random_weights, device=device, batch_size=batch_size,
            num_workers=num_workers, precision=precision, background=background))
        self._setup(extractor, labels, prompt_set, normalise_semantic, cache, present, vocabulary=vocabulary,
                    auto_top=auto_top, auto_per_crop=auto_per_crop, cache_dtype=cache_dtype)

    @staticmethod
    def _check_labels(labels: str, present: str = "both", vocabulary: Any = None, auto_top: int = 16,
                      auto_per_crop: int = 3) -> None:
        if labels not in LABEL_SETS:
            raise ConfigError(f"labels must be 'present' (-N), 'all' (-K), 'vocabulary' (the open vocabulary) or "
                              f"'auto' (per problem, the vocabulary labels its crops score highest), got {labels!r}",
                              hint="e.g. matcher.labels=all")
        if present not in PRESENT_SETS:
            raise ConfigError(f"present must be 'both' (labels of objects in both scenes, the paper's Table I) or "
                              f"'target' (the target's labels), got {present!r}", hint="e.g. matcher.present=target")
        if vocabulary not in (None, "") and labels not in OPEN_LABEL_SETS:
            raise ConfigError(f"matcher.vocabulary={vocabulary} is read only with matcher.labels=vocabulary or auto "
                              f"(labels={labels} takes the dataset's labels)", hint="add matcher.labels=vocabulary")
        for name, value in (("auto_top", auto_top), ("auto_per_crop", auto_per_crop)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a whole number >= 1, got {value!r}", hint=f"e.g. matcher.{name}=8")

    @classmethod
    def from_extractor(cls, extractor: Any, labels: str = "present", prompts: Any = None,
                       normalise_semantic: bool = False, cache: bool = True, present: str = "both",
                       vocabulary: Any = None, auto_top: int = 16, auto_per_crop: int = 3,
                       cache_dtype: str = "float32", **options: Any) -> "ClipSemFeatMatcher":
        """The matcher over any extractor with ``encode_images`` and ``encode_texts`` (a CLIP-like model).

        Args:
            extractor: the image/text extractor (its ``signature``, if any, keys the caches).
            labels: ``present`` (-N), ``all`` (-K), ``vocabulary`` or ``auto``.
            prompts: a prompt-set config, name, or an object with ``prompts(label)``; None = the template.
            normalise_semantic: see the class.
            cache: embed through the on-disk embedding cache.
            present: see the class.
            vocabulary: a vocabulary file, a :class:`~objm.method.vocabulary.Vocabulary`, or None (objm's own).
            auto_top: see the class.
            auto_per_crop: see the class.
            cache_dtype: see the class.
            options: a subclass's own options (CLIP-Discrete's ``rule``).
        """
        cls._check_labels(labels, present, None if isinstance(vocabulary, Vocabulary) else vocabulary,
                          auto_top, auto_per_crop)
        self = cls.__new__(cls)
        prompt_set = prompts if isinstance(prompts, PromptSet) else make_prompt_set(prompts)
        self._setup(extractor, labels, prompt_set, normalise_semantic, cache, present, vocabulary=vocabulary,
                    auto_top=auto_top, auto_per_crop=auto_per_crop, cache_dtype=cache_dtype, **options)
        return self

    def _setup(self, extractor: Any, labels: str, prompt_set: Any, normalise_semantic: bool, cache: bool,
               present: str = "both", vocabulary: Any = None, auto_top: int = 16, auto_per_crop: int = 3,
               cache_dtype: str = "float32") -> None:
        self.labels = labels
        self.present = present
        self._fallbacks = 0  # problems whose -N label set was empty (the K labels were used)
        self.normalise_semantic = bool(normalise_semantic)
        self.prompt_set = prompt_set
        super().__init__(extractor, cache=cache, cache_dtype=cache_dtype)
        signature = (extractor.signature if isinstance(extractor, SignedExtractor) else None) \
            or {"extractor": type(extractor).__qualname__}
        text_signature = {k: v for k, v in signature.items() if k != "preprocess"}
        text_signature.update(kind="label_text_features",
                              library=(signature.get("preprocess") or {}).get("open_clip"))
        self._texts = CachedEmbedder(self._encode_labels, EmbeddingCache(text_signature) if cache else None,
                                     key=_label_key, digest=_prompts_digest)
        self._label_features: dict[str, np.ndarray] = {}
        self._setup_vocabulary(vocabulary, auto_top, auto_per_crop)

    @classmethod
    def weights_identity_for(cls, model: str = "ViT-B-32", pretrained: str | None = "openai",
                             weights: str | None = None, **_: Any) -> str:
        """The identity of the weights a config selects (``objm models list``)."""
        from objm_plugins.extractors.clip import ClipExtractor

        return ClipExtractor.weights_identity_for(model=model, pretrained=pretrained, weights=weights)

    # --- text side ------------------------------------------------------------------------------

    def _encode_labels(self, items: list[tuple[str, tuple[str, ...]]]) -> np.ndarray:
        """One feature per label: all prompts in batched passes, then per-label means."""
        texts = [t for _, prompts in items for t in prompts]
        emb = self._encode_texts(texts)
        bounds = np.cumsum([0] + [len(p) for _, p in items])
        return label_text_features([emb[a:b] for a, b in zip(bounds[:-1], bounds[1:])])

    def label_features(self, labels: Sequence[str]) -> np.ndarray:
        """``s``: one unit-norm text feature per label, ``(len(labels), d)``.

        Args:
            labels: class names.

        Raises:
            DataError: a label gives no prompt.
        """
        if not labels:
            return np.zeros((0, 0), dtype=np.float32)
        todo = [lab for lab in dict.fromkeys(labels) if lab not in self._label_features]
        if todo:
            items = []
            for lab in todo:
                prompts = tuple(self.prompt_set.prompts(lab))
                if not prompts:
                    raise DataError(f"the prompt set gives no prompt for label {lab!r}")
                items.append((lab, prompts))
            for lab, feat in zip(todo, self._texts(items)):
                self._label_features[lab] = feat
        return np.stack([self._label_features[lab] for lab in labels])

    def problem_labels(self, target: Sequence[Crop], labels: Sequence[str],
                       source: Sequence[Crop] | None = None) -> list[str]:
        """``Y`` of one problem (see the module docstring).

        -N: the labelled targets' labels in first-seen order; with ``present=both`` only those a
        source crop also has (``source`` None: no filtering). Unlabelled crops add nothing. An
        empty -N set falls back to the K labels (``labels``). -K: ``labels``. ``vocabulary``: every
        vocabulary name; ``auto``: the auto set of the targets and sources (crop labels unread).

        Raises:
            DataError: -K with no labels, or -N with no label known at all (none among the
                crops, none in ``labels``).
        """
        if self.labels == "all":
            if not labels:
                raise DataError("the problem lists no labels: CLIP-SemFeat-K (labels=all) needs the dataset's labels",
                                hint="use matcher.labels=present")
            return list(dict.fromkeys(labels))
        if self.labels == "vocabulary":
            return self._vocabulary.names
        if self.labels == "auto":
            return self._auto_labels_of(target, source or ())
        found = self._present_labels(target, source) or list(dict.fromkeys(labels))
        if not found:
            key = target[0].key if target else "(none)"
            raise DataError(f"no label is known for target crop {key!r}: labels=present (-N) uses the labels of the "
                            "objects present and, when none has one, the dataset's labels, and there are none",
                            hint="give the crops labels, or list the dataset's labels for matcher.labels=all")
        return found

    def _present_labels(self, target: Sequence[Crop], source: Sequence[Crop] | None) -> list[str]:
        """-N's own label set (no fallback): possibly empty."""
        found = [c.label for c in target if c.label is not None]
        if self.present == "both" and source is not None:
            in_source = {c.label for c in source if c.label is not None}
            found = [lab for lab in found if lab in in_source]
        return list(dict.fromkeys(found))

    def _labels_counted(self, target: Sequence[Crop], labels: Sequence[str], source: Sequence[Crop]) -> list[str]:
        """:meth:`problem_labels`, counting -N's fallbacks to the K labels (``stats()``)."""
        if self.labels == "present" and not self._present_labels(target, source):
            self._fallbacks += 1
        return self.problem_labels(target, labels, source)

    def prepare(self, crops: Sequence[Crop]) -> None:
        """Embed a chunk's crops, and the text features of their labels (all -N needs).

        Args:
            crops: the chunk's unique crops.
        """
        super().prepare(crops)
        if self._vocabulary is None:  # the open modes never read a crop's label
            self.label_features([c.label for c in crops if c.label is not None])

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        label_set = {"present": f"present/{self.present}",
                     "auto": f"auto/top{self.auto_top}/per_crop{self.auto_per_crop}"}.get(self.labels, self.labels)
        out.update(texts_embedded=self._texts.embedded, text_cache_hits=self._texts.hits,
                   label_set=label_set, label_set_fallbacks=self._fallbacks)
        out.update(self._vocabulary_stats())
        return out

    # --- similarity -----------------------------------------------------------------------------

    def similarity(self, source: Sequence[Crop], target: Sequence[Crop], labels: Sequence[str]) -> np.ndarray:
        """``S = C_t C_sᵀ`` with ``C = v sᵀ``.

        Args:
            source: crops of the current scene.
            target: crops of the goal scene.
            labels: the dataset's K labels (used with ``labels=all``).

        Returns:
            ``(len(target), len(source))`` float32.
        """
        if not target or not source:  # nothing to compare (e.g. every object below min_area)
            return np.zeros((len(target), len(source)), dtype=np.float32)
        if self.labels == "auto":
            crops = [*target, *source]
            return self._auto_similarity(self._vocabulary_scores(self.features(crops)), len(target), crops)
        y = self._labels_counted(target, labels, source)
        return semantic_similarity(self.features(source), self.features(target), self._label_matrix(y),
                                   normalise_semantic=self.normalise_semantic)

    def similarity_many(self, problems: Sequence[MatchingProblem]) -> list[np.ndarray]:
        """Every problem's ``S`` at once: ``C = v sᵀ`` once per crop against the union of the
        problems' labels, then batched ``C_t C_sᵀ`` over each problem's own label columns.

        Returns:
            One ``(n_target, n_source)`` float32 matrix per problem; equal to :meth:`similarity`
            up to float rounding.
        """
        feats, _, groups = self._grouped_rows(problems)
        if self.labels == "auto":
            return self._many_auto(problems, feats, groups)
        col: dict[str, int] = {}
        if self.labels == "present":
            # -N: a problem's columns are its own label set Y (at most n_t labels), padded to
            # n_t with zero-weighted columns; a zero column adds nothing to C_t C_sᵀ nor to a
            # row norm, so this is exactly S over Y. Problems with an empty Y (the K-label
            # fallback) take the per-problem path below.
            labels_of = [self._present_labels(p.target, p.source) for p in problems]
            for labs in labels_of:
                for lab in labs:
                    col.setdefault(lab, len(col))
        else:
            labels_of = self._problem_label_lists(problems)
            for labs in {id(labs): labs for labs in labels_of}.values():  # each distinct list once
                for lab in labs:
                    col.setdefault(lab, len(col))
        union = list(col)
        if not union:  # no problem has a label of its own (-N): each takes the per-problem fallback
            return [self.similarity(p.source, p.target, p.labels) for p in problems]
        s_all = self._vocab_matrix if self.labels == "vocabulary" else l2_normalise(self.label_features(union))
        remap = None
        if len(feats) > sum(t.size + s.size for _, t, s in groups):
            # A matrix larger than these problems (prepared for more): C only for the crops used.
            remap = np.unique(np.concatenate([np.concatenate([t.ravel(), s.ravel()]) for _, t, s in groups]))
            c_full = (feats[remap] @ s_all.T).astype(np.float32)
        else:  # the prepared chunk itself
            c_full = (feats @ s_all.T).astype(np.float32)
        out: list[np.ndarray] = [np.zeros((0, 0), np.float32)] * len(problems)
        for members, t_idx, s_idx in groups:
            n_t, n_s = t_idx.shape[1], s_idx.shape[1]
            weight = None
            if self.labels == "present":
                cols = np.zeros((len(members), n_t), dtype=np.int64)
                weight = np.zeros((len(members), 1, n_t), dtype=np.float32)
                fits = []
                for j, i in enumerate(members):
                    labs = labels_of[i]
                    if not labs:
                        p = problems[i]
                        out[i] = self.similarity(p.source, p.target, p.labels)
                        continue
                    cols[j, :len(labs)] = [col[lab] for lab in labs]
                    weight[j, 0, :len(labs)] = 1.0
                    fits.append(j)
                keep = np.asarray(fits, dtype=np.int64)
                members, t_idx, s_idx = [members[j] for j in keep], t_idx[keep], s_idx[keep]
                cols, weight = cols[keep][:, None, :], weight[keep]
            if remap is not None:
                t_idx, s_idx = np.searchsorted(remap, t_idx), np.searchsorted(remap, s_idx)
            if self.labels != "present":
                # -K: the same labels for (almost) every problem: one broadcast column set per label list.
                cols = None
            k = cols.shape[-1] if cols is not None else len(union)
            step = max(1, STEP_BYTES // max(1, (n_t + n_s) * k * 8))
            for a in range(0, len(members), step):
                if cols is None:
                    self._many_all(c_full, col, labels_of, members[a:a + step], t_idx[a:a + step],
                                   s_idx[a:a + step], out)
                    continue
                c, w = cols[a:a + step], weight[a:a + step]
                stacked = self._products(c_full[t_idx[a:a + step][:, :, None], c] * w,
                                         c_full[s_idx[a:a + step][:, :, None], c] * w)
                for n, i in enumerate(members[a:a + step]):
                    out[i] = stacked[n]
        return out

    def _problem_label_lists(self, problems: Sequence[MatchingProblem]) -> list[list[str]]:
        """-K's ``Y`` of every problem, worked out once per distinct label-list object."""
        memo: dict[int, tuple[Any, list[str]]] = {}
        out = []
        for p in problems:
            hit = memo.get(id(p.labels))
            if hit is None or hit[0] is not p.labels:
                hit = (p.labels, self.problem_labels(p.target, p.labels))
                memo[id(p.labels)] = hit
            out.append(hit[1])
        return out

    def _many_all(self, c_full: np.ndarray, col: dict[str, int], labels_of: list[list[str]], members: list[int],
                  t_idx: np.ndarray, s_idx: np.ndarray, out: list[np.ndarray]) -> None:
        """-K for one step of problems, grouped by label list (usually one: the dataset's)."""
        by_list: dict[int, list[int]] = {}
        for j, i in enumerate(members):
            by_list.setdefault(id(labels_of[i]), []).append(j)
        for js in by_list.values():
            cols = np.array([col[lab] for lab in labels_of[members[js[0]]]], dtype=np.int64)
            if len(cols) == c_full.shape[1] and (cols == np.arange(len(cols))).all():
                stacked = self._products(c_full[t_idx[js]], c_full[s_idx[js]])  # all columns, in order
            else:
                stacked = self._products(c_full[t_idx[js]][:, :, cols], c_full[s_idx[js]][:, :, cols])
            for n, j in enumerate(js):
                out[members[j]] = stacked[n]

    def _products(self, c_t: np.ndarray, c_s: np.ndarray) -> np.ndarray:
        """Batched ``C_t C_sᵀ`` (float64, as :func:`semantic_similarity`), optionally row-normalised."""
        c_t, c_s = c_t.astype(np.float64), c_s.astype(np.float64)
        if self.normalise_semantic:
            c_t /= np.maximum(np.linalg.norm(c_t, axis=-1, keepdims=True), 1e-12)
            c_s /= np.maximum(np.linalg.norm(c_s, axis=-1, keepdims=True), 1e-12)
        # float64: sums over ~1,200 labels (-K) must not depend on BLAS summation order.
        return np.matmul(c_t, c_s.transpose(0, 2, 1)).astype(np.float32)
