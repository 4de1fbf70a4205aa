"""The Python API of a robot's matching step: :class:`Matcher` (``objm.Matcher``).

::

    import objm
    m = objm.Matcher.from_config(["matcher=clip_semfeat", "prompts=file", "prompts.path=tuned.yaml"])
    result = m.match(goal_rgb, goal_masks, current_rgb, current_masks, labels=["mug", "bowl"])
    for goal, current, score in result.pairs:
        ...

:meth:`Matcher.from_config` composes the very config ``objm run`` composes (``conf/run.yaml``:
``matcher``, ``prompts``, ``assigner``, ``device``, ``fidelity.*`` and any other override), with
``dataset=folder`` for the crop settings (``dataset.padding``, ``dataset.square``,
``dataset.background``, ``dataset.min_area``), so one pair matched here equals that pair run as
``objm run dataset=folder``. ``segmenter=<name>`` adds a segmenter (:meth:`Matcher.segment`).
The model is built once; each call embeds its crops through the embedding cache (a crop seen
before costs a cache read), under a lock, so threads (the service's) never run two forward
passes into one model at once.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Sequence

import numpy as np

from objm.deploy.inputs import CropSettings, check_image, check_labels, check_masks, cut_crops
from objm.deploy.result import MatchResult, Pair
from objm.errors import ConfigError
from objm.protocols import (BatchingMatcher, MaskSegmenter, PreparingMatcher, ReportsStats, SemanticMatcher,
                            VocabularyMatcher)
from objm.types import MatchingProblem

__all__ = ["Matcher", "MatchResult", "Pair", "compose_match_config", "match_overrides", "LABEL_FREE_HINT"]

#: The config ``objm match`` composes (``objm run``'s) and its job name (``outputs/match/<date_time>``).
CONFIG_NAME, JOB_NAME = "run", "match"
def _check_labels_before_weights(node: Any, name: str, labels: Sequence[str] | None) -> None:
    """A semantic matcher (a text side) given no labels and no open vocabulary: the one-line error
    :meth:`Matcher.match` would give, said before its weights are looked up (a missing-weights
    error would otherwise hide it, and fetching weights would not help)."""
    from objm.registry import load_plugin

    if labels or str(node.get("labels", "present")) in ("vocabulary", "auto"):
        return
    try:
        plugin = load_plugin("matcher", name)
    except Exception:  # an unknown matcher: building it says so, with its did-you-mean
        return
    if callable(getattr(plugin, "label_features", None)):  # the SemanticMatcher capability, read off the class
        raise ConfigError(f"matcher {name!r} compares objects through text labels and none were given",
                          hint=LABEL_FREE_HINT)


LABEL_FREE_HINT = ("pass labels (objm match --labels mug,bowl, or a prompt file), use an open vocabulary "
                   "(matcher.labels=vocabulary), or use a visual matcher (matcher=clip_visual, colour_hist, resnet50_g …)")


def match_overrides(overrides: Sequence[str]) -> list[str]:
    """``objm run``'s overrides for one pair: the folder dataset's crop settings, ``segmenter=`` added."""
    out = ["dataset=folder"]
    for ov in overrides:
        if not isinstance(ov, str):
            raise ConfigError(f"overrides must be strings such as 'matcher=colour_hist', got {ov!r}")
        key = ov.split("=", 1)[0].lstrip("+~")
        if key == "dataset":
            raise ConfigError(f"{ov!r}: a match cuts crops with the folder dataset's settings; the dataset cannot "
                              "be chosen", hint="set dataset.padding=…, dataset.square=true, dataset.min_area=… instead")
        # objm run has no segmenter group in its defaults list: a choice of one adds it.
        out.append(f"+{ov}" if ov.startswith("segmenter=") else ov)
    return out


def compose_match_config(overrides: Sequence[str] | None = None) -> tuple[Any, str]:
    """The composed config of one match, and the default output directory (``outputs/match/<date_time>``).

    Raises:
        ConfigError: an unknown option, key or value (one line, as ``objm run`` says it).
    """
    from omegaconf import OmegaConf

    from objm.config.compose import compose
    from objm.config.hydra_errors import translate_hydra_error
    from objm.config.paths import check_paths, fill_in_paths

    cfg = compose(CONFIG_NAME, match_overrides(list(overrides or [])), job_name=JOB_NAME, with_hydra=True)
    check_paths(cfg)
    try:
        out_dir = str(cfg.hydra.run.dir)
        cfg = fill_in_paths(OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]))
    except Exception as exc:  # an unresolvable interpolation
        raise translate_hydra_error(exc) from exc
    return cfg, out_dir


def _prompt_file_labels(cfg: Any) -> list[str] | None:
    """The labels of the configured prompt file (``prompts=file prompts.path=…``), or None."""
    node = cfg.get("prompts")
    path = node.get("path") if node is not None else None
    if not path:
        return None
    from objm.prompts.file_format import read_prompt_file, resolve_path

    return list(read_prompt_file(resolve_path(str(path))).labels) or None


class Matcher:
    """A loaded matcher and assigner for one goal/current pair at a time (see the module docstring).

    Args:
        matcher: an ``objm.matchers`` plugin object.
        assigner: an ``objm.assigners`` plugin object.
        crops: how objects are cut out of the images.
        labels: the default label vocabulary (a call's ``labels`` wins); None: label-free.
        segmenter: an ``objm.segmenters`` plugin object for :meth:`segment`, or None.
        names: the plugins' names (``matcher``, ``assigner``, ``segmenter``, ``prompts``), for records.
        config: the resolved config behind them (``GET /config``, ``matches.json``).
        overrides: the overrides it was composed from.
    """

    def __init__(self, matcher: Any, assigner: Any, *, crops: CropSettings | None = None,
                 labels: Sequence[str] | None = None, segmenter: Any = None, names: dict[str, str] | None = None,
                 config: dict[str, Any] | None = None, overrides: Sequence[str] = ()) -> None:
        self.matcher, self.assigner, self.segmenter = matcher, assigner, segmenter
        self.crops = crops or CropSettings()
        self.labels = check_labels(list(labels), "labels") if labels is not None else None
        self.names = dict(names or {"matcher": type(matcher).__name__, "assigner": type(assigner).__name__})
        self.config = dict(config or {})
        self.overrides = list(overrides)
        self.output_dir: str | None = None  # the default output directory of objm match (from_config)
        self._lock = threading.Lock()  # one forward pass at a time into the model
        self._segment_lock = threading.Lock()
        self.calls = 0

    @classmethod
    def from_config(cls, overrides: Sequence[str] | None = None, *, labels: Sequence[str] | None = None,
                    labels_required: bool = False) -> "Matcher":
        """Build the matcher ``objm run`` would build from these overrides (the model loads now, once).

        Args:
            overrides: Hydra overrides, e.g. ``["matcher=clip_semfeat", "prompts=file", "prompts.path=tuned.yaml"]``;
                ``segmenter=depth_tabletop`` adds a segmenter.
            labels: the default label vocabulary; None: the prompt file's labels when ``prompts.path``
                is set, else none (label-free).
            labels_required: no call will bring labels of its own (``objm match``): a semantic matcher
                without labels or an open vocabulary is an error now, before its weights are looked up.

        Raises:
            ConfigError: a bad override or option (one line); WeightsMissingError: absent weights.
        """
        from omegaconf import OmegaConf

        from objm.config.compose import plugin_name
        from objm.config.knobs import validate_knobs
        from objm.config.plugins import build_plugin

        overrides = list(overrides or [])
        cfg, out_dir = compose_match_config(overrides)
        validate_knobs(cfg)
        crops = CropSettings.from_config(cfg.dataset)
        if labels is None:
            labels = _prompt_file_labels(cfg)
        segmenter = build_plugin("segmenter", cfg.segmenter) if cfg.get("segmenter") is not None else None
        names = {"matcher": plugin_name(cfg.matcher, "matcher"), "assigner": plugin_name(cfg.assigner, "assigner")}
        if cfg.get("prompts") is not None:
            names["prompts"] = plugin_name(cfg.prompts, "prompts")
        if segmenter is not None:
            names["segmenter"] = plugin_name(cfg.segmenter, "segmenter")
        resolved = {k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
                    for k in ("matcher", "assigner", "prompts", "segmenter", "device", "fidelity")
                    if cfg.get(k) is not None}
        if labels_required:
            _check_labels_before_weights(cfg.matcher, names["matcher"], labels)
        self = cls(build_plugin("matcher", cfg.matcher), build_plugin("assigner", cfg.assigner), crops=crops,
                   labels=labels, segmenter=segmenter, names=names, config=resolved, overrides=overrides)
        self.output_dir = out_dir
        return self

    # ------------------------------------------------------------------ matching
    def match(self, goal_rgb: np.ndarray, goal_masks: Any, current_rgb: np.ndarray, current_masks: Any,
              labels: Sequence[str] | None = None) -> MatchResult:
        """Match the goal image's objects to the current image's.

        Args:
            goal_rgb: H×W×3 uint8 RGB of the goal scene.
            goal_masks: its objects: a list of H×W bool masks, or an N×H×W bool array.
            current_rgb: H'×W'×3 uint8 RGB of the current scene.
            current_masks: its objects, the same way.
            labels: the class names that may be present (semantic matchers need them); None: the
                matcher's default (``from_config(labels=…)``, the prompt file's).

        Returns:
            A :class:`~objm.deploy.result.MatchResult`; indices refer to the masks as given.

        Raises:
            DataError: a bad image, mask or label list (one line naming the argument).
            ConfigError: a semantic matcher and no labels.
        """
        started = time.perf_counter()
        goal_rgb, current_rgb = check_image("goal_rgb", goal_rgb), check_image("current_rgb", current_rgb)
        goal = check_masks("goal_masks", goal_masks, goal_rgb.shape, "goal_rgb")
        current = check_masks("current_masks", current_masks, current_rgb.shape, "current_rgb")
        vocabulary = check_labels(labels) if labels is not None else self.labels
        self._check_vocabulary(vocabulary)
        checked = time.perf_counter()
        goal_crops = cut_crops("goal", goal_rgb, goal, self.crops)
        current_crops = cut_crops("current", current_rgb, current, self.crops)
        kept_g = [i for i, c in enumerate(goal_crops) if c is not None]
        kept_c = [j for j, c in enumerate(current_crops) if c is not None]
        problem = MatchingProblem(id="deploy", source=[current_crops[j] for j in kept_c],
                                  target=[goal_crops[i] for i in kept_g], labels=list(vocabulary or []))
        cut = time.perf_counter()
        with self._lock:
            s, assignment, by_source = self._assign(problem)
            self.calls += 1
        done = time.perf_counter()
        similarity = np.full((len(goal), len(current)), np.nan, dtype=np.float32)
        similarity[np.ix_(kept_g, kept_c)] = s
        if by_source is not None:  # assigner.direction=source: each current object takes a goal
            found = [(kept_g[int(t)], kept_c[j]) for j, t in enumerate(by_source) if t >= 0]
        else:
            found = [(kept_g[t], kept_c[int(a)]) for t, a in enumerate(assignment) if a >= 0]
        pairs = tuple(Pair(g, c, float(similarity[g, c])) for g, c in sorted(found))
        paired_g, paired_c = {p.goal for p in pairs}, {p.current for p in pairs}
        return MatchResult(
            pairs=pairs,
            unmatched_goal=tuple(i for i in range(len(goal)) if i not in paired_g),
            unmatched_current=tuple(j for j in range(len(current)) if j not in paired_c),
            similarity=similarity, goal_crops=tuple(goal_crops), current_crops=tuple(current_crops),
            skipped_goal=tuple(i for i, c in enumerate(goal_crops) if c is None),
            skipped_current=tuple(j for j, c in enumerate(current_crops) if c is None),
            labels=tuple(vocabulary or ()), areas_goal=tuple(int(m.sum()) for m in goal),
            areas_current=tuple(int(m.sum()) for m in current),
            seconds={"check": checked - started, "crops": cut - checked, "match": done - cut,
                     "total": time.perf_counter() - started})

    def _check_vocabulary(self, labels: list[str] | None) -> None:
        """A semantic matcher needs labels, unless it brings its own open vocabulary (``matcher.labels=vocabulary``)."""
        own = isinstance(self.matcher, VocabularyMatcher) and self.matcher.open_vocabulary is not None
        if not labels and not own and isinstance(self.matcher, SemanticMatcher):
            raise ConfigError(f"matcher {self.names.get('matcher')!r} compares objects through text labels and none "
                              "were given", hint=LABEL_FREE_HINT)

    def _assign(self, problem: MatchingProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """S, the assignment and (per source) the source assignment: what ``objm run`` computes for a problem."""
        from objm.method.assignment import assign_problem
        from objm.method.match import check_similarity

        n_t, n_s = len(problem.target), len(problem.source)
        if n_t == 0 or n_s == 0:  # nothing to match on one side
            return np.zeros((n_t, n_s), np.float32), np.full(n_t, -1, np.int64), None
        crops = list({c.key: c for c in (*problem.source, *problem.target)}.values())
        if isinstance(self.matcher, PreparingMatcher):
            self.matcher.prepare(crops)
        if isinstance(self.matcher, BatchingMatcher):
            s = self.matcher.similarity_many([problem])[0]
        else:
            s = self.matcher.similarity(problem.source, problem.target, problem.labels)
        s = check_similarity(s, problem, f"matcher {self.names.get('matcher')!r}")
        assignment, by_source = assign_problem(self.matcher, self.assigner, s)
        return np.asarray(s, dtype=np.float32), np.asarray(assignment, dtype=np.int64), by_source

    # ------------------------------------------------------------------ segmentation
    def segment(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None) -> list[np.ndarray]:
        """Object masks of an image from the configured segmenter (``segmenter=depth_tabletop``).

        Args:
            rgb: H×W×3 uint8 RGB.
            depth: H×W metres, where the segmenter needs it.
            camera: its camera (:class:`~objm.deploy.camera.PinholeCamera`), where it needs one.

        Returns:
            H×W bool masks, in the segmenter's order.

        Raises:
            ConfigError: no segmenter configured.
        """
        from objm.method.cropping import paste_mask

        if self.segmenter is None:
            raise ConfigError("no segmenter is configured", hint="add segmenter=depth_tabletop, or pass masks")
        rgb = check_image("rgb", rgb)
        with self._segment_lock:
            if isinstance(self.segmenter, MaskSegmenter):
                masks = list(self.segmenter.masks(rgb, depth, camera))
            else:
                masks = [paste_mask(c, rgb.shape) for c in self.segmenter.segment(rgb, depth, camera)]
        return [np.asarray(m, dtype=bool) for m in masks]

    # ------------------------------------------------------------------ description
    def describe(self) -> dict[str, Any]:
        """What this matcher is: plugin names, the resolved config, crop settings, labels, weights."""
        from objm.runs.header import weights_identity

        return {"names": dict(self.names), "overrides": list(self.overrides), "config": self.config,
                "crops": self.crops.as_dict(), "labels": list(self.labels or []),
                "weights": weights_identity(self.matcher)}

    def stats(self) -> dict[str, Any]:
        """Counters: matches served, and the matcher's own (``crops_embedded``, ``cache_hits`` …)."""
        own = self.matcher.stats() if isinstance(self.matcher, ReportsStats) else {}
        return {"matches": self.calls, **(dict(own) if isinstance(own, dict) else {})}
