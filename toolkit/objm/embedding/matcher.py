"""The embedding-matcher base: an extractor behind the embedding cache, and per-chunk features.

:class:`EmbeddingMatcher` is what the built-in visual and semantic matchers
(:mod:`objm_plugins.matchers.visual`, :mod:`objm_plugins.matchers.clip_semfeat`) and third-party
embedding matchers subclass. The benchmark calls :meth:`EmbeddingMatcher.prepare` with each
chunk's unique crops (one batched pass over the cache misses), and ``similarity`` then only looks
features up; :meth:`~EmbeddingMatcher.similarity_many` computes a whole chunk's matrices at once
(for the base: ``S = v_t v_sᵀ`` on the normalised features). :func:`build_extractor` constructs
an ``objm.extractors`` plugin with the shared settings it accepts.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from objm.embedding.cache import CachedEmbedder, EmbeddingCache, storage_dtype
from objm.method.similarity import l2_normalise
from objm.protocols import ModelBacked, SignedExtractor, TimedModelLoad
from objm.types import Crop, MatchingProblem
from objm.weights.resolve import WeightsMissingError

__all__ = ["EmbeddingMatcher", "build_extractor", "STEP_BYTES"]

#: Bytes of gathered features one vectorised step may hold (bounds memory for 100k-d features).
STEP_BYTES = 64 << 20


def build_extractor(cls_or_name: Any, config: dict[str, Any], common: dict[str, Any]) -> Any:
    """Construct an extractor, passing the shared settings it accepts.

    Args:
        cls_or_name: an extractor class, or an ``objm.extractors`` entry-point name.
        config: its own settings (model, pretrained, …).
        common: shared settings (weights, device, batch_size, …); ones the extractor's
            constructor does not take (a weight-free extractor's) are left out.

    Returns:
        The extractor.

    Raises:
        WeightsMissingError: its weights are absent; the message names ``matcher.weights``.
    """
    import inspect

    from objm.registry import create_plugin, load_plugin

    cls = load_plugin("extractor", cls_or_name) if isinstance(cls_or_name, str) else cls_or_name
    params = inspect.signature(cls).parameters
    kwargs = {**{k: v for k, v in common.items() if k in params}, **config}
    try:
        if isinstance(cls_or_name, str):
            return create_plugin("extractor", cls_or_name, **kwargs)
        return cls(**kwargs)
    except WeightsMissingError as exc:
        # The user configures a matcher: name its option, not the extractor's.
        raise WeightsMissingError(exc.identity, exc.reason.replace("extractor.weights", "matcher.weights"),
                                  option="matcher.weights") from None


def _fallback_signature(extractor: Any) -> dict[str, Any]:
    """The cache namespace of an extractor without a ``signature``: its class and plain settings.

    Its simple attributes (``hue_bins=30``…) stand in for its config, so two differently
    configured instances never share cached features.
    """
    simple = (str, int, float, bool, type(None))
    settings = {k: v for k, v in sorted(vars(extractor).items())
                if isinstance(v, simple) or (isinstance(v, (list, tuple)) and all(isinstance(x, simple) for x in v))}
    cls = type(extractor)
    return {"extractor": f"{cls.__module__}.{cls.__qualname__}", "settings": settings}


class EmbeddingMatcher:
    """Shared machinery: an extractor behind the embedding cache, and per-chunk features.

    Args:
        extractor: an :class:`~objm.protocols.Extractor` (``encode_images(crops)``); optionally
            :class:`~objm.protocols.SignedExtractor` (keys the cache; without it the class and its
            plain settings do), :class:`~objm.protocols.ModelBacked` and
            :class:`~objm.protocols.TimedModelLoad` (recorded in results.json).
        cache: embed through the on-disk cache (False: embed every crop every time).
        cache_dtype: the cache's storage precision, ``float32`` (default) or ``float16`` (half the
            disk; features are rounded to it whether just embedded or read back, see
            :class:`~objm.embedding.cache.EmbeddingCache`).

    A subclass sets up its extractor and calls ``super().__init__(extractor, cache=cache)``, and
    defines ``similarity(source, target, labels)`` from :meth:`features` (and, to batch, may
    override :meth:`similarity_many`); :meth:`prepare`, :meth:`stats`, ``weights_identity`` and
    the default :meth:`similarity_many` (``S = v_t v_sᵀ``) come from here.
    """

    def __init__(self, extractor: Any, cache: bool = True, cache_dtype: str = "float32") -> None:
        self.extractor = extractor
        signature = (extractor.signature if isinstance(extractor, SignedExtractor) else None) \
            or _fallback_signature(extractor)
        # Reports to the "embedding" progress stage of the command running it (crops, cache hits).
        load = (lambda: float(extractor.load_seconds)) if isinstance(extractor, TimedModelLoad) else None
        storage_dtype(cache_dtype)  # a bad name fails with cache=false too
        images = EmbeddingCache(signature, dtype=cache_dtype) if cache else None
        self._images = CachedEmbedder(extractor.encode_images, images, stage="embedding", unit="crops", setup=load)
        # The current chunk's features: one normalised matrix (rows looked up by crop key), so
        # the vectorised stage gathers rows instead of stacking thousands of small arrays.
        self._matrix = np.zeros((0, 0), dtype=np.float32)
        self._row: dict[str, int] = {}
        self._prepare_seconds = 0.0
        self._leader: EmbeddingMatcher | None = None  # share_embeddings: whose prepared chunk this one takes

    def share_embeddings(self, leader: "EmbeddingMatcher") -> None:
        """Compute with ``leader``'s extractor and embeddings: one forward pass per crop for both.

        For two matchers whose extractors embed alike (the same signature: model, weights,
        preprocessing), e.g. the parts of a fused matcher. Afterwards this one embeds through the
        leader's extractor and cache, and :meth:`prepare` takes the leader's prepared chunk when it
        holds the same crops (the leader prepares first), so no crop is embedded twice; ``stats()``
        counts the shared embeddings on both.

        Args:
            leader: the matcher whose extractor and embeddings are used.
        """
        self.extractor = leader.extractor
        self._images = leader._images
        self._leader = leader

    @property
    def weights_identity(self) -> str | None:
        """The weights' identity (``random`` for random initialisation), recorded in results.json."""
        return self.extractor.weights_identity if isinstance(self.extractor, ModelBacked) else None

    def prepare(self, crops: Sequence[Crop]) -> None:
        """Embed a chunk's unique crops in batches (cache misses only) for the similarities that follow.

        Args:
            crops: the chunk's crops, each key once.
        """
        t = time.perf_counter()
        crops = list(crops)
        leader = self._leader
        if leader is not None and len(leader._row) == len(crops) and list(leader._row) == [c.key for c in crops]:
            self._matrix, self._row = leader._matrix, leader._row  # the leader's chunk: nothing embedded again
            self._prepare_seconds += time.perf_counter() - t
            return
        self._matrix = l2_normalise(self._images(crops)) if crops else np.zeros((0, 0), dtype=np.float32)
        self._row = {c.key: i for i, c in enumerate(crops)}
        self._prepare_seconds += time.perf_counter() - t

    def _rows(self, crops: Sequence[Crop]) -> tuple[np.ndarray, dict[str, int]]:
        """A feature matrix and key → row covering ``crops``: the prepared chunk, plus any others
        embedded now (through the cache; a caller that never called :meth:`prepare`)."""
        row = self._row
        todo = list({c.key: c for c in crops if c.key not in row}.values())
        if not todo:
            return self._matrix, self._row
        extra = l2_normalise(self._images(todo))
        matrix = extra if not self._row else np.concatenate([self._matrix, extra])
        row = dict(self._row)
        row.update((c.key, len(self._row) + i) for i, c in enumerate(todo))
        return matrix, row

    def features(self, crops: Sequence[Crop]) -> np.ndarray:
        """``(len(crops), d)`` L2-normalised features: prepared ones looked up, others embedded now."""
        matrix, row = self._rows(crops)
        return matrix[[row[c.key] for c in crops]]

    def stats(self) -> dict[str, Any]:
        """Counters and timings for results.json (``crops_embedded``, ``cache_hits``, seconds per stage)."""
        seconds = {f"{k}_s": round(v, 4) for k, v in self._images.seconds.items()}
        load = self.extractor.load_seconds if isinstance(self.extractor, TimedModelLoad) else 0.0
        return {"crops_embedded": self._images.embedded, "cache_hits": self._images.hits,
                "model_load_s": round(float(load), 4), **seconds}

    # --- vectorised matching --------------------------------------------------------------------

    def _grouped_rows(self, problems: Sequence[MatchingProblem]):
        """The feature matrix and the problems grouped by (n_target, n_source), with row indices.

        In the pipeline the matrix is the prepared chunk itself (no copy); crops that were
        not prepared are embedded (through the cache) and appended first.

        Returns:
            ``(matrix, key → row, groups)``; each group is ``(positions, target rows (P, n_t),
            source rows (P, n_s))``.
        """
        try:
            return self._matrix, self._row, self._group(problems, self._row)
        except KeyError:  # crops that were not prepared: embed them, then group again
            matrix, row = self._rows([c for p in problems for c in (*p.source, *p.target)])
            return matrix, row, self._group(problems, row)

    @staticmethod
    def _group(problems: Sequence[MatchingProblem], row: dict[str, int]) -> list:
        by_shape: dict[tuple[int, int], list[int]] = {}
        for i, p in enumerate(problems):
            by_shape.setdefault((len(p.target), len(p.source)), []).append(i)
        groups = []
        for (n_t, n_s), members in by_shape.items():
            t_keys = [c.key for i in members for c in problems[i].target]
            s_keys = [c.key for i in members for c in problems[i].source]
            t_idx = np.fromiter(map(row.__getitem__, t_keys), dtype=np.int64, count=len(t_keys))
            s_idx = np.fromiter(map(row.__getitem__, s_keys), dtype=np.int64, count=len(s_keys))
            groups.append((members, t_idx.reshape(len(members), n_t), s_idx.reshape(len(members), n_s)))
        return groups

    @staticmethod
    def _batched_products(left: np.ndarray, t_idx: np.ndarray, right: np.ndarray, s_idx: np.ndarray,
                          dtype: Any = np.float32) -> np.ndarray:
        """``left[t_idx] @ right[s_idx]ᵀ`` for every problem, in memory-bounded steps."""
        p, n_t = t_idx.shape
        n_s = s_idx.shape[1]
        out = np.empty((p, n_t, n_s), dtype=np.float32)
        per_problem = max(1, (n_t + n_s) * left.shape[1] * np.dtype(dtype).itemsize)
        step = max(1, STEP_BYTES // per_problem)
        for a in range(0, p, step):
            lt = left[t_idx[a:a + step]].astype(dtype, copy=False)
            rs = right[s_idx[a:a + step]].astype(dtype, copy=False)
            out[a:a + step] = np.matmul(lt, rs.transpose(0, 2, 1))
        return out

    def similarity_many(self, problems: Sequence[MatchingProblem]) -> list[np.ndarray]:
        """Every problem's ``S`` at once (batched matrix products over unique crops).

        Args:
            problems: the problems (their crops prepared, or embedded on the way).

        Returns:
            One ``(n_target, n_source)`` float32 matrix per problem, in order; equal to
            :meth:`similarity` up to float rounding.
        """
        feats, _, groups = self._grouped_rows(problems)
        out: list[np.ndarray] = [np.zeros((0, 0), np.float32)] * len(problems)
        for members, t_idx, s_idx in groups:
            stacked = self._batched_products(feats, t_idx, feats, s_idx)
            for j, i in enumerate(members):
                out[i] = stacked[j]
        return out
