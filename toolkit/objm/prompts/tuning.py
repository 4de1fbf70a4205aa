"""Prompt tuning (``objm prompts tune``): choose each class's descriptions from a few reference crops.

The command around it (options, candidates, embedding, files) is :mod:`objm.commands.tune`.

The paper tuned short descriptions of the APC objects by hand, looking at CLIP's scores
(Table II: "CLIP+", 30.7% → 38.0% top-1). This makes the procedure repeatable:

1. Per class, ``shots`` reference crops are drawn deterministically (by seed) for tuning;
   the class's other crops are held out: they never take part in choosing, and the
   before/after numbers are measured on them alone.
2. Candidate descriptions per class come from files, the current prompt set, LVIS's
   synonyms, or typing. A candidate's text feature is the normalised mean of its prompts
   (the description in each of its templates).
3. Two selections, both on the tuning crops only:

   - *cosine*: rank a class's candidates by the mean cosine between its reference crops'
     image embeddings and the candidate's text feature; keep the best ``keep``;
   - *accuracy*: coordinate ascent over classes, starting from the cosine selection:
     for each class, greedily build a set of up to ``keep`` candidates that maximises
     top-1 classification accuracy over *all* classes' tuning crops (then mean margin
     of the true label over the best other one), the other classes' features fixed. A
     description close to its own crops but closer to another class's crops lowers that
     other class's accuracy, so this selection rejects it where cosine ranking would not.

   The better on the tuning crops (top-1, then top-5) wins; a tie keeps cosine.
4. A class's kept descriptions become its prompts; its text feature is the normalised
   mean of all of their prompts' embeddings, exactly what the matchers compute from the
   written prompt file (the after-numbers are computed from that file's prompts).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from objm.method.classification import TOP_K, rank_predictions, text_features
from objm.embedding.crops import Embedded, embed_crops
from objm.errors import ConfigError, DataError
from objm.prompts.selection import objective, select_by_accuracy, select_by_cosine, split_per_class
from objm.runs import progress
from objm.method.similarity import l2_normalise

__all__ = ["Candidate", "Embedded", "TuningResult", "current_candidates", "file_candidates", "typed_candidates",
           "merge_candidates", "split_per_class", "embed_crops", "select_by_cosine", "select_by_accuracy",
           "tune_prompts", "SELECTIONS"]

SELECTIONS = ("auto", "cosine", "accuracy")


@dataclass(frozen=True)
class Candidate:
    """One candidate description of a class.

    Attributes:
        description: the text for the templates' ``{}``.
        templates: the templates it goes into (its prompts are all of them, filled).
        source: where it came from (``current``, ``file:cands.yaml``, ``lvis``, ``typed``).
    """

    description: str
    templates: tuple[str, ...]
    source: str = ""

    @property
    def prompts(self) -> list[str]:
        from objm.prompts.templates import fill_templates

        return fill_templates([self.description], self.templates)


@dataclass
class TuningResult:
    """What :func:`tune_prompts` returns: the prompt file to write and the report."""

    prompt_file: Any  # objm.prompts.file_format.PromptFile
    report: dict[str, Any]


def current_candidates(prompt_set: Any, label: str, source: str = "current") -> list[Candidate]:
    """A prompt set's descriptions of ``label`` as candidates.

    Prompt sets with ``descriptions``/``templates_for`` (ensemble, file, lvis_synonyms) give
    those; the template prompt set gives the (cleaned) label in its template; any other
    gives each of its prompts as a description with the template ``{}``.

    Args:
        prompt_set: the prompt set.
        label: the class.
        source: recorded as each candidate's source.

    Returns:
        The candidates, in the prompt set's order.
    """
    from objm.prompts.templates import TemplatedPromptSet, clean_label
    from objm.protocols import DescribedPromptSet

    if isinstance(prompt_set, DescribedPromptSet):
        templates = tuple(prompt_set.templates_for(label))
        return [Candidate(d, templates, source) for d in prompt_set.descriptions(label)]
    if isinstance(prompt_set, TemplatedPromptSet):
        text = clean_label(label) if prompt_set.clean_labels else str(label)
        return [Candidate(text, (prompt_set.template,), source)]
    return [Candidate(p, ("{}",), source) for p in prompt_set.prompts(label)]


def file_candidates(path: str, classes: Sequence[str]) -> tuple[dict[str, list[Candidate]], tuple[str, ...] | None]:
    """Candidates from a prompt file (either form): the descriptions of each of ``classes`` it covers.

    Args:
        path: the file (``pkg://`` allowed).
        classes: the K labels.

    Returns:
        ``(label → candidates, the file's top-level templates or None)``.
    """
    from objm.prompts.file_format import read_prompt_file, resolve_path

    file, prompts = resolve_path(path), read_prompt_file(path)
    name = f"file:{file.name}"
    out = {c: current_candidates(prompts, c, name) for c in classes if prompts.covers(c)}
    if not out:
        raise DataError(f"candidate file {file} has no entry for any of the {len(classes)} classes "
                        f"({', '.join(list(classes)[:5])}{', …' if len(classes) > 5 else ''})")
    return out, prompts.templates


def typed_candidates(text: str, templates: Sequence[str], source: str = "typed") -> list[Candidate]:
    """Candidates typed at a prompt.

    Args:
        text: descriptions separated by ``;``.
        templates: the templates they go into.
        source: recorded as each candidate's source.

    Returns:
        One candidate per non-empty description.
    """
    return [Candidate(d.strip(), tuple(templates), source) for d in text.split(";") if d.strip()]


def merge_candidates(classes: Sequence[str], *sources: dict[str, list[Candidate]]) -> dict[str, list[Candidate]]:
    """Every class's candidates from all sources, in order, duplicates (same prompts) dropped.

    Args:
        classes: the K labels.
        sources: label → candidates, one mapping per source.

    Returns:
        label → candidates, for the labels that have any.
    """
    out: dict[str, list[Candidate]] = {}
    for c in classes:
        seen: dict[tuple[str, ...], Candidate] = {}
        for src in sources:
            for cand in src.get(c, []):
                seen.setdefault(tuple(cand.prompts), cand)
        if seen:
            out[c] = list(seen.values())
    return out


def _metrics(scores: np.ndarray, truth: np.ndarray, k: int) -> dict[str, Any]:
    _, rank = rank_predictions(scores, truth) if len(truth) else (None, np.zeros(0, dtype=np.int64))
    n = np.bincount(truth, minlength=k)
    top1 = np.bincount(truth[rank == 1], minlength=k)
    top5 = np.bincount(truth[rank <= TOP_K], minlength=k)
    frac = (lambda a, b: float(a) / b if b else None)
    return {"top1": frac(top1.sum(), len(truth)), "top5": frac(top5.sum(), len(truth)), "n": int(len(truth)),
            "per_class": [{"n": int(n[i]), "top1": frac(top1[i], n[i]), "top5": frac(top5[i], n[i])}
                          for i in range(k)]}


def _entry(cands: Sequence[Candidate], templates: tuple[str, ...]) -> Any:
    """A prompt-file entry for kept candidates: shared templates where they share them."""
    from objm.prompts.file_format import LabelEntry

    kinds = {c.templates for c in cands}
    if len(kinds) == 1:
        own = next(iter(kinds))
        return LabelEntry(tuple(c.description for c in cands), None if own == templates else own)
    # Mixed templates: write every prompt as a description in "{}" (the same flat mean).
    return LabelEntry(tuple(dict.fromkeys(p for c in cands for p in c.prompts)), ("{}",))


@dataclass(frozen=True)
class _Split:
    """The crops of the K classes, split per class into tuning and held-out crops."""

    keys: list[str]
    truth_all: np.ndarray  # class index of every crop
    feats_all: np.ndarray  # normalised image feature of every crop
    tune_idx: np.ndarray
    held_idx: np.ndarray

    @property
    def feats(self) -> np.ndarray:
        return self.feats_all[self.tune_idx]

    @property
    def truth(self) -> np.ndarray:
        return self.truth_all[self.tune_idx]


def _check_options(selection: str, keep: int) -> None:
    if selection not in SELECTIONS:
        raise ConfigError(f"--selection must be one of {', '.join(SELECTIONS)}, got {selection!r}")
    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ConfigError(f"--keep must be an integer >= 1, got {keep!r}")


def _split(embedded: Embedded, index: dict[str, int], shots: int, seed: int) -> _Split:
    """Step 1: the crops of ``index``'s classes, ``shots`` per class for tuning (by seed), the rest held out."""
    rows = [i for i, lab in enumerate(embedded.labels) if lab in index]
    keys = [embedded.keys[i] for i in rows]
    truth_all = np.array([index[embedded.labels[i]] for i in rows], dtype=np.int64)
    feats_all = l2_normalise(embedded.features[rows])
    tune_idx, held_idx = split_per_class(keys, [embedded.labels[i] for i in rows], shots, seed)
    if not len(held_idx):
        raise DataError("no held-out crops: every class has a single crop", hint="add crops, or lower --shots")
    return _Split(keys, truth_all, feats_all, tune_idx, held_idx)


def _candidate_sums(extractor: Any, pool: dict[str, list[Candidate]], index: dict[str, int],
                    dim: int) -> dict[int, np.ndarray]:
    """Step 2: per class index, each candidate's sum of normalised prompt embeddings (every prompt embedded once)."""
    texts = list(dict.fromkeys(p for cands in pool.values() for cand in cands for p in cand.prompts))
    emb = l2_normalise(np.asarray(extractor.encode_texts(texts))) if texts else np.zeros((0, dim))
    row_of = {t: i for i, t in enumerate(texts)}
    return {index[c]: np.stack([emb[[row_of[p] for p in cand.prompts]].sum(0) for cand in cands])
            for c, cands in pool.items()}


def _features_of(before: np.ndarray, sums: dict[int, np.ndarray], sel: dict[int, list[int]]) -> np.ndarray:
    """The K text features with the selected candidates of the tuned classes."""
    out = before.copy()
    for c, js in sel.items():
        out[c] = l2_normalise(sums[c][js].sum(0))
    return out


def _select(split: _Split, before: np.ndarray, sums: dict[int, np.ndarray], keep: int,
            selection: str) -> tuple[str, dict[str, dict[int, list[int]]], dict[str, Any]]:
    """Step 3: both selections on the tuning crops; ``auto`` takes the better (top-1, then top-5; tie: cosine).

    Returns:
        ``(selection, {"cosine": sel, "accuracy": sel}, {name: objective on the tuning crops})``.
    """
    feats, truth = split.feats, split.truth
    cosine_sel = select_by_cosine(feats, truth, sums, keep)
    accuracy_sel = select_by_accuracy(feats, truth, before, sums, cosine_sel, keep)
    sels = {"cosine": cosine_sel, "accuracy": accuracy_sel}
    tuned = {name: objective(feats @ _features_of(before, sums, sel).T, truth) for name, sel in sels.items()}
    if selection == "auto":
        selection = "accuracy" if tuned["accuracy"][:2] > tuned["cosine"][:2] else "cosine"
    return selection, sels, tuned


def _candidate_report(cands: list[Candidate], cos: Any, i: int, sels: dict[str, dict[int, list[int]]]) -> list[dict]:
    return [{"description": cand.description, "templates": list(cand.templates), "source": cand.source,
             "cosine": None if v is None else round(float(v), 6),
             "kept_by": [n for n, sel in sels.items() if j in sel.get(i, [])]}
            for j, (cand, v) in enumerate(zip(cands, cos))]


def _per_class(classes: list[str], index: dict[str, int], split: _Split, pool: dict[str, list[Candidate]],
               sums: dict[int, np.ndarray], sels: dict[str, dict[int, list[int]]], chosen: dict[int, list[int]],
               entries: dict[str, Any], m_before: dict[str, Any], m_after: dict[str, Any]) -> dict[str, Any]:
    """The report's ``per_class`` block: counts, before/after, kept and candidate descriptions, crop keys."""
    feats, truth, keys = split.feats, split.truth, split.keys
    n_tune = np.bincount(truth, minlength=len(classes))
    per_class = {}
    for c in classes:
        i = index[c]
        cands = pool.get(c, [])
        own = feats[truth == i]
        cos = (own @ l2_normalise(sums[i]).T).mean(0) if cands and len(own) else [None] * len(cands)
        per_class[c] = {
            "n_tune": int(n_tune[i]), "n_held_out": m_before["per_class"][i]["n"],
            "before": {k: m_before["per_class"][i][k] for k in ("top1", "top5")},
            "after": {k: m_after["per_class"][i][k] for k in ("top1", "top5")},
            "tuned": i in chosen,
            "kept": list(entries[c].descriptions),
            "candidates": _candidate_report(cands, cos, i, sels),
            "tune_keys": [keys[k] for k in split.tune_idx if split.truth_all[k] == i],
            "held_out_keys": [keys[k] for k in split.held_idx if split.truth_all[k] == i],
        }
    return per_class


def _summary(selection: str, tuned: dict[str, Any], split: _Split, m_before: dict[str, Any],
             m_after: dict[str, Any], classes: list[str], meta: dict[str, Any]) -> dict[str, Any]:
    """The report's top level (without ``per_class``)."""
    n = len(split.truth)
    change = {k: None if m_before[k] is None else m_after[k] - m_before[k] for k in ("top1", "top5")}
    return {
        "selection": selection,
        "tuning": {name: {"top1": obj[0] / n if n else None, "top5": obj[1] / n if n else None, "margin": obj[2]}
                   for name, obj in tuned.items()},
        "held_out": {"before": {k: m_before[k] for k in ("top1", "top5")},
                     "after": {k: m_after[k] for k in ("top1", "top5")}, "change": change, "n": m_before["n"]},
        "n_tune": int(len(split.tune_idx)), "n_held_out": int(len(split.held_idx)), "classes": classes,
        "meta": meta,
    }


def tune_prompts(extractor: Any, embedded: Embedded, classes: Sequence[str], candidates: dict[str, list[Candidate]],
                 current: Any, *, shots: int = 3, keep: int = 2, seed: int = 0, selection: str = "auto",
                 templates: Iterable[str] = ("A picture of a {}",), meta: dict[str, Any] | None = None) -> TuningResult:
    """Tune descriptions per class on ``shots`` crops each; measure before/after on the held-out rest.

    Args:
        extractor: the text tower: ``encode_texts(texts)`` (the crops are already embedded).
        embedded: every crop's key, label and normalised image feature.
        classes: the K labels (classification is over all of them).
        candidates: label → candidates (classes without any keep the current prompts).
        current: the current prompt set (the "before", and the prompts of untuned classes).
        shots: tuning crops per class.
        keep: the most descriptions kept per class.
        seed: the split's seed.
        selection: ``auto`` (the better of the two on the tuning crops), ``cosine`` or ``accuracy``.
        templates: the prompt file's top-level templates.
        meta: extra provenance for the prompt file's ``meta`` block.

    Returns:
        The :class:`TuningResult` (prompt file and report).
    """
    from objm.prompts.file_format import PromptFile

    _check_options(selection, keep)
    templates = tuple(templates)
    classes = list(classes)
    index = {c: i for i, c in enumerate(classes)}
    split = _split(embedded, index, shots, seed)
    before = text_features(extractor, current, classes)
    pool = {c: list(candidates[c]) for c in classes if candidates.get(c)}
    sums = _candidate_sums(extractor, pool, index, before.shape[1])
    selecting = progress.stage("selecting", total=len(pool), unit="classes").start()
    selection, sels, tuned = _select(split, before, sums, keep, selection)
    selecting.advance(len(pool), candidates=sum(len(v) for v in pool.values()))
    selecting.finish()
    chosen = sels[selection]

    # Step 4: the kept descriptions become the prompt file; the after-numbers come from its prompts.
    entries = {}
    for c in classes:
        js = chosen.get(index[c])
        entries[c] = _entry([pool[c][j] for j in js] if js is not None else current_candidates(current, c), templates)
    prompt_file = PromptFile(labels=entries, templates=templates, meta={
        **(meta or {}), "shots": shots, "keep": keep, "seed": seed, "selection": selection,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    after = text_features(extractor, prompt_file, classes)  # the file is a prompt set of its own
    held_f, held_t = split.feats_all[split.held_idx], split.truth_all[split.held_idx]
    m_before = _metrics(held_f @ before.T, held_t, len(classes))
    m_after = _metrics(held_f @ after.T, held_t, len(classes))
    report = _summary(selection, tuned, split, m_before, m_after, classes, dict(prompt_file.meta))
    report["per_class"] = _per_class(classes, index, split, pool, sums, sels, chosen, entries, m_before, m_after)
    if len(classes) < 2:
        # Classification over one label is always right: 100 % says nothing about the prompts.
        warning = (f"only one class ({classes[0] if classes else '-'}): classification over one label is always "
                   "right, so the prompts cannot be tuned or measured; use a dataset with two or more classes")
        report["warnings"] = [warning]  # printed by ``objm prompts tune`` (objm.cli.prompts_cmd.print_tuning)
    return TuningResult(prompt_file=prompt_file, report=report)
