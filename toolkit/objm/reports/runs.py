"""Past runs at a glance (``objm runs``): find run directories, read each one's state.

A run directory is a folder holding objm's ``config.yaml`` (with ``overrides.yaml`` or a
log beside it) and/or ``results.json`` or a log: ``problems.jsonl`` (``run``),
``predictions.jsonl`` (``classify``) or ``episodes.jsonl`` (``rearrange``). Its status is:

* ``finished``: ``results.json`` is present and valid (:func:`objm.reports.collect.load_run`);
* ``partial``: no ``results.json`` (killed or still running): the log's lines are counted;
* ``damaged``: ``results.json`` or ``config.yaml`` is unreadable or inconsistent.

An unfinished run (partial or damaged) carries the command line that resumes it, rebuilt
from its ``overrides.yaml``: ``objm <command> <overrides…> hydra.run.dir=<dir>``.
"""

from __future__ import annotations

import json
import os
import re
import shlex
from dataclasses import asdict, dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any, Iterable

from objm.reports.resume_hint import HEADLINE, OVERRIDES, hydra_command, resume_command
from objm.runs.runlog import RUN_LOG

__all__ = ["RunInfo", "LOGS", "HEADLINE", "find_run_dirs", "read_run", "list_runs", "parse_since", "filter_runs",
           "resume_command"]

RESULTS, CONFIG = "results.json", "config.yaml"
#: Each command's log (one line per problem, crop or episode) and what it counts.
LOGS = {"problems.jsonl": ("run", "problems"), "predictions.jsonl": ("classify", "crops"),
        "episodes.jsonl": ("rearrange", "episodes")}
#: Each command's headline metric in ``results.json``'s ``metrics``.
#: ``results.json`` keys holding each command's count (first present wins).
_COUNT_KEYS = {"run": ("n_problems",), "classify": ("n_crops",), "rearrange": ("episodes", "n_problems"),
               "calibrate": ("n_problems",)}


@dataclass
class RunInfo:
    """One run directory as ``objm runs`` lists it (a ``--format json`` record).

    Attributes:
        directory: the run directory (absolute).
        command: ``run``, ``classify`` or ``rearrange`` (None if nothing says).
        matcher, dataset, setting: from ``results.json``, else ``config.yaml``.
        status: ``finished``, ``partial`` or ``damaged``.
        metric: the headline metric's name (:data:`HEADLINE`), value: its value from ``results.json``.
        count, unit: problems / crops / episodes (``results.json``, else the log's lines).
        weights: ``random``, ``pretrained`` or ``none`` as ``results.json`` records it, else None.
        wall_s: the run's wall time in seconds: summed over every invocation that ``run.log`` says
            ended (a resumed run's too), else ``results.json``'s ``timings_s``, else None.
        invocations: how many invocations ``run.log`` says ended (finished, failed or
            interrupted); None where it has no such line.
        date: ``results.json``'s ``created``, else the newest file's time (ISO 8601).
        reason: why a run is damaged (or what is missing), else None.
        resume: the shell command that resumes an unfinished run, else None.
    """

    directory: str
    command: str | None
    matcher: str | None
    dataset: str | None
    setting: str | None
    status: str
    metric: str | None
    value: float | None
    count: int | None
    unit: str | None
    weights: str | None
    wall_s: float | None
    date: str
    reason: str | None = None
    resume: str | None = None
    invocations: int | None = None

    def when(self) -> datetime:
        """:attr:`date` as an aware datetime."""
        return datetime.fromisoformat(self.date)

    def record(self) -> dict[str, Any]:
        """The JSON record of this run."""
        return asdict(self)


def _looks_like_run(path: Path) -> bool:
    names = {p.name for p in path.iterdir()} if path.is_dir() else set()
    logs = bool(names & set(LOGS))
    return RESULTS in names or logs or (CONFIG in names and OVERRIDES in names)


def find_run_dirs(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Every run directory at or below ``paths`` (hidden folders and a run's sub-folders are not searched).

    Raises:
        DataError: a path is not a directory.
    """
    from objm.errors import DataError

    found: dict[Path, None] = {}
    for given in paths:
        path = Path(given)
        if not path.is_dir():
            raise DataError(f"{path} is not a directory",
                            hint="give a folder of runs, e.g. objm runs outputs (the default)")
        for root, dirs, _files in os.walk(path):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            here = Path(root)
            if _looks_like_run(here):
                found[here.resolve()] = None
                dirs[:] = []
    return list(found)


def _count_lines(file: Path) -> int:
    """Complete (newline-terminated, non-blank) lines of a log."""
    try:
        with file.open("rb") as f:
            return sum(1 for line in f if line.endswith(b"\n") and line.strip())
    except OSError:
        return 0


def _name(value: Any) -> str | None:
    if isinstance(value, dict):
        value = value.get("_name_")
    return None if value is None else str(value)


def _load_config(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    """(config, problem): the run's ``config.yaml`` or why it cannot be read (None, None if absent)."""
    from objm.errors import ObjmError
    from objm.io.strict_yaml import load_yaml

    file = path / CONFIG
    if not file.is_file():
        return None, None
    try:
        loaded = load_yaml(file)
    except ObjmError as exc:
        return None, f"{CONFIG} is unreadable ({exc.message})"
    if not isinstance(loaded, dict):
        return None, f"{CONFIG} is not a mapping"
    return loaded, None


def _newest_mtime(path: Path) -> datetime:
    times = [p.stat().st_mtime for p in path.iterdir() if p.is_file()] or [path.stat().st_mtime]
    return datetime.fromtimestamp(max(times)).astimezone()


def _created(results: dict[str, Any] | None, path: Path) -> datetime:
    created = (results or {}).get("created")
    if isinstance(created, str):
        for fmt in ("%Y-%m-%dT%H:%M:%S%z", None):
            try:
                return datetime.strptime(created, fmt) if fmt else datetime.fromisoformat(created)
            except ValueError:
                continue
    return _newest_mtime(path)


def _number(value: Any) -> float | None:
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _crop_folder(results: dict[str, Any], cfg: dict[str, Any]) -> str | None:
    """``folder:<path>`` for a run over a crop folder (``crops=DIR``), else None."""
    source = results.get("crop_source")
    if isinstance(source, str) and source.startswith("folder:"):
        return source
    crops = cfg.get("crops")
    return f"folder:{crops}" if isinstance(crops, str) and crops else None


def read_run(path: Path) -> RunInfo:
    """The state of one run directory (never raises for a damaged one: its status says so)."""
    from objm.reports.collect import RunEntry, load_run

    path = Path(path).resolve()
    logs = [name for name in LOGS if (path / name).is_file()]
    config, config_problem = _load_config(path)
    raw: dict[str, Any] | None = None
    reason: str | None = None
    status = "partial"
    if (path / RESULTS).is_file():
        loaded = load_run(path)
        if isinstance(loaded, RunEntry):
            raw, status = loaded.results, "finished"
        else:
            status, reason = "damaged", loaded.reason.split(": rerun")[0]
            try:  # what can still be read of it (command, choices) names the run
                maybe = json.loads((path / RESULTS).read_text(encoding="utf-8"))
                raw = maybe if isinstance(maybe, dict) else None
            except (OSError, UnicodeDecodeError, ValueError):
                raw = None
    else:
        reason = f"no {RESULTS}" + (f"; {logs[0]} has the finished part" if logs else "")
    if config_problem:
        status, reason = "damaged", "; ".join(filter(None, [reason if status == "damaged" else None, config_problem]))
    results = raw or {}
    command = results.get("command") if isinstance(results.get("command"), str) else None
    command = command or (LOGS[logs[0]][0] if logs else None) or hydra_command(path)
    choices = results.get("choices") if isinstance(results.get("choices"), dict) else {}
    cfg = config or {}
    matcher = _name(choices.get("matcher")) or _name(results.get("matcher")) or _name(cfg.get("matcher"))
    dataset = _name(choices.get("dataset")) or _name(results.get("dataset")) or _name(cfg.get("dataset"))
    setting = results.get("setting") if isinstance(results.get("setting"), str) else None
    crops = _crop_folder(results, cfg)
    if crops is not None:  # classify/prompts crops=DIR: the folder's crops, not the dataset group's
        dataset, setting = crops, None
    elif setting is None and isinstance(cfg.get("dataset"), dict):  # as results.json writes it: setting/difficulty
        parts = [cfg["dataset"].get(k) for k in ("setting", "difficulty")]
        setting = "/".join(str(p) for p in parts if isinstance(p, str)) or None
    metric = HEADLINE.get(command or "", "accuracy")
    metrics = results.get("metrics") if isinstance(results.get("metrics"), dict) else {}
    value = _number(metrics.get(metric)) if status == "finished" else None
    unit = LOGS[logs[0]][1] if logs else {c: u for c, u in LOGS.values()}.get(command or "")
    count = None
    if status == "finished":
        count = next((int(results[k]) for k in _COUNT_KEYS.get(command or "", ("n_problems",))
                      if _number(results.get(k)) is not None), None)
    if count is None and logs:
        count = _count_lines(path / logs[0])
    timings = results.get("timings_s") if isinstance(results.get("timings_s"), dict) else {}
    wall = _number(timings.get("wall")) or _number(timings.get("total"))
    logged, invocations = logged_wall(path / RUN_LOG)
    if invocations:
        wall = logged
    weights = results.get("weights") if isinstance(results.get("weights"), str) else None
    resume = None
    if status != "finished":
        resume, why = resume_command(path, command)
        if why:
            reason = "; ".join(filter(None, [reason, why]))
    return RunInfo(directory=str(path), command=command, matcher=matcher, dataset=dataset, setting=setting,
                   status=status, metric=metric, value=value, count=count, unit=unit, weights=weights,
                   wall_s=wall, date=_created(raw, path).isoformat(timespec="seconds"), reason=reason, resume=resume,
                   invocations=invocations or None)


#: ``run.log``'s last line of an invocation (:func:`objm.runs.runlog.log_job_end`).
_ENDED = re.compile(r"\]\[objm\.job\]\[(?:INFO|ERROR)\] (?:finished in|failed after|interrupted after) "
                    r"([0-9]+(?:\.[0-9]+)?) s\b")


def logged_wall(log: Path) -> tuple[float, int]:
    """``(seconds, invocations)``: the wall time of every invocation ``log`` says ended, summed.

    A run killed outright (no last line) is not counted; an unreadable log counts nothing.
    """
    total, n = 0.0, 0
    try:
        with log.open(encoding="utf-8", errors="replace") as fh:
            for line in fh:
                m = _ENDED.search(line)
                if m:
                    total, n = total + float(m.group(1)), n + 1
    except OSError:
        return 0.0, 0
    return total, n


def list_runs(paths: Iterable[str | os.PathLike]) -> list[RunInfo]:
    """Every run under ``paths``, newest first (ties: by directory)."""
    runs = [read_run(p) for p in find_run_dirs(paths)]
    runs.sort(key=lambda r: r.directory)
    runs.sort(key=lambda r: r.when(), reverse=True)
    return runs


_SPAN = re.compile(r"^(\d+(?:\.\d+)?)\s*([mhdw])$")
_UNITS = {"m": "minutes", "h": "hours", "d": "days", "w": "weeks"}


def parse_since(text: str, now: datetime | None = None) -> datetime:
    """``--since``: a date ``YYYY-MM-DD`` (local midnight) or a span back from now (``30m``, ``6h``, ``2d``, ``1w``).

    Raises:
        ConfigError: neither form.
    """
    from objm.errors import ConfigError

    text = text.strip()
    match = _SPAN.match(text.lower())
    if match:
        return (now or datetime.now().astimezone()) - timedelta(**{_UNITS[match.group(2)]: float(match.group(1))})
    try:
        return datetime.strptime(text, "%Y-%m-%d").astimezone()
    except ValueError:
        raise ConfigError(f"--since {text!r} is neither a date nor a span",
                          hint="give a date like 2026-01-31 or a span like 30m, 6h, 2d, 1w") from None


def filter_runs(runs: list[RunInfo], command: str | None = None, matcher: str | None = None,
                since: datetime | None = None) -> list[RunInfo]:
    """The runs of ``command``, with ``matcher``, dated at or after ``since`` (None: any)."""
    return [r for r in runs if (command is None or r.command == command)
            and (matcher is None or r.matcher == matcher) and (since is None or r.when() >= since)]
