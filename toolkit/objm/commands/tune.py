"""``objm prompts tune`` end to end: gather candidates, embed crops, tune, write the files.

The tuning itself (split, selections, before/after) is :func:`objm.prompts.tuning.tune_prompts`;
this module is the command around it. :func:`run_tuning` reads as its steps:
:func:`check_options`, :func:`prompted_matcher`, :func:`gather_candidates`,
:func:`~objm.embedding.crops.embed_crops`, :func:`~objm.prompts.tuning.tune_prompts`,
:func:`write_tuning`. The report (``<out stem>.report.json``) starts with the results
header every command writes (:mod:`objm.runs.header`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from objm.commands.classify import semantic_matcher
from objm.embedding.crops import CropSource, crop_source, embed_crops
from objm.config.knobs import Knobs, validate_knobs
from objm.errors import ConfigError
from objm.prompts.selection import split_per_class
from objm.prompts.tuning import (SELECTIONS, Candidate, TuningResult, current_candidates, file_candidates,
                                 merge_candidates, tune_prompts, typed_candidates)
from objm.protocols import NamedModel, PromptedMatcher
from objm.runs import progress
from objm.runs.header import results_header, weights_identity
from objm.runs.progress import Stages
from objm.runs.timer import StageTimer

__all__ = ["run_tuning", "check_options", "prompted_matcher", "gather_candidates", "tuning_meta", "write_tuning"]

log = logging.getLogger("objm.tune")


def run_tuning(cfg: Any, *, shots: int = 3, keep: int = 2, candidate_files: Sequence[str] = (),
               use_current: bool = True, use_lvis: bool | None = None, ask: Any = None, crops_dir: Any = None,
               templates: Sequence[str] | None = None, selection: str = "auto",
               out: Any = "prompts_tuned.yaml", show_progress: bool = True) -> tuple[TuningResult, dict[str, Any]]:
    """``objm prompts tune`` end to end: gather candidates, embed crops, tune, write the files.

    Args:
        cfg: the composed ``prompts_tune`` config (``dataset``, ``matcher`` with ``prompts``, knobs).
        shots: tuning crops per class.
        keep: the most descriptions kept per class.
        candidate_files: prompt files of candidate descriptions.
        use_current: the current prompt set's descriptions are candidates.
        use_lvis: LVIS synonyms as candidates; None = when the dataset is ``lvis``.
        ask: ``ask(label, current descriptions) -> str`` for typed candidates (``;``-separated), or None.
        crops_dir: a folder of crops per class instead of the dataset; None = the config's ``crops``
            (``crops=DIR``, as ``objm classify`` takes it), else the dataset.
        templates: templates of typed/LVIS candidates and the file's top-level ones; None = the first
            candidate file's, else "A picture of a {}".
        selection: ``auto``, ``cosine`` or ``accuracy``.
        out: the prompt file; the report goes to ``<out stem>.report.json``.
        show_progress: draw a progress bar while embedding.

    Returns:
        ``(result, {"prompts": path, "report": path})``.
    """
    timer = StageTimer()
    knobs, out = check_options(cfg, shots, selection, out)
    if crops_dir in (None, ""):
        crops_dir = cfg.get("crops") or None
    # The dataset (or crop folder) before the matcher: a missing dataset is reported before absent weights.
    source = crop_source(cfg, knobs.seed, None if crops_dir is None else str(crops_dir))
    matcher, current = prompted_matcher(cfg)
    for c in source.classes:  # a bad prompt set (prompts=file without a path…) fails before any embedding
        current.prompts(c)
    pool, templates = gather_candidates(cfg, source, current, candidate_files=candidate_files,
                                        use_current=use_current, use_lvis=use_lvis, ask=ask,
                                        from_folder=crops_dir is not None, templates=templates)
    # Stages as they start: problems and rendering (the dataset's crops), embedding (crops, cache hits),
    # embedding prompts (the candidates' and the classes' text prompts), selecting (classes).
    with Stages(show=show_progress) as stages:
        with timer.time("embedding"):
            embedded = embed_crops(matcher, source, int(cfg.get("chunk_size", 256)), show_progress)
        for state in stages.states:  # the crops are done: their stages' clocks stop before the prompts'
            stages.stage(state.name).finish()
        with timer.time("tuning"):
            result = tune_prompts(_ReportedTexts(matcher.extractor), embedded, source.classes, pool, current,
                                  shots=shots, keep=keep, seed=knobs.seed, selection=selection, templates=templates,
                                  meta=tuning_meta(matcher, source, pool))
    return result, write_tuning(out, result, knobs, matcher, timer)


class _ReportedTexts:
    """The text tower as :func:`tune_prompts` uses it (``encode_texts``), counted on the "embedding prompts" stage."""

    def __init__(self, extractor: Any) -> None:
        self._extractor = extractor

    def encode_texts(self, texts: Sequence[str]) -> Any:
        texts = list(texts)
        if not texts:
            return self._extractor.encode_texts(texts)
        st = progress.stage("embedding prompts", unit="prompts")
        st.add_total(len(texts))
        return progress.reported_batches(self._extractor.encode_texts, texts, st)


def check_options(cfg: DictConfig, shots: int, selection: str, out: Any) -> tuple[Knobs, Path]:
    """``--selection``, ``--shots``, the knobs and ``--out`` checked before any work."""
    if selection not in SELECTIONS:
        raise ConfigError(f"--selection must be one of {', '.join(SELECTIONS)}, got {selection!r}")
    split_per_class([], [], shots, 0)  # validates --shots
    knobs = validate_knobs(cfg)
    out = Path(out).expanduser()
    if out.is_dir():
        raise ConfigError(f"--out {out} is a directory; give the prompt file's path, e.g. {out / 'tuned.yaml'}")
    return knobs, out


def prompted_matcher(cfg: DictConfig) -> tuple[Any, Any]:
    """The configured semantic matcher and its prompt set (the prompts tuning starts from).

    Raises:
        ConfigError: a visual-only matcher, or one without a prompt set.
    """
    matcher = semantic_matcher(cfg)
    current = matcher.prompt_set if isinstance(matcher, PromptedMatcher) else None
    if current is None:
        raise ConfigError(f"matcher {type(matcher).__name__} has no prompt set to start from",
                          hint="use matcher=clip_semfeat")
    return matcher, current


def gather_candidates(cfg: DictConfig, source: CropSource, current: Any, *, candidate_files: Sequence[str],
                      use_current: bool, use_lvis: bool | None, ask: Callable[[str, list[str]], str] | None,
                      from_folder: bool, templates: Sequence[str] | None
                      ) -> tuple[dict[str, list[Candidate]], tuple[str, ...] | list[str]]:
    """Every class's candidate descriptions: the current prompt set's, the files', LVIS synonyms, typed ones.

    Returns:
        ``(label → candidates, duplicates dropped; the templates of the new descriptions)``.
    """
    from objm.prompts.templates import DEFAULT_TEMPLATES, check_templates

    classes = source.classes
    sources: list[dict[str, list[Candidate]]] = []
    from_files = []
    for path in candidate_files:
        found, file_templates = file_candidates(path, classes)
        from_files.append(found)
        if templates is None and file_templates is not None:
            templates = list(file_templates)
    templates = check_templates(list(templates), "--template") if templates else DEFAULT_TEMPLATES
    if use_current:
        sources.append({c: current_candidates(current, c) for c in classes})
    sources.extend(from_files)
    dataset_name = None if from_folder else source.name
    if use_lvis or (use_lvis is None and dataset_name == "lvis"):
        if dataset_name != "lvis":
            raise ConfigError("--lvis-synonyms needs dataset=lvis (the synonyms come from its annotation file)")
        from objm.registry import create_plugin  # the prompt set by name: the core imports no plugin

        syn = create_plugin("prompts", "lvis_synonyms",
                            annotations=str(cfg.dataset.get("annotations") or "") or None,
                            root=cfg.dataset.get("root"), split=cfg.dataset.get("split", "train"),
                            templates=templates)
        sources.append({c: current_candidates(syn, c, "lvis") for c in classes})
    if ask is not None:
        so_far = merge_candidates(classes, *sources)
        sources.append({c: typed_candidates(ask(c, [x.description for x in so_far.get(c, [])]), templates)
                        for c in classes})
    pool = merge_candidates(classes, *sources)
    if not any(len(v) > 1 for v in pool.values()):
        shipped = " (dataset=sim ships pkg://objm_datasets/sim_descriptions.yaml)" if dataset_name == "sim" else ""
        log.warning("no class has more than one candidate description: nothing to choose; "
                    "add --candidates FILE%s, --interactive, or a prompt set with several descriptions", shipped)
    return pool, templates


def tuning_meta(matcher: Any, source: CropSource, pool: dict[str, list[Candidate]]) -> dict[str, Any]:
    """The prompt file's ``meta`` block: model, weights, crops, objm version, candidate sources."""
    from objm import __version__

    extractor = matcher.extractor
    return {"model": (extractor.model_id if isinstance(extractor, NamedModel) else None) or type(extractor).__name__,
            "weights": weights_identity(matcher), "crops": source.name, "objm": __version__,
            "candidates": sorted({c.source for cands in pool.values() for c in cands})}


def write_tuning(out: Path, result: TuningResult, knobs: Knobs, matcher: Any, timer: StageTimer) -> dict[str, Any]:
    """Write the prompt file and the report (the results header first); returns both paths."""
    from objm.io.atomic import atomic_write_json
    from objm.prompts.file_format import write_prompt_file

    paths = {"prompts": write_prompt_file(out, result.prompt_file), "report": out.with_suffix(".report.json")}
    result.report["prompt_file"] = str(paths["prompts"])
    header = results_header("prompts tune", seed=knobs.seed, model=matcher, device=knobs.device,
                            timings={**timer.rounded(4), "total": round(timer.elapsed(), 4)})
    result.report = {**header, **result.report}
    atomic_write_json(paths["report"], result.report)
    return paths
