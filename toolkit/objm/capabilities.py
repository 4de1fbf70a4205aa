"""The optional capabilities a plugin may have (DESIGN.md, "Contracts"), re-exported by :mod:`objm.protocols`.

Each is a small :func:`typing.runtime_checkable` Protocol: a caller asks
``isinstance(plugin, Capability)`` (for a class-level capability, ``isinstance(cls, …)``)
instead of probing attributes. The kind protocols they refine (:class:`~objm.protocols.Dataset`,
:class:`~objm.protocols.Matcher`, …) live in :mod:`objm.protocols`; import both from there.

- datasets: :class:`SizedDataset`, :class:`IndexedDataset`, :class:`LabelledCropsDataset`,
  :class:`FetchableDataset`;
- segmenters: :class:`MaskSegmenter`, :class:`MaskCroppingSegmenter`;
- extractors: :class:`SignedExtractor`, :class:`NamedModel`, :class:`TimedModelLoad`;
- matchers: :class:`PreparingMatcher`, :class:`BatchingMatcher`, :class:`SemanticMatcher`,
  :class:`PromptedMatcher`, :class:`SelfAssigningMatcher`, :class:`VocabularyMatcher`;
- assigners: :class:`SourceAssigner`;
- model-backed plugins: :class:`ModelBacked`, :class:`ModelBackedClass`; any plugin :class:`ReportsStats`.

This module imports nothing but the standard library at run time (no numpy, scipy or torch).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Protocol, Sequence, runtime_checkable

if TYPE_CHECKING:  # annotations only
    import numpy as np

    from objm.protocols import PromptSet, SemanticExtractor
    from objm.types import Crop, MatchingProblem, ProblemFailure

__all__ = [
    "SizedDataset", "IndexedDataset", "LabelledCropsDataset", "FetchableDataset",
    "MaskSegmenter", "MaskCroppingSegmenter",
    "SignedExtractor", "NamedModel", "TimedModelLoad",
    "PreparingMatcher", "BatchingMatcher", "SemanticMatcher", "PromptedMatcher", "SelfAssigningMatcher",
    "VocabularyMatcher", "SourceAssigner",
    "ModelBacked", "ModelBackedClass", "ReportsStats",
]


# ---------------------------------------------------------------------------- datasets
@runtime_checkable
class SizedDataset(Protocol):
    """Optional dataset capability: it knows how many problems it yields.

    ``n_problems`` (int, attribute or property) is the count ``problems(seed)`` yields; the
    benchmark's progress total and ``dataset_problems`` (results.json) use it instead of the
    ``n_problems`` knob (:func:`objm.commands.benchmark.run_benchmark`).
    """

    @property
    def n_problems(self) -> int: ...


@runtime_checkable
class IndexedDataset(SizedDataset, Protocol):
    """Optional dataset capability: problems numbered without building them.

    ``problem_id(k)`` (str) is the id of the ``k``-th problem ``problems(seed)`` yields, for
    ``0 <= k < n_problems``, for every seed, without building it. Sharding
    (:func:`objm.runs.sharding.numbered_ids`, ``shard=i/n``), resume and ``plot_problem`` use it; an
    ``n_problems`` that is not an int (or a bool) turns the capability off. Such a dataset usually
    also takes ``problems(seed, skip=ids)`` (ids not to build; check with
    ``accepts_keyword(dataset.problems, "skip")``).
    """

    def problem_id(self, index: int) -> str: ...


@runtime_checkable
class LabelledCropsDataset(Protocol):
    """Optional dataset capability: it lists its labelled crops without building problems.

    ``labelled_crops(seed)`` yields :class:`~objm.types.Crop` (label set) or
    :class:`~objm.types.ProblemFailure`; ``objm classify``/``objm tune``
    (:func:`objm.embedding.crops.dataset_crops`) use it instead of the crops of ``problems(seed)``.
    """

    def labelled_crops(self, seed: int) -> Iterator[Crop | ProblemFailure]: ...


@runtime_checkable
class FetchableDataset(Protocol):
    """Optional dataset capability: ``objm data fetch NAME --root DIR`` downloads its files.

    Checked on the dataset *class* (it is never constructed for fetching):
    ``isinstance(cls, FetchableDataset)`` (a class object carries its classmethods; so does
    ``issubclass``). ``fetch`` is a classmethod called as ``cls.fetch(root=root, **options)``;
    its keyword parameters are the command's ``KEY=VALUE`` options (``split`` included),
    read with :func:`inspect.signature`. It returns a summary ``dict`` (printed one
    ``key: value`` per line) or None.
    """

    @classmethod
    def fetch(cls, root: str | os.PathLike[str], **options: Any) -> dict[str, Any] | None: ...


# ---------------------------------------------------------------------------- segmenters
@runtime_checkable
class MaskSegmenter(Protocol):
    """Optional segmenter capability: full-image masks (the robot needs where each object is).

    ``masks(rgb, depth=None, camera=None)`` returns a list of H×W bool masks, one per
    object; a segmenter whose ``masks`` takes a ``seg`` keyword (or ``**kwargs``) also gets the
    simulator's segmentation buffer as object indices (``sim_ground_truth``); check with
    ``accepts_keyword(segmenter.masks, "seg", var_keyword=True)``. Called by
    :func:`objm_robots.perception.segment_masks`.
    """

    def masks(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None) -> list[np.ndarray]: ...


@runtime_checkable
class MaskCroppingSegmenter(Protocol):
    """Optional segmenter capability: its own crops of given masks.

    ``crops(rgb, masks)`` returns one :class:`~objm.types.Crop` per mask, in order (the
    segmenter's padding and background). Without it the robot's episode cuts crops with
    :func:`objm.method.cropping.crop_from_mask`.
    """

    def crops(self, rgb: np.ndarray, masks: Sequence[np.ndarray]) -> list[Crop]: ...


# ---------------------------------------------------------------------------- extractors
@runtime_checkable
class SignedExtractor(Protocol):
    """Optional extractor capability: the key of its embeddings in the on-disk cache.

    ``signature`` is a JSON-able dict naming the model, weights fingerprint, preprocessing and
    dtype: two extractors with equal signatures give equal features. Without it the embedding
    matchers derive one from the class and its options.
    """

    @property
    def signature(self) -> dict[str, Any]: ...


@runtime_checkable
class NamedModel(Protocol):
    """Optional extractor capability: ``model_id`` (str), the model's name, recorded in tuned prompt files."""

    @property
    def model_id(self) -> str: ...


@runtime_checkable
class TimedModelLoad(Protocol):
    """Optional extractor capability: ``load_seconds`` (float), time spent loading the model so far."""

    @property
    def load_seconds(self) -> float: ...


# ---------------------------------------------------------------------------- matchers
@runtime_checkable
class PreparingMatcher(Protocol):
    """Optional matcher capability: batched work over a chunk's unique crops.

    ``prepare(crops)`` (returns None) is called with the unique crops (by key) of the problems
    about to be matched, before their ``similarity``/``similarity_many`` calls, so those only
    look features up (``objm run`` per chunk; the robot episode with ``[*source, *target]``).
    """

    def prepare(self, crops: Sequence[Crop]) -> None: ...


@runtime_checkable
class BatchingMatcher(Protocol):
    """Optional matcher capability: a whole chunk of problems scored at once.

    ``similarity_many(problems)`` returns one array per problem, in order, each equal to
    ``similarity(p.source, p.target, p.labels)`` (``(len(p.target), len(p.source))``). ``objm
    run`` calls it per chunk after :meth:`PreparingMatcher.prepare`.
    """

    def similarity_many(self, problems: Sequence[MatchingProblem]) -> list[np.ndarray]: ...


@runtime_checkable
class SemanticMatcher(Protocol):
    """Optional matcher capability: a text side (CLIP-SemFeat, CLIP-Discrete).

    ``features(crops)``: ``(len(crops), d)`` float32 unit rows (image features);
    ``label_features(labels)``: ``(len(labels), d)`` float32 unit rows (each label's prompt
    embeddings, averaged and normalised); ``extractor``: the :class:`SemanticExtractor` behind
    them (``objm tune`` embeds candidate prompts with it). ``objm classify``/``objm tune``
    require it: ``isinstance(m, SemanticMatcher) and isinstance(m.extractor, SemanticExtractor)``.
    """

    @property
    def extractor(self) -> SemanticExtractor: ...
    def features(self, crops: Sequence[Crop]) -> np.ndarray: ...
    def label_features(self, labels: Sequence[str]) -> np.ndarray: ...


@runtime_checkable
class PromptedMatcher(Protocol):
    """Optional matcher capability: ``prompt_set``, the :class:`PromptSet` its label texts come from.

    ``objm classify`` records an example of its prompts; ``objm tune`` starts from it.
    """

    @property
    def prompt_set(self) -> PromptSet: ...


@runtime_checkable
class SelfAssigningMatcher(Protocol):
    """Optional matcher capability: the matcher's rule decides the assignment itself.

    ``matcher_assignment(similarity)`` gets the matrix the matcher returned for a problem
    and returns the ``(n_target,)`` int assignment (-1 = unmatched), or None to leave it to
    the configured assigner (e.g. an option that selects assigner-based behaviour). Honoured by
    :func:`objm.method.assignment.assign_problem` before the assigner is asked.
    """

    def matcher_assignment(self, similarity: np.ndarray) -> np.ndarray | None:
        """The matcher's own assignment from its ``S``, or None (the assigner decides)."""
        ...


@runtime_checkable
class VocabularyMatcher(Protocol):
    """Optional semantic-matcher capability: label directions from an open vocabulary, not the dataset.

    ``open_vocabulary``: the :class:`objm.method.vocabulary.Vocabulary` its labels come from
    (``labels=vocabulary`` or ``auto``), or None when they are the dataset's (``present``, ``all``);
    ``vocabulary_labels(crops)``: the labels it would score those crops against (every vocabulary
    name, or ``labels=auto``'s set pooled over those crops, read once, chunk by chunk; no ground
    truth is read). ``objm classify`` classifies against them (open-vocabulary top-1/top-5).
    """

    @property
    def open_vocabulary(self) -> Any: ...
    def vocabulary_labels(self, crops: Iterable[Crop]) -> list[str]: ...


# ---------------------------------------------------------------------------- assigners
@runtime_checkable
class SourceAssigner(Protocol):
    """Optional assigner capability: reading ``S`` per source column.

    ``direction`` is ``"target"`` or ``"source"``; with ``"source"``, ``assign_sources(S)``
    returns ``(n_source,)`` int: the target each source takes (-1 = none), and ``assign(S)``
    still returns the ``(n_target,)`` projection (:func:`objm.method.assignment.targets_from_sources`). Honoured by
    :func:`objm.method.assignment.assign_problem`.
    """

    direction: str

    def assign_sources(self, similarity: np.ndarray) -> np.ndarray:
        """Per source, its target index or -1."""
        ...


# ---------------------------------------------------------------------------- model-backed, stats
@runtime_checkable
class ModelBacked(Protocol):
    """Optional capability of a matcher or extractor built on pretrained weights.

    ``weights_identity`` (str, or None where the configured backbone has no weights) names the
    weights actually loaded (``random`` for random initialisation); recorded as ``weights`` in
    results.json (``"none"`` for a plugin without the capability or with None).
    """

    @property
    def weights_identity(self) -> str | None: ...


@runtime_checkable
class ModelBackedClass(Protocol):
    """Optional capability of a matcher or extractor *class*: which weights a config selects.

    ``cls.weights_identity_for(**config)`` (a classmethod: nothing is built or loaded) returns
    the identity of the weights that config would load, or None for a config with a weight-free
    backbone. ``objm models list/fetch`` call it with the shipped config; a visual matcher calls
    its extractor's. Check on the class: ``isinstance(cls, ModelBackedClass)``.
    """

    @classmethod
    def weights_identity_for(cls, **config: Any) -> str | None: ...


@runtime_checkable
class ReportsStats(Protocol):
    """Optional capability of a matcher or dataset: counters for results.json.

    ``stats()`` returns a JSON-able dict, e.g. ``crops_embedded`` and ``cache_hits``
    (matchers; copied into results.json and ``matcher_stats``) or a dataset's own counts.
    """

    def stats(self) -> dict[str, Any]: ...
