"""The paper's similarity formulas (DESIGN.md, "The method").

Notation, as in Goodwin et al. (ICRA 2022):

- ``F(f, T) = { f(t)/|f(t)| }``: L2-normalised features (:func:`l2_normalise`).
- Visual matchers: ``S = v_t v_sᵀ`` (:func:`visual_similarity`).
- CLIP-SemFeat: ``C = v sᵀ`` (crops × prompts, :func:`semantic_features`) and
  ``S = C_t C_sᵀ`` (targets × sources, :func:`semantic_similarity`).
- A label with several prompts uses the normalised mean of its normalised prompt
  embeddings (:func:`label_text_features`).

Every similarity matrix is ``(n_target, n_source)``: one row per goal object, so an
assigner reads it row by row. Outputs are float32, whatever the input precision, so
cached embeddings and freshly computed ones give identical matrices.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from objm.errors import DataError

__all__ = [
    "l2_normalise",
    "visual_similarity",
    "semantic_features",
    "semantic_similarity",
    "label_text_features",
]


def _as_matrix(x: np.ndarray, name: str) -> np.ndarray:
    """A finite 2-D float array, or a one-line :class:`DataError` naming ``name``."""
    arr = np.asarray(x)
    if arr.ndim != 2:
        raise DataError(f"{name} must be a 2-D array (items × feature dimension), got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise DataError(f"{name} must hold numbers, got dtype {arr.dtype}")
    if arr.size and not np.isfinite(arr).all():
        bad = int(arr.size - np.isfinite(arr).sum())
        raise DataError(
            f"{name} has {bad} NaN or infinite value(s) (shape {arr.shape}): the extractor produced invalid features"
        )
    return arr


def _same_dim(a: np.ndarray, b: np.ndarray, name_a: str, name_b: str) -> None:
    if a.shape[1] != b.shape[1]:
        raise DataError(
            f"{name_a} has feature dimension {a.shape[1]} but {name_b} has {b.shape[1]}: "
            "both must come from the same extractor"
        )


def l2_normalise(x: np.ndarray, axis: int = -1, eps: float = 1e-12) -> np.ndarray:
    """``F(f, T)``: divide each feature vector by its L2 norm.

    A zero vector stays zero (its norm is clamped to ``eps``) instead of becoming NaN:
    an all-black crop or an empty histogram then simply matches nothing better
    than anything else.

    Args:
        x: array of feature vectors, the features along ``axis``.
        axis: the feature axis.
        eps: smallest norm divided by; guards against division by zero.

    Returns:
        float32 array of ``x``'s shape, each vector of norm 1 (or 0).
    """
    # Norms in float64: float16/float32 embeddings of large models can overflow or
    # lose digits when squared and summed; the result is cast back to float32.
    arr = np.asarray(x, dtype=np.float64)
    norm = np.linalg.norm(arr, axis=axis, keepdims=True)
    return (arr / np.maximum(norm, eps)).astype(np.float32)


def visual_similarity(v_source: np.ndarray, v_target: np.ndarray) -> np.ndarray:
    """Visual matchers' similarity ``S = v_t v_sᵀ`` (cosine of the features).

    Args:
        v_source: ``(n_source, d)`` features of the current scene's crops.
        v_target: ``(n_target, d)`` features of the goal scene's crops.

    Returns:
        ``(n_target, n_source)`` float32 cosine similarities.

    Raises:
        DataError: if an input is not 2-D, holds NaN/inf, or the dimensions differ.
    """
    vs = _as_matrix(v_source, "source features")
    vt = _as_matrix(v_target, "target features")
    _same_dim(vs, vt, "source features", "target features")
    return (l2_normalise(vt) @ l2_normalise(vs).T).astype(np.float32)


def semantic_features(v: np.ndarray, s: np.ndarray) -> np.ndarray:
    """CLIP-SemFeat's semantic features ``C = v sᵀ``.

    Args:
        v: ``(n_crops, d)`` image embeddings (normalised here).
        s: ``(n_prompts, d)`` text embeddings, one row per label (normalised here).

    Returns:
        ``(n_crops, n_prompts)`` float32: each crop's cosine to each label.

    Raises:
        DataError: if an input is not 2-D, holds NaN/inf, or the dimensions differ.
    """
    v = _as_matrix(v, "image features")
    s = _as_matrix(s, "text features")
    _same_dim(v, s, "image features", "text features")
    return (l2_normalise(v) @ l2_normalise(s).T).astype(np.float32)


def semantic_similarity(
    v_source: np.ndarray,
    v_target: np.ndarray,
    s: np.ndarray,
    *,
    normalise_semantic: bool = False,
) -> np.ndarray:
    """CLIP-SemFeat's similarity ``S = C_t C_sᵀ``.

    Exactly the paper's formula by default: the semantic features ``C`` are *not*
    normalised again, so a crop that is confidently like its label scores higher.

    Args:
        v_source: ``(n_source, d)`` image embeddings of the current scene's crops.
        v_target: ``(n_target, d)`` image embeddings of the goal scene's crops.
        s: ``(k, d)`` text embeddings of the labels (``-N``: the target's labels,
            ``-K``: all dataset labels), e.g. from :func:`label_text_features`.
        normalise_semantic: if True, L2-normalise each row of ``C`` first, so ``S``
            is the cosine of the semantic features (an ablation, not the paper's).

    Returns:
        ``(n_target, n_source)`` float32 similarities.

    Raises:
        DataError: if an input is not 2-D, holds NaN/inf, or the dimensions differ.
    """
    vs = _as_matrix(v_source, "source features")
    vt = _as_matrix(v_target, "target features")
    _same_dim(vs, vt, "source features", "target features")
    c_s = semantic_features(vs, s)
    c_t = semantic_features(vt, s)
    if normalise_semantic:
        c_s, c_t = l2_normalise(c_s), l2_normalise(c_t)
    # float64 product: k can be ~1,200 (LVIS -K), and float32 sums of that many
    # terms would make near-ties depend on BLAS summation order.
    return (c_t.astype(np.float64) @ c_s.astype(np.float64).T).astype(np.float32)


def label_text_features(prompt_embeddings: Sequence[np.ndarray]) -> np.ndarray:
    """One text feature per label from its prompts' embeddings.

    Each label's prompt embeddings are normalised, averaged, and the mean is
    normalised again (the prompt-ensembling of CLIP; DESIGN.md).

    Args:
        prompt_embeddings: one ``(p_i, d)`` array per label (``p_i >= 1`` prompts; a
            1-D ``(d,)`` array counts as one prompt).

    Returns:
        ``(k, d)`` float32, one unit-norm row per label, in input order.

    Raises:
        DataError: if the list is empty, a label has no prompt, an embedding holds
            NaN/inf, or the dimensions differ.
    """
    if len(prompt_embeddings) == 0:
        raise DataError("no label embeddings given: label_text_features needs at least one label")
    rows = []
    dim = None
    for i, emb in enumerate(prompt_embeddings):
        arr = np.asarray(emb)
        if arr.ndim == 1:
            arr = arr[None, :]
        arr = _as_matrix(arr, f"prompt embeddings of label {i}")
        if arr.shape[0] == 0:
            raise DataError(f"label {i} has no prompt embedding: every label needs at least one prompt")
        if dim is None:
            dim = arr.shape[1]
        elif arr.shape[1] != dim:
            raise DataError(
                f"prompt embeddings of label {i} have dimension {arr.shape[1]}, but label 0's have {dim}: "
                "all must come from the same text encoder"
            )
        rows.append(l2_normalise(l2_normalise(arr).astype(np.float64).mean(axis=0)))
    return np.stack(rows).astype(np.float32)
