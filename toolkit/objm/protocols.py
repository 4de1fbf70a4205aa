"""The declared plugin contracts (DESIGN.md, "Contracts"): one Protocol per plugin kind, plus
small capability protocols for the optional parts a plugin may have.

Every protocol is :func:`typing.runtime_checkable`, so callers test a capability with
``isinstance(plugin, Capability)`` instead of probing attributes. Such a check only sees
whether the members *exist* (and, for methods, are not None); it does not check their
signatures, and on Python 3.11 it reads properties (``weights_identity``…) to do so. A keyword
that an implementation may or may not take (``problems(seed, skip=…)``, a segmenter's
``masks(…, seg=…)``) cannot be a protocol: ask :func:`accepts_keyword`.

Kinds (:data:`KIND_PROTOCOLS`, keyed like :data:`objm.registry.KINDS`): :class:`Dataset`,
:class:`Segmenter`, :class:`Extractor` (:class:`SemanticExtractor` adds texts), :class:`PromptSet`,
:class:`Matcher`, :class:`Assigner`, :class:`RobotBackend`.

Capabilities: datasets :class:`SizedDataset`, :class:`IndexedDataset`,
:class:`LabelledCropsDataset`, :class:`FetchableDataset`; matchers :class:`PreparingMatcher`,
:class:`BatchingMatcher`, :class:`SemanticMatcher`, :class:`PromptedMatcher`; segmenters
:class:`MaskSegmenter`, :class:`MaskCroppingSegmenter`; prompt sets :class:`DescribedPromptSet`;
model-backed plugins :class:`ModelBacked`, :class:`ModelBackedClass`, :class:`SignedExtractor`,
:class:`NamedModel`, :class:`TimedModelLoad`; any plugin :class:`ReportsStats`. The assignment
capabilities ``SelfAssigningMatcher`` and ``SourceAssigner`` live in :mod:`objm.method.assignment`
(not re-exported here, so that importing this module stays free of scipy).

This module imports nothing but the standard library at run time (no numpy, no plugin).
"""

from __future__ import annotations

import inspect
import os
from typing import TYPE_CHECKING, Any, Callable, Iterator, Protocol, Sequence, runtime_checkable

if TYPE_CHECKING:  # annotations only
    import numpy as np

    from objm.types import Crop, MatchingProblem, ProblemFailure

__all__ = [
    "Dataset", "SizedDataset", "IndexedDataset", "LabelledCropsDataset", "FetchableDataset",
    "Segmenter", "MaskSegmenter", "MaskCroppingSegmenter",
    "Extractor", "SemanticExtractor", "SignedExtractor", "NamedModel", "TimedModelLoad",
    "PromptSet", "DescribedPromptSet",
    "Matcher", "PreparingMatcher", "BatchingMatcher", "SemanticMatcher", "PromptedMatcher",
    "Assigner", "RobotBackend",
    "ModelBacked", "ModelBackedClass", "ReportsStats",
    "KIND_PROTOCOLS", "accepts_keyword",
]


# ---------------------------------------------------------------------------- datasets
@runtime_checkable
class Dataset(Protocol):
    """An ``objm.datasets`` plugin: a source of matching problems.

    Called by ``objm run`` (:mod:`objm.commands.benchmark` via :mod:`objm.runs.sharding`), ``objm classify``
    and ``objm tune`` (:mod:`objm.commands.crops`).

    ``classes`` are the dataset's K labels (``MatchingProblem.labels``, the ``-K`` label set),
    a list of str (a property or a plain attribute). ``problems(seed)`` yields the problems in a
    fixed order decided by ``seed`` alone: :class:`~objm.types.MatchingProblem`, or a
    :class:`~objm.types.ProblemFailure` for one that could not be built (the run records it
    and goes on). Problem ids are unique within a dataset config.
    """

    @property
    def classes(self) -> list[str]: ...
    def problems(self, seed: int) -> Iterator[MatchingProblem]: ...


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
    (:func:`objm.commands.crops.dataset_crops`) use it instead of the crops of ``problems(seed)``.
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
class Segmenter(Protocol):
    """An ``objm.segmenters`` plugin: objects of an image as crops.

    ``segment(rgb, depth=None, camera=None)``: ``rgb`` H×W×3 uint8, ``depth`` H×W float
    metres, ``camera`` the simulator's camera (intrinsics ``K``, ``near``/``far``); returns a
    list of :class:`~objm.types.Crop` (labels unknown: None). The robot (:mod:`objm_robots`)
    calls it where the segmenter has no :class:`MaskSegmenter` capability.
    """

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None) -> list[Crop]: ...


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
class Extractor(Protocol):
    """An ``objm.extractors`` plugin: image features.

    ``encode_images(crops)`` returns a float ``(len(crops), d)`` array (not necessarily
    normalised; the matchers normalise). Called by the embedding matchers (through the
    embedding cache).
    """

    def encode_images(self, crops: Sequence[Crop]) -> np.ndarray: ...


@runtime_checkable
class SemanticExtractor(Extractor, Protocol):
    """An extractor with a text tower (CLIP): images and texts in one embedding space.

    ``encode_texts(texts)`` returns a float ``(len(texts), d)`` array, ``d`` that of
    ``encode_images``. The semantic matchers, ``objm classify`` and ``objm tune`` call it.
    """

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray: ...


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


# ---------------------------------------------------------------------------- prompt sets
@runtime_checkable
class PromptSet(Protocol):
    """An ``objm.prompts`` plugin: the text prompts of a label.

    ``prompts(label)`` returns a non-empty list of str; a label with several prompts uses the
    normalised mean of their embeddings (DESIGN.md). Called by the semantic matchers,
    ``objm classify`` and ``objm tune``.
    """

    def prompts(self, label: str) -> list[str]: ...


@runtime_checkable
class DescribedPromptSet(PromptSet, Protocol):
    """Optional prompt-set capability: prompts made of descriptions × templates.

    ``descriptions(label)`` and ``templates_for(label)`` (lists of str; each template has one
    ``{}``) give the parts whose products are ``prompts(label)``; ``objm tune`` starts its
    candidates from them (:func:`objm.prompts.tuning.current_candidates`).
    """

    def descriptions(self, label: str) -> list[str]: ...
    def templates_for(self, label: str) -> list[str]: ...


# ---------------------------------------------------------------------------- matchers
@runtime_checkable
class Matcher(Protocol):
    """An ``objm.matchers`` plugin: how alike each goal object is to each current object.

    ``similarity(source, target, labels)``: ``source`` the current scene's crops, ``target``
    the goal's, ``labels`` the dataset's K labels; returns a float array of shape
    ``(len(target), len(source))`` (targets × sources; higher = more alike), which an
    :class:`Assigner` turns into a matching. Called by ``objm run`` and the robot episode.
    """

    def similarity(self, source: Sequence[Crop], target: Sequence[Crop], labels: Sequence[str]) -> np.ndarray: ...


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


# ---------------------------------------------------------------------------- assigners
@runtime_checkable
class Assigner(Protocol):
    """An ``objm.assigners`` plugin: a matching from a similarity matrix.

    ``assign(similarity)``: ``similarity`` float ``(n_target, n_source)``; returns an int
    array of shape ``(n_target,)``: per target the index of its source, or ``-1`` = unmatched.
    Called through :func:`objm.method.assignment.assign_problem` (which also honours
    ``SelfAssigningMatcher``/``SourceAssigner``).
    """

    def assign(self, similarity: np.ndarray) -> np.ndarray: ...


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


# ---------------------------------------------------------------------------- robot
@runtime_checkable
class RobotBackend(Protocol):
    """An ``objm.robots`` plugin: the simulated robot at a table (``pybullet_panda``).

    The methods the rearrangement task (:mod:`objm_robots.tasks.rearrange`), the policy, the
    episode and the runner call today; positions are world metres, yaws radians:

    - ``reset(catalogue, table, *, record=False)``: a fresh simulation; returns the ``World``
      the task arranges objects in; ``close()`` frees it;
    - ``activate(bodies)``: those bodies are the dynamic objects; ``settle(seconds=0.5, *,
      until_still=True)`` steps physics;
    - ``observe()``: the overhead RGB-D ``Render`` (``rgb``, ``depth``, ``seg``, ``camera``);
      ``render(camera, *, shadows=None)`` from any camera;
    - ``home()``, ``pick(position, yaw, opening)``, ``place(position, yaw, release_width)``:
      motions, each True on success; ``plan_grasp(depth, mask, camera, table_z)`` a ``Grasp``
      or None; ``reachable(x, y)`` a bool array.

    Members still reached directly (not part of this contract yet): ``client`` (the raw
    pybullet client: object poses are read with ``body_centre(env.client, …)``), ``camera``,
    ``world``, ``timer``, ``gripper``, ``motion``, ``arm``, ``grasp_failure``, ``frames``,
    ``wrist_frames``, ``steps``, ``time_step``, ``video_every``. Target set (issue 13, point 4):
    reset, observe, pick, place, an object-pose query and close, with tasks never touching a
    pybullet client.
    """

    def reset(self, catalogue: Any, table: Any, *, record: bool = False) -> Any: ...
    def close(self) -> None: ...
    def activate(self, bodies: Sequence[int]) -> None: ...
    def settle(self, seconds: float = 0.5, *, until_still: bool = True) -> None: ...
    def observe(self) -> Any: ...
    def render(self, camera: Any, *, shadows: bool | None = None) -> Any: ...
    def home(self) -> bool: ...
    def plan_grasp(self, depth: np.ndarray, mask: np.ndarray, camera: Any, table_z: float) -> Any: ...
    def pick(self, position: Sequence[float], yaw: float, opening: float) -> bool: ...
    def place(self, position: Sequence[float], yaw: float, release_width: float) -> bool: ...
    def reachable(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...


#: Plugin kind (as :data:`objm.registry.KINDS`) → the protocol its plugins satisfy.
KIND_PROTOCOLS: dict[str, type] = {"dataset": Dataset, "segmenter": Segmenter, "extractor": Extractor,
                                  "prompts": PromptSet, "matcher": Matcher, "assigner": Assigner,
                                  "robot": RobotBackend}


def accepts_keyword(fn: Callable[..., Any], name: str, *, var_keyword: bool = False) -> bool:
    """Whether ``fn`` can be called with keyword ``name`` (e.g. ``problems(seed, skip=…)``).

    Args:
        fn: a function or bound method.
        name: the keyword.
        var_keyword: also True when ``fn`` takes ``**kwargs`` (the robot's ``masks(…, seg=…)``
            check does; the datasets' ``skip`` check does not).

    Returns:
        False also where ``fn`` has no inspectable signature.
    """
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    p = params.get(name)
    if p is not None and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
        return True
    return var_keyword and any(q.kind is q.VAR_KEYWORD for q in params.values())
