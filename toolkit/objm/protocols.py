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

Capabilities (defined in :mod:`objm.capabilities`, re-exported here): datasets
  :class:`SizedDataset`, :class:`IndexedDataset`, :class:`LabelledCropsDataset`, :class:`FetchableDataset`;
  matchers :class:`PreparingMatcher`, :class:`BatchingMatcher`, :class:`SemanticMatcher`,
  :class:`PromptedMatcher`, :class:`SelfAssigningMatcher`, :class:`VocabularyMatcher`; assigners
  :class:`SourceAssigner`; segmenters
  :class:`MaskSegmenter`, :class:`MaskCroppingSegmenter`; prompt sets :class:`DescribedPromptSet`
  (defined here: it refines :class:`PromptSet`); model-backed plugins :class:`ModelBacked`,
  :class:`ModelBackedClass`, :class:`SignedExtractor`, :class:`NamedModel`, :class:`TimedModelLoad`;
  any plugin :class:`ReportsStats`. (:mod:`objm.method.assignment` re-exports the two assignment
  capabilities too.)

This module imports nothing but the standard library at run time (no numpy, no plugin).
"""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Any, Callable, Iterator, Protocol, Sequence, runtime_checkable

from objm.capabilities import (BatchingMatcher, FetchableDataset, IndexedDataset, LabelledCropsDataset,
                               MaskCroppingSegmenter, MaskSegmenter, ModelBacked, ModelBackedClass, NamedModel,
                               PreparingMatcher, PromptedMatcher, ReportsStats, SelfAssigningMatcher,
                               SemanticMatcher, SignedExtractor, SizedDataset, SourceAssigner, TimedModelLoad,
                               VocabularyMatcher)

if TYPE_CHECKING:  # annotations only
    import numpy as np

    from objm.types import Crop, MatchingProblem

__all__ = [
    "Dataset", "SizedDataset", "IndexedDataset", "LabelledCropsDataset", "FetchableDataset",
    "Segmenter", "MaskSegmenter", "MaskCroppingSegmenter",
    "Extractor", "SemanticExtractor", "SignedExtractor", "NamedModel", "TimedModelLoad",
    "PromptSet", "DescribedPromptSet",
    "Matcher", "PreparingMatcher", "BatchingMatcher", "SemanticMatcher", "PromptedMatcher",
    "SelfAssigningMatcher", "VocabularyMatcher", "Assigner", "SourceAssigner", "RobotBackend",
    "ModelBacked", "ModelBackedClass", "ReportsStats",
    "KIND_PROTOCOLS", "accepts_keyword",
]


# ---------------------------------------------------------------------------- datasets
@runtime_checkable
class Dataset(Protocol):
    """An ``objm.datasets`` plugin: a source of matching problems.

    Called by ``objm run`` (:mod:`objm.commands.benchmark` via :mod:`objm.runs.sharding`), ``objm classify``
    and ``objm tune`` (:mod:`objm.embedding.crops`).

    ``classes`` are the dataset's K labels (``MatchingProblem.labels``, the ``-K`` label set),
    a list of str (a property or a plain attribute). ``problems(seed)`` yields the problems in a
    fixed order decided by ``seed`` alone: :class:`~objm.types.MatchingProblem`, or a
    :class:`~objm.types.ProblemFailure` for one that could not be built (the run records it
    and goes on). Problem ids are unique within a dataset config.
    """

    @property
    def classes(self) -> list[str]: ...
    def problems(self, seed: int) -> Iterator[MatchingProblem]: ...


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


# ---------------------------------------------------------------------------- assigners
@runtime_checkable
class Assigner(Protocol):
    """An ``objm.assigners`` plugin: a matching from a similarity matrix.

    ``assign(similarity)``: ``similarity`` float ``(n_target, n_source)``; returns an int
    array of shape ``(n_target,)``: per target the index of its source, or ``-1`` = unmatched.
    Called through :func:`objm.method.assignment.assign_problem` (which also honours
    :class:`SelfAssigningMatcher`/:class:`SourceAssigner`).
    """

    def assign(self, similarity: np.ndarray) -> np.ndarray: ...


# ---------------------------------------------------------------------------- robot
@runtime_checkable
class RobotBackend(Protocol):
    """An ``objm.robots`` plugin: a robot at a table, with an overhead RGB-D camera (``pybullet_panda``).

    Everything the rearrangement task (:mod:`objm_robots.tasks.rearrange`), the policy, the
    episode and the runner ask of a robot; none of them sees a simulator client. Positions are
    world metres, yaws radians.

    Episode: ``reset(catalogue, table, *, record=False)`` starts a fresh scene and returns the
    world the task arranges objects in (the simulator's own scene builder); ``close()`` frees it.
    ``settle_objects(bodies, seconds)`` makes ``bodies`` the scene's objects and lets them come to
    rest (fixing the centre of each new one); ``settle(seconds=0.5, *, until_still=True)`` runs
    physics. Ground truth: ``object_pose(body) -> (centre (3,), yaw)``;
    ``visible_fractions(bodies, seg)``, per body the fraction of its pixels an overhead ``seg``
    shows.

    Sensing: ``observe(*, shadows=None)``, the overhead ``Render`` (``rgb``, ``depth``, ``seg`` of
    body ids, ``camera``); ``camera``, that camera; ``table``, the episode's table.

    Acting: ``plan_grasp(depth, mask, camera, table_z)`` a ``Grasp`` or None; ``pick(position,
    yaw, opening)`` True when something is held (a miss opens the hand again);
    ``place(position, yaw, release_width)`` True when put down (a refused place lets go where the
    hand is); ``home()`` tucks the arm out of the camera's view; ``failure`` says why the last
    ``plan_grasp``/``pick``/``place`` failed; ``reachable(x, y)`` a bool array.

    Record: ``timer`` (stage seconds: ``physics``, ``rendering``, ``perception``, ``planning``…),
    ``steps`` (physics steps this episode), ``frames``/``wrist_frames`` (video frames with
    ``record``), ``video_fps``.
    """

    @property
    def camera(self) -> Any: ...
    @property
    def table(self) -> Any: ...
    @property
    def failure(self) -> str | None: ...
    @property
    def timer(self) -> Any: ...
    @property
    def steps(self) -> int: ...
    @property
    def frames(self) -> list[np.ndarray]: ...
    @property
    def wrist_frames(self) -> list[np.ndarray]: ...
    @property
    def video_fps(self) -> float: ...
    def reset(self, catalogue: Any, table: Any, *, record: bool = False) -> Any: ...
    def close(self) -> None: ...
    def settle_objects(self, bodies: Sequence[int], seconds: float) -> None: ...
    def settle(self, seconds: float = 0.5, *, until_still: bool = True) -> None: ...
    def object_pose(self, body: int) -> tuple[np.ndarray, float]: ...
    def visible_fractions(self, bodies: Sequence[int], seg: np.ndarray) -> list[float]: ...
    def observe(self, *, shadows: bool | None = None) -> Any: ...
    def plan_grasp(self, depth: np.ndarray, mask: np.ndarray, camera: Any, table_z: float) -> Any: ...
    def pick(self, position: Sequence[float], yaw: float, opening: float) -> bool: ...
    def place(self, position: Sequence[float], yaw: float, release_width: float) -> bool: ...
    def home(self) -> bool: ...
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
