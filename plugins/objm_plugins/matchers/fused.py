"""Fused visual–semantic matching: a weighted sum of other matchers' similarities, each normalised per problem.

The paper's Table I has visual features winning same-instance settings and semantic features
winning cross-instance ones. ``fused`` combines any matchers ("parts")::

    objm run matcher=fused matcher.parts=[clip_visual,clip_semfeat] matcher.weights=[0.5,0.5]

``S = Σ_i w_i · norm(S_i)``, where ``S_i`` is part i's ``(n_target, n_source)`` matrix of the
problem and ``norm`` is applied to each problem's matrix on its own (``normalise``):

- ``zscore`` (default): ``(S_i − mean(S_i)) / std(S_i)`` over the matrix's entries (population
  standard deviation), so parts on different scales (CLIP-SemFeat's ~0.001–0.01, cosines near 1)
  weigh as their weights say;
- ``minmax``: ``(S_i − min(S_i)) / (max(S_i) − min(S_i))``, into [0, 1];
- ``none``: ``S_i`` as it is.

A matrix with no spread (all entries equal, e.g. 1×1) carries no preference and becomes zeros
under ``zscore`` and ``minmax``. Only the order of ``S`` matters to the assigners objm ships, so
``weights=[1,0]`` assigns exactly as the first part alone; a part weighted 0 is built (its config is
checked) but not computed.

Parts are built through the registry, each from ``part_args.<name>`` (its own options:
``matcher.part_args.clip_semfeat.labels=all``; conf/matcher/fused.yaml composes the shipped config
of ``clip_visual`` and ``clip_semfeat`` there, their model options pointing at the fused
matcher's), and the fused matcher's model options (``allow_random_weights``, ``device``,
``batch_size``, ``num_workers``, ``precision``, ``background``, ``cache``) for every part that
takes them and whose ``part_args`` do not set them. Parts whose
extractors embed alike (the same signature: model, weights, preprocessing — CLIPVisual and
CLIP-SemFeat on one CLIP) share one extractor and one embedding pass
(:meth:`objm.embedding.matcher.EmbeddingMatcher.share_embeddings`): each unique crop goes through
the model once, and ``crops_embedded`` in results.json counts it once. A part's own assignment
rule (CLIP-Discrete's ``rule=paper``) is not used: the fused ``S`` goes to the configured assigner.

``stats()`` (``matcher_stats``) holds each part's stats under ``parts``, the weights, the
normalisation, ``shared_embeddings`` (the groups of parts that share a pass) and the summed
``crops_embedded``/``cache_hits`` of the distinct embedding passes. ``weights_identity`` is
``random`` when any part has random weights, so such a run is flagged like any other.
"""

from __future__ import annotations

import inspect
import json
import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from objm.embedding.matcher import EmbeddingMatcher
from objm.errors import ConfigError, ObjmError
from objm.protocols import (BatchingMatcher, ModelBacked, PreparingMatcher, ReportsStats, SelfAssigningMatcher,
                            SignedExtractor, TimedModelLoad)
from objm.types import Crop, MatchingProblem
from objm.weights.resolve import WeightsMissingError

__all__ = ["FusedMatcher", "NORMALISERS", "SHARED_OPTIONS", "normalise_similarity", "fuse"]

log = logging.getLogger("objm.matcher")

#: Accepted values of ``normalise``.
NORMALISERS = ("zscore", "minmax", "none")
#: The fused matcher's options that every part taking them gets, unless its ``part_args`` set them.
SHARED_OPTIONS = ("allow_random_weights", "device", "batch_size", "num_workers", "precision", "background", "cache",
                  "cache_dtype")


def normalise_similarity(similarity: np.ndarray, how: str = "zscore") -> np.ndarray:
    """One problem's matrix normalised on its own (see the module docstring).

    Args:
        similarity: ``(n_target, n_source)``.
        how: ``zscore``, ``minmax`` or ``none``.

    Returns:
        float64 of the same shape; zeros for a matrix without spread (under ``zscore``/``minmax``).
    """
    s = np.asarray(similarity, dtype=np.float64)
    if how == "none" or s.size == 0:
        return s.copy()
    if how not in NORMALISERS:
        raise ConfigError(f"normalise must be one of {', '.join(NORMALISERS)}, got {how!r}",
                          hint="e.g. matcher.normalise=minmax")
    if s.max() == s.min():  # no spread (exactly: a mean's rounding must not make noise into a z-score)
        return np.zeros_like(s)
    if how == "zscore":
        return (s - s.mean()) / s.std()
    return (s - s.min()) / (s.max() - s.min())


def fuse(similarities: Sequence[np.ndarray], weights: Sequence[float], how: str = "zscore") -> np.ndarray:
    """``Σ_i w_i · norm(S_i)`` of one problem, float32 (parts weighted 0 may be left out)."""
    mats = [np.asarray(s) for s in similarities]
    out = np.zeros(mats[0].shape if mats else (0, 0), dtype=np.float64)
    for s, w in zip(mats, weights):
        if w:
            out += float(w) * normalise_similarity(s, how)
    return out.astype(np.float32)


def _signature_key(part: Any) -> str | None:
    """What makes two parts' image embeddings the same, or None (not shareable)."""
    if not isinstance(part, EmbeddingMatcher) or not isinstance(part.extractor, SignedExtractor):
        return None
    ext = part.extractor
    return json.dumps([f"{type(ext).__module__}.{type(ext).__qualname__}", ext.signature], sort_keys=True, default=str)


class FusedMatcher:
    """A weighted sum of parts' per-problem normalised similarities (see the module docstring).

    Args:
        parts: the matchers combined (``objm.matchers`` names, each once).
        weights: one weight per part (>= 0, not all 0); None = equal weights.
        normalise: ``zscore`` (default), ``minmax`` or ``none``, per problem and part.
        part_args: each part's own options, ``{name: {option: value}}`` (a part not named: its
            defaults); they win over the model options below.
        allow_random_weights: random initialisation for every model-backed part (tests and speed
            measurements only; results record ``weights: random``).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``, for every part.
        batch_size: crops per forward pass, for every part.
        num_workers: DataLoader preprocessing workers, for every part; None = automatic.
        precision: ``auto``, ``fp32``, ``fp16`` or ``bf16``, for every part.
        background: ``keep`` or ``mask``, for every part.
        cache: embed through the on-disk embedding cache, for every part.
        cache_dtype: that cache's storage precision (``float32`` or ``float16``), for every part.

    Raises:
        ConfigError: an invalid option, or a part that cannot be built from its config.
        WeightsMissingError: a part's weights are absent (the message names its ``part_args`` option).
    """

    def __init__(self, parts: Sequence[str] = ("clip_visual", "clip_semfeat"), weights: Sequence[float] | None = None,
                 normalise: str = "zscore", part_args: dict[str, Any] | None = None,
                 allow_random_weights: bool = False, device: str = "auto", batch_size: int = 64,
                 num_workers: int | None = None, precision: str = "auto", background: str = "keep",
                 cache: bool = True, cache_dtype: str = "float32") -> None:
        self.names = self._check_parts(parts)
        self.weights = self._check_weights(weights, len(self.names))
        if normalise not in NORMALISERS:
            raise ConfigError(f"normalise must be one of {', '.join(NORMALISERS)}, got {normalise!r}",
                              hint="e.g. matcher.normalise=minmax")
        self.normalise = normalise
        shared = dict(allow_random_weights=allow_random_weights, device=device, batch_size=batch_size,
                      num_workers=num_workers, precision=precision, background=background, cache=cache,
                      cache_dtype=cache_dtype)
        args = self._check_part_args(part_args)
        self.parts = [self._build_part(name, args.get(name) or {}, shared) for name in self.names]
        self.shared = self._share_embeddings()

    # --- construction ---------------------------------------------------------------------------

    @staticmethod
    def _check_parts(parts: Any) -> list[str]:
        if isinstance(parts, str) or not isinstance(parts, (list, tuple)) or not parts \
                or not all(isinstance(p, str) and p for p in parts):
            raise ConfigError(f"parts must be a non-empty list of matcher names, got {parts!r}",
                              hint="e.g. matcher.parts=[clip_visual,clip_semfeat]")
        names = list(parts)
        twice = sorted({p for p in names if names.count(p) > 1})
        if twice:
            raise ConfigError(f"parts names {', '.join(twice)} more than once: each part is one matcher",
                              hint="give each matcher once in matcher.parts")
        if "fused" in names:
            raise ConfigError("a fused matcher cannot be its own part", hint="list other matchers in matcher.parts")
        return names

    @staticmethod
    def _check_weights(weights: Any, n: int) -> list[float]:
        if weights is None:
            return [1.0 / n] * n
        ok = isinstance(weights, (list, tuple)) and all(
            isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0 for w in weights)
        if not ok or len(weights) != n or not any(weights):
            raise ConfigError(f"weights must be {n} number(s) >= 0 (one per part, not all 0), got {weights!r}",
                              hint=f"e.g. matcher.weights=[{','.join(['1'] * n)}]")
        return [float(w) for w in weights]

    def _check_part_args(self, part_args: Any) -> dict[str, dict[str, Any]]:
        if part_args is None:
            return {}
        if not isinstance(part_args, dict):
            raise ConfigError(f"part_args must map part names to their options, got {part_args!r}",
                              hint="e.g. matcher.part_args.clip_semfeat.labels=all")
        out = {}
        for name, options in part_args.items():
            if options is not None and not isinstance(options, dict):
                raise ConfigError(f"part_args.{name} must be a mapping of {name}'s options, got {options!r}",
                                  hint=f"e.g. matcher.part_args.{name}.<option>=<value>")
            options = dict(options or {})
            if options.get("_name_") not in (None, name):
                raise ConfigError(f"part_args.{name} configures matcher {options['_name_']!r}, not {name!r}",
                                  hint=f"name the options after their part: matcher.part_args.{options['_name_']}")
            out[str(name)] = {k: v for k, v in options.items() if not str(k).startswith("_")}
        return out

    def _build_part(self, name: str, options: dict[str, Any], shared: dict[str, Any]) -> Any:
        """One part through the registry: the shared options it takes, then its own over them."""
        from objm.registry import build_plugin_checked, load_plugin

        params = inspect.signature(load_plugin("matcher", name)).parameters
        kwargs = {**{k: v for k, v in shared.items() if k in params}, **options}
        try:
            part = build_plugin_checked("matcher", name, **kwargs)
        except WeightsMissingError as exc:
            raise WeightsMissingError(exc.identity, exc.reason.replace("matcher.weights", f"matcher.part_args.{name}"
                                                                       ".weights"),
                                      option=f"matcher.part_args.{name}.weights") from None
        except ObjmError as exc:  # the same error, saying which part it is about
            exc.message = f"fused part {name}: {exc.message}"
            raise
        if isinstance(part, SelfAssigningMatcher):
            log.info("fused part %s assigns by its own rule elsewhere; here its S goes to the assigner", name)
        return part

    def _share_embeddings(self) -> list[list[str]]:
        """Parts whose extractors embed alike share one extractor and embedding pass; returns the groups."""
        groups: dict[str, list[int]] = {}
        for i, part in enumerate(self.parts):
            key = _signature_key(part)
            if key is not None:
                groups.setdefault(key, []).append(i)
        self._leaders: dict[int, int] = {}  # part index → the index whose embeddings it uses
        out = []
        for members in groups.values():
            if len(members) < 2:
                continue
            loaded = [i for i in members if isinstance(self.parts[i].extractor, TimedModelLoad)
                      and self.parts[i].extractor.load_seconds > 0]
            leader = (loaded or members)[0]  # a model already in memory is not loaded a second time
            for i in members:
                self._leaders[i] = leader
                if i != leader:
                    self.parts[i].share_embeddings(self.parts[leader])
            out.append([self.names[i] for i in sorted(members, key=lambda i: i != leader)])
        return out

    # --- matching -------------------------------------------------------------------------------

    def _active(self) -> list[int]:
        """The parts with a weight, leaders of a shared pass first (they prepare the chunk)."""
        used = [i for i, w in enumerate(self.weights) if w]
        return sorted(used, key=lambda i: self._leaders.get(i, i) != i)

    @property
    def weights_identity(self) -> str | None:
        """``random`` when a part has random weights, else the parts' weights identities joined by ``+``."""
        ids = [p.weights_identity for p in self.parts if isinstance(p, ModelBacked) and p.weights_identity]
        if not ids:
            return None
        return "random" if "random" in ids else "+".join(dict.fromkeys(ids))

    def prepare(self, crops: Sequence[Crop]) -> None:
        """Each weighted part prepares the chunk; parts sharing a pass take the leader's embeddings
        (a leader weighted 0 is skipped: the first of the others then embeds through the shared pass)."""
        crops = list(crops)
        for i in self._active():
            if isinstance(self.parts[i], PreparingMatcher):
                self.parts[i].prepare(crops)

    def similarity(self, source: Sequence[Crop], target: Sequence[Crop], labels: Sequence[str]) -> np.ndarray:
        """``Σ_i w_i · norm(S_i)`` for one problem.

        Returns:
            ``(len(target), len(source))`` float32.
        """
        active = self._active()
        mats = [self.parts[i].similarity(source, target, labels) for i in active]
        return fuse(mats, [self.weights[i] for i in active], self.normalise)

    def similarity_many(self, problems: Sequence[MatchingProblem]) -> list[np.ndarray]:
        """Every problem's fused ``S``: each part's matrices (batched where it batches), then the sum."""
        active = self._active()
        per_part = []
        for i in active:
            part = self.parts[i]
            per_part.append(part.similarity_many(problems) if isinstance(part, BatchingMatcher)
                            else [part.similarity(p.source, p.target, p.labels) for p in problems])
        w = [self.weights[i] for i in active]
        return [fuse([mats[j] for mats in per_part], w, self.normalise) for j in range(len(problems))]

    def stats(self) -> dict[str, Any]:
        """Each part's stats, the weights, normalisation, shared passes and the distinct passes' counts."""
        parts = {name: (p.stats() if isinstance(p, ReportsStats) else {}) for name, p in zip(self.names, self.parts)}
        passes = [i for i in range(len(self.parts)) if self._leaders.get(i, i) == i]  # one per distinct pass
        total = {k: sum(int(parts[self.names[i]].get(k) or 0) for i in passes) for k in ("crops_embedded", "cache_hits")}
        return {**total, "weights": list(self.weights), "normalise": self.normalise, "parts": parts,
                "shared_embeddings": self.shared}
