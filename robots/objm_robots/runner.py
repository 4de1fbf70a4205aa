"""``objm rearrange``'s work: episodes → ``episodes.jsonl``, pictures, ``results.json``.

The run directory holds ``config.yaml``, ``overrides.yaml``, ``episodes.jsonl`` (one line
per finished episode, appended as each ends), ``episode_NNN/`` pictures, and
``results.json`` (written atomically at the end, from every record, old and new). An
episode depends only on (seed, index), so a rerun into the same directory skips the
episodes already in ``episodes.jsonl`` and ends with the same results.
"""

from __future__ import annotations

import inspect
import json
import logging
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from objm.config.compose import plugin_config, plugin_name
from objm.config.knobs import validate_seed
from objm.plugin_args import check_arguments
from objm.config.plugins import build_plugin
from objm.errors import ConfigError, ObjmError
from objm.io.atomic import append_line, read_appended_records
from objm.protocols import ModelBacked
from objm.registry import unknown_message
from objm.runs.header import results_header, weights_identity
from objm.runs.resume import seal as seal_record
from objm.runs.rundir import RESULTS_SCHEMA_VERSION, RunDir
from objm_robots.episode import STAGES, run_episode
from objm_robots.pictures import (bin_outline, goal_marks, rollout_captions, save_matches, save_overview,
                                  save_rollout)
from objm_robots.table3 import paper_row
from objm_robots.tasks.open_world_metrics import (open_world_failures, open_world_note, summarise_open_world,
                                                  verify_open_world)
from objm_robots.tasks.rearrange import TASK_KEYS, RearrangeTask
from objm_robots.world.occlusion import OCCLUDED_BELOW

__all__ = ["run_rearrangement", "read_episodes", "summarise", "build_task", "scene_keys", "EPISODES"]

log = logging.getLogger("objm.rearrange")

EPISODES = "episodes.jsonl"
_FORMATS = ("gif", "mp4")


def _int(cfg: DictConfig, key: str, minimum: int) -> int:
    value = cfg.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}", hint=f"e.g. {key}={max(minimum, 3)}")
    return value


def _verify_episode(record: dict[str, Any]) -> str | None:
    """Why an ``episodes.jsonl`` line cannot be reused, or None (its counts must add up)."""
    episode, objects, matching = record.get("episode"), record.get("objects"), record.get("matching")
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0 or not isinstance(objects, list) \
            or not isinstance(matching, dict):
        return "malformed episode"
    correct, valid = matching.get("correct"), matching.get("valid")
    if any(isinstance(v, bool) or not isinstance(v, int) for v in (correct, valid)) or not 0 <= correct <= valid:
        return "matching counts out of range"
    if record.get("n_objects") != len(objects) \
            or record.get("objects_in_place") != sum(bool(o.get("success")) for o in objects if isinstance(o, dict)):
        return "object counts do not add up"
    # Distractors and missing goal objects: their outcomes and counts re-derived from the matching and the moves.
    return verify_open_world(record)


def read_episodes(path: Path, seal: tuple[str, dict[str, Any]] | None = None) -> dict[int, dict[str, Any]]:
    """Finished episodes in ``episodes.jsonl``, by index (a truncated last line is dropped,
    and the file rewritten without it so appends start clean).

    Args:
        path: the file.
        seal: ``(config_hash, config_knobs)`` of this run (:meth:`objm.runs.rundir.RunDir.seal_for`): only lines
            sealed with it are reused (a line of another config refuses the file; an unsealed, edited or
            inconsistent one is run again). None: read without those checks (reports).
    """
    if seal is None:
        return read_appended_records(path, key=lambda r: r["episode"],
                                     valid=lambda r: isinstance(r.get("episode"), int) and "objects" in r)
    from objm.runs.resume import read_sealed_records

    return read_sealed_records(path, key=lambda r: r["episode"], chash=seal[0], knobs=seal[1],
                               verify=_verify_episode, what="episode")


#: The scene group's options: the task's constructor keywords but ``success_cm`` (a top-level knob)
#: and the ``task`` group's (:data:`~objm_robots.tasks.rearrange.TASK_KEYS`).
_NOT_SCENE = ("success_cm", *TASK_KEYS)


def scene_keys() -> list[str]:
    """The keys of the ``scene`` config group (``conf/scene/*.yaml``): :class:`RearrangeTask`'s keywords."""
    params = inspect.signature(RearrangeTask).parameters
    return [k for k in params if k not in _NOT_SCENE]


def _group(cfg: DictConfig, group: str, known: list[str] | tuple[str, ...], where: str) -> dict[str, Any]:
    """A config group's node as a dict, its keys checked (an unknown one: one line, with the closest key)."""
    node = OmegaConf.to_container(cfg[group], resolve=True) if cfg.get(group) is not None else {}
    assert isinstance(node, dict)
    unknown = sorted(str(k) for k in set(node) - set(known))
    if unknown:
        raise ConfigError(unknown_message(f"{group} setting", unknown[0], list(known)), hint=f"the keys of {where}")
    return node


def build_task(cfg: DictConfig) -> RearrangeTask:
    """The task of the ``scene`` and ``task`` groups (checked against :class:`RearrangeTask`'s signature)
    and ``success_cm``.

    Raises:
        ConfigError: an unknown scene or task key (one line, with the closest key), or a value the
            task refuses (one line naming ``scene.KEY`` or ``task.KEY``).
    """
    scene = _group(cfg, "scene", scene_keys(), "conf/scene/tabletop.yaml")
    task = _group(cfg, "task", TASK_KEYS, "conf/task/rearrange.yaml")
    try:
        return RearrangeTask(success_cm=cfg.get("success_cm", 3.0), **scene, **task)
    except ObjmError:
        raise
    except (TypeError, ValueError) as exc:  # a value of the wrong type: say which, in one line
        check_arguments("scene", "tabletop", RearrangeTask, scene)
        check_arguments("task", "rearrange", RearrangeTask, task)
        raise ConfigError(f"invalid scene config: {' '.join(str(exc).split())}") from exc


@dataclass
class _Knobs:
    """The run's top-level knobs, checked."""

    episodes: int
    seed: int
    retries: int
    fmt: str
    record: bool
    pictures: bool


def _knobs(cfg: DictConfig) -> _Knobs:
    episodes, seed, retries = _int(cfg, "episodes", 1), validate_seed(cfg.get("seed")), _int(cfg, "grasp_retries", 0)
    fmt = str(cfg.get("record_format", "gif"))
    if fmt not in _FORMATS:
        raise ConfigError(f"record_format={fmt!r} is not valid; use one of: {', '.join(_FORMATS)}")
    return _Knobs(episodes=episodes, seed=seed, retries=retries, fmt=fmt, record=bool(cfg.get("record", False)),
                  pictures=bool(cfg.get("pictures", True)))


@dataclass
class _Parts:
    """The run's constructed parts: the task and the plugins."""

    task: RearrangeTask
    env: Any
    segmenter: Any
    matcher: Any
    assigner: Any


def _build_parts(cfg: DictConfig) -> _Parts:
    """Construct every part first: a bad option (or absent weights) fails before any work."""
    return _Parts(task=build_task(cfg), env=build_plugin("robot", cfg.robot),
                  segmenter=build_plugin("segmenter", cfg.segmenter), matcher=build_plugin("matcher", cfg.matcher),
                  assigner=build_plugin("assigner", cfg.assigner))


def run_rearrangement(cfg: DictConfig, run_dir: str | Path, overrides: list[str],
                      choices: dict[str, str] | None = None, show_progress: bool = True) -> dict[str, Any]:
    """Run the configured rearrangement episodes.

    Args:
        cfg: the composed ``rearrange`` config.
        run_dir: the run directory (rerunning into it resumes).
        overrides: command-line overrides (recorded in ``overrides.yaml``).
        choices: config group choices, recorded in the results.
        show_progress: draw a progress bar over episodes.

    Returns:
        The ``results.json`` content.
    """
    t_start = time.perf_counter()
    knobs = _knobs(cfg)
    parts = _build_parts(cfg)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    rd = RunDir(run_dir)
    try:
        with rd.lock():
            records, reused, seal = _resume(rd, resolved, overrides, knobs.episodes)
            _run_episodes(rd, parts, knobs, records, seal, show_progress)
            results = _results(cfg, parts, knobs, records, reused=reused, seal=seal, rd=rd, choices=choices)
            results["timings_s"]["wall"] = round(time.perf_counter() - t_start, 3)
            rd.write_results(results)
    finally:
        parts.env.close()  # idempotent: also when the directory is refused or held by another run
    m = results["metrics"]
    log.info("occlusion: %d object(s) less than 95%% visible in the first image, in %d of %d episode(s)",
             m["occluded_objects"], m["episodes_with_occlusion"], results["episodes"])
    return results


def _resume(rd: RunDir, resolved: dict[str, Any], overrides: list[str],
            episodes: int) -> tuple[dict[int, dict[str, Any]], int, tuple[str, dict[str, Any]]]:
    """Prepare the run directory: ``(finished episodes by index, how many are reused, the seal)``."""
    resumed = rd.prepare(resolved, overrides)
    path = rd.path / EPISODES
    seal = rd.seal_for(resolved)
    records = read_episodes(path, seal) if resumed else {}
    if not resumed and path.exists():
        path.unlink()
    if resumed and records:
        log.info("resuming %s: %d episode(s) already done", rd.path, len(records))
    return records, len([i for i in records if i < episodes]), seal


def _run_episodes(rd: RunDir, parts: _Parts, knobs: _Knobs, records: dict[int, dict[str, Any]],
                  seal: tuple[str, dict[str, Any]], show_progress: bool) -> None:
    """Run every episode not in ``records`` (adding it there and to ``episodes.jsonl`` as it ends)."""
    from objm.runs.progress import Stages

    path = rd.path / EPISODES
    try:
        with Stages(show=show_progress) as stages:
            episodes = stages.stage("episodes", total=knobs.episodes, unit="episodes",
                                    done=min(len(records), knobs.episodes)).start()
            for i in range(knobs.episodes):
                if i in records:
                    continue
                rec, art = run_episode(parts.env, parts.task, parts.segmenter, parts.matcher, parts.assigner,
                                       seed=knobs.seed, index=i, grasp_retries=knobs.retries, record=knobs.record)
                _save_pictures(rd.path / f"episode_{i:03d}", i, rec, art, parts, knobs)
                append_line(path, json.dumps(seal_record(rec, *seal), separators=(",", ":")))
                records[i] = rec
                episodes.advance(1, objects_in_place=rec["objects_in_place"],
                                 correct_matches=rec["matching"]["correct"])
    except KeyboardInterrupt:
        from objm.runs.runlog import resume_hint

        log.warning("interrupted: %d episode(s) saved in %s; %s to resume", len(records), path, resume_hint(rd.path))
        raise
    finally:
        parts.env.close()


def _save_pictures(folder: Path, i: int, rec: dict[str, Any], art: Any, parts: _Parts, knobs: _Knobs) -> None:
    """``episode_NNN/``: the overview and matches pictures (``pictures``), the rollout videos (``record``).

    The final panel of the overview marks each object's goal with its error; every frame of
    the rollout says its step, the arm's stage and the object being moved; with random
    weights every picture says so.
    """
    random = weights_identity(parts.matcher) == "random"
    if knobs.pictures:
        title = (f"episode {i}: {rec['objects_in_place']}/{rec['n_objects']} objects within "
                 f"{parts.task.success_m * 100:g} cm, matching {rec['matching']['correct']}/"
                 f"{rec['matching']['valid']}{_occlusion_note(rec)}{open_world_note(rec)}")
        objects = rec["objects"]
        marks = None if art.goal_centres is None or art.final_centres is None else goal_marks(
            art.final.camera, art.goal_centres, art.final_centres, [o["label"] for o in objects],
            [o["error_cm"] for o in objects], [o["success"] for o in objects])
        task = parts.task
        bin_uv = bin_outline(art.final.camera, task.bin.centre, task.bin.size, task.table.top_z) \
            if getattr(task, "clear_distractors", False) and art.final.camera is not None else None
        save_overview(folder / "overview.png", art.goal.rgb, art.initial.rgb, art.final.rgb, title, marks=marks,
                      success_cm=task.success_m * 100, random_weights=random, bin_uv=bin_uv)
        save_matches(folder / "matches.png", art.target, art.source, art.assignment, art.correct,
                     random_weights=random)
    if knobs.record:
        captions = rollout_captions(art.frame_steps, art.frame_stages, rec.get("events", []),
                                    [c.label for c in art.source], [c.label for c in art.target])
        save_rollout(folder / f"rollout.{knobs.fmt}", art.frames, fps=parts.env.video_fps,
                     captions=captions if len(captions) == len(art.frames) else None, random_weights=random)
        # robot.wrist_camera=true: one wrist view above each object before its grasp.
        save_rollout(folder / f"wrist.{knobs.fmt}", art.wrist, fps=1.0, random_weights=random)


def _results(cfg: DictConfig, parts: _Parts, knobs: _Knobs, records: dict[int, dict[str, Any]], *, reused: int,
             seal: tuple[str, dict[str, Any]], rd: RunDir, choices: dict[str, str] | None) -> dict[str, Any]:
    """``results.json``: the metrics of the first ``episodes`` records and the run's header."""
    done = [records[i] for i in sorted(records) if i < knobs.episodes]
    results = summarise(done, parts.task)
    matcher = parts.matcher
    results.update({
        # schema_version, command, status, config_hash, seed, choices, weights, run_dir, created, provenance
        **results_header("rearrange", seed=knobs.seed, model=matcher, choices=choices, config_hash=seal[0],
                         run_dir=rd.path),
        "robot": plugin_name(cfg.robot, "robot"),
        "segmenter": plugin_name(cfg.segmenter, "segmenter"),
        "matcher": plugin_name(cfg.matcher, "matcher"),
        "assigner": plugin_name(cfg.assigner, "assigner"),
        "matcher_config": plugin_config(cfg.matcher),
        "paper": paper_row(plugin_name(cfg.matcher, "matcher"), plugin_config(cfg.matcher), parts.task.setting),
        "episodes_reused": reused,
    })
    return results


def summarise(records: list[dict[str, Any]], task: RearrangeTask) -> dict[str, Any]:
    """The run's metrics from its episode records.

    Args:
        records: ``episodes.jsonl`` records, in episode order.
        task: the task (setting, success distance).

    Returns:
        The metric part of ``results.json``.
    """
    correct = sum(r["matching"]["correct"] for r in records)
    valid = sum(r["matching"]["valid"] for r in records)
    errors = [o["error_cm"] for r in records for o in r["objects"]]
    in_place = sum(r["objects_in_place"] for r in records)
    n_obj = sum(r["n_objects"] for r in records)
    seconds = {k: round(sum(r["seconds"].get(k, 0.0) for r in records), 3) for k in (*STAGES, "total")}
    failures = Counter(_reason(o["failure"]) for r in records for o in r["objects"] if o["failure"])
    failures.update(f"matching failed: {r['matching']['error']}" for r in records if r["matching"].get("error"))
    failures.update(open_world_failures(records))
    n = len(records)
    occluded = [r.get("occluded_objects", 0) for r in records]
    return {
        "metrics": {
            "accuracy": correct / valid if valid else None,
            "correct": correct,
            "valid": valid,
            "object_success": in_place / n_obj if n_obj else None,
            "objects_in_place": in_place,
            "objects": n_obj,
            "episode_success": sum(bool(r["success"]) for r in records) / n if n else None,
            "episodes_succeeded": sum(bool(r["success"]) for r in records),
            "mean_error_cm": round(float(np.mean(errors)), 3) if errors else None,
            "median_error_cm": round(float(np.median(errors)), 3) if errors else None,
            # Objects less than 95 % visible in their episode's first image, and the episodes with any.
            "occluded_objects": sum(occluded),
            "episodes_with_occlusion": sum(k > 0 for k in occluded),
            "occluded_in_place": sum(bool(o["success"]) for r in records for o in r["objects"]
                                     if _occluded(o)),
            # scene.distractors / scene.missing (objects above are the achievable ones), and the matching's
            # open-world figures, all re-derived from each record's objects, matching and moves.
            **summarise_open_world(records),
        },
        "n_problems": n,  # one matching problem per episode (results readers expect it)
        "episodes": n,
        # The scenes come from the simulated world; objects per scene play n_way's part in reports.
        "dataset": "sim",
        "n_way": task.n_range[0] if task.n_range[0] == task.n_range[1] else None,
        "setting": task.setting,
        "n_objects": list(task.n_range) if task.n_range[0] != task.n_range[1] else task.n_range[0],
        "rearrangements_per_goal": task.rearrangements_per_goal,
        "distractors": _span(task.distractors),
        "missing": _span(task.missing),
        "clear_distractors": task.clear_distractors,
        "success_cm": task.success_m * 100,
        "steps": sum(r["steps"] for r in records),
        "grasp_attempts": sum(r["grasp_attempts"] for r in records),
        "grasp_failures": sum(r["grasp_failures"] for r in records),
        "moves": sum(r["moves"] for r in records),
        "buffer_moves": sum(r["buffer_moves"] for r in records),
        "bin_moves": sum(r.get("bin_moves", 0) for r in records),
        "failures": dict(failures.most_common()),
        "per_episode": [{
            "episode": r["episode"], "success": r["success"], "matching_correct": r["matching"]["correct"],
            "matching_valid": r["matching"]["valid"], "steps": r["steps"], "grasp_attempts": r["grasp_attempts"],
            "grasp_failures": r["grasp_failures"], "seconds": r["seconds"],
            "occluded_objects": r.get("occluded_objects", 0),
            "objects": [{"label": o["label"], "error_cm": o["error_cm"], "success": o["success"],
                         "visible_fraction": o.get("visible_fraction")} for o in r["objects"]],
            "distractors": [{"label": d["label"], "outcome": d["outcome"], "displacement_cm": d["displacement_cm"]}
                            for d in r.get("distractors") or []],
            "missing": [{"label": m["label"], "reported": m["reported"]} for m in r.get("missing") or []],
        } for r in records],
        "timings_s": {**seconds, "per_episode": round(seconds["total"] / n, 3) if n else None},
    }


def _span(span: tuple[int, int]) -> int | list[int]:
    """A count as configured: ``k``, or ``[low, high]``."""
    return span[0] if span[0] == span[1] else list(span)


def _occluded(obj: dict[str, Any]) -> bool:
    """Whether an object record was measured less than 95 % visible in the first image."""
    f = obj.get("visible_fraction")
    return f is not None and f < OCCLUDED_BELOW


def _occlusion_note(rec: dict[str, Any]) -> str:
    """``", occluded: domino 91% visible"`` for an overview's title (empty when nothing is hidden)."""
    hidden = [f"{o['label']} {100 * o['visible_fraction']:.0f}% visible" for o in rec["objects"] if _occluded(o)]
    return f", occluded: {', '.join(hidden)}" if hidden else ""


def _reason(text: str) -> str:
    """A failure reason without its per-object details, so that like failures count together."""
    import re

    text = re.sub(r"\s*\[[^\]]*\]", "", text)  # "occupied by object(s) [3] that …"
    text = re.sub(r"^\d+ failed", "failed", text)
    text = re.sub(r"^matched to the goal of a .*", "matched to another object's goal", text)
    return re.sub(r"of object \d+", "of another object", text)
