"""One self-contained HTML page of a report (``objm report --html``): ``report.html``.

The page holds the report table exactly as ``report.json`` records it (each ``<td>``
carries its cell's ``value`` and ``paper_percent`` as JSON in ``data-value`` /
``data-paper``, and shows the same text as ``report.md``: ours, the paper's figure in
parentheses, the same marks), the report's pictures (the deterioration plot, confusion
matrices), and per run a gallery of what its directory already holds:

* ``run``: each problem drawn in ``plots/`` (``match_<id>.png``, ``similarity_<id>.png``,
  :func:`objm.reports.plots.problem_plot_paths`), its per-target matches from
  ``problems.jsonl``, and the ids of the wrong problems that were not drawn, with the
  command that draws one (``plot_problem=ID``);
* ``rearrange``: each episode of ``episodes.jsonl`` with the pictures of its
  ``episode_NNN/`` folder (``overview.png``, ``matches.png``, ``rollout.gif`` …);
* any other picture a run wrote into ``plots/``.

Each problem or episode has ``data-wrong`` (``correct < valid`` in its log) and, for
episodes, ``data-failed``; checkboxes (plain JavaScript) show only those, and
``report.html#wrong`` opens the page filtered. Nothing is fetched from the network: CSS and
JavaScript are inline, a Content-Security-Policy forbids remote loads, and pictures are
``data:`` URIs up to :data:`EMBED_LIMIT` bytes in all, the rest copied into
``report_files/`` beside the page. Text is autoescaped (Jinja2). Runs are only read.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from objm.reports.collect import MergedRun
from objm.reports.table import ReportTable, _legend, _row_header, cell_text, to_json

__all__ = ["HTML_NAME", "ASSETS_DIR", "EMBED_LIMIT", "Assets", "Picture", "GalleryItem", "RunSection", "run_sections",
           "render_html", "write_html"]

HTML_NAME, ASSETS_DIR = "report.html", "report_files"
#: Bytes of pictures embedded in the page in all; the rest are copied into ``report_files/``.
EMBED_LIMIT = 64 * 2**20
#: Wrong problems without pictures listed by id per run (a 20,000-problem run lists these many).
MAX_UNDRAWN = 50
_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".webp": "image/webp", ".mp4": "video/mp4", ".webm": "video/webm"}
_EPISODE_ORDER = ("overview", "matches", "rollout", "wrist")


@dataclass
class Picture:
    """One picture on the page: its caption, ``src`` (a ``data:`` URI or a relative path), and tag."""

    caption: str
    src: str
    video: bool = False


@dataclass
class GalleryItem:
    """One problem or episode of a run's gallery.

    Attributes:
        kind: ``problem`` or ``episode``.
        id: the problem id (``sim:000003``) or ``episode 3``.
        summary: one line, e.g. ``2/3 correct``.
        wrong: some counted match is wrong (``correct < valid``) or matching failed.
        failed: an episode that did not put every object in place (None for problems).
        details: ``(what, outcome, state)`` lines: state ``correct``, ``wrong`` or ``uncounted``.
        pictures: its pictures.
    """

    kind: str
    id: str
    summary: str
    wrong: bool
    failed: bool | None = None
    details: list[tuple[str, str, str]] = field(default_factory=list)
    pictures: list[Picture] = field(default_factory=list)


@dataclass
class RunSection:
    """One run's part of the page: where it sits in the table and its gallery.

    Attributes:
        anchor: its element id (table cells link to it).
        title: ``row · column label(s)`` as the table names it.
        command: ``run``, ``classify`` or ``rearrange``.
        dirs: its run directories (shards: several).
        counts: one line: problems (episodes), how many wrong, how many drawn.
        items: the gallery: drawn problems, or episodes.
        undrawn: ids of wrong problems without pictures (at most :data:`MAX_UNDRAWN`); ``undrawn_more`` the rest.
        draw_hint: the command that draws the first of them (``plot_problem=ID``).
        pictures: its other pictures (``plots/``: a confusion matrix …).
        notes: what could not be read.
    """

    anchor: str
    title: str
    command: str
    dirs: list[str]
    weights: str | None
    random_weights: bool
    counts: str
    items: list[GalleryItem] = field(default_factory=list)
    undrawn: list[str] = field(default_factory=list)
    undrawn_more: int = 0
    draw_hint: str | None = None
    pictures: list[Picture] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    links: list[str | None] = field(default_factory=list)  # per dir: its results.json relative to the page
    run: MergedRun | None = field(default=None, repr=False)


class Assets:
    """Turns picture files into ``src`` values: ``data:`` URIs within the budget, else copies beside the page.

    Args:
        out_dir: the report folder (copies go to its ``report_files/``).
        limit: bytes to embed in all; :attr:`embedded` counts them, :attr:`copied` lists the copies.
    """

    def __init__(self, out_dir: Path, limit: int) -> None:
        self.out_dir, self.limit, self.embedded = out_dir, limit, 0
        self.copied: list[Path] = []

    def src(self, path: Path) -> str:
        """``path``'s picture as a ``data:`` URI, or as ``report_files/<digest>_<name>`` once the budget is spent.

        Raises:
            OSError: the file cannot be read (or the copy written).
        """
        data = path.read_bytes()
        if self.embedded + len(data) <= self.limit:
            self.embedded += len(data)
            return f"data:{_MIME[path.suffix.lower()]};base64,{base64.b64encode(data).decode('ascii')}"
        from objm.io.atomic import atomic_open

        name = f"{hashlib.sha256(data).hexdigest()[:12]}_{path.name}"  # the same bytes: one copy
        target = self.out_dir / ASSETS_DIR / name
        if target not in self.copied:
            with atomic_open(target, "wb", fsync=False) as fh:
                fh.write(data)
            self.copied.append(target)
        return f"{ASSETS_DIR}/{name}"

    def picture(self, path: Path, caption: str, notes: list[str]) -> Picture | None:
        """A :class:`Picture` of ``path``, or None (and a line in ``notes``) if it cannot be read."""
        try:
            return Picture(caption, self.src(path), video=_MIME[path.suffix.lower()].startswith("video/"))
        except OSError as exc:  # a picture is a by-product: say so, keep the page
            notes.append(f"cannot read {path}: {exc.strerror or exc}")
            return None


def _jsonl(path: Path, notes: list[str]) -> list[dict[str, Any]]:
    """The dict lines of a JSON-lines log, read only (a truncated or foreign line is passed over)."""
    if not path.is_file():
        return []
    records, bad = [], 0
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        notes.append(f"cannot read {path}: {exc}")
        return []
    for line in lines:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            bad += line.strip() != ""
            continue
        if isinstance(record, dict):
            records.append(record)
    if bad:
        notes.append(f"{path.name}: {bad} unreadable line(s) passed over")
    return records


def _count(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _is_wrong(correct: Any, valid: Any, error: Any = None) -> bool:
    c, v = _count(correct), _count(valid)
    return bool(error) or (c is not None and v is not None and c < v)


def _state(ok: Any) -> str:
    return "correct" if ok is True else "wrong" if ok is False else "uncounted"


def _problem_details(rec: dict[str, Any]) -> list[tuple[str, str, str]]:
    """Per target: ``(target label, the source label it was given, state)`` from a ``problems.jsonl`` line."""
    targets, sources = rec.get("target_labels") or [], rec.get("source_labels") or []
    assignment, oks = rec.get("assignment") or [], rec.get("target_correct") or []
    out = []
    for i, label in enumerate(targets):
        a = assignment[i] if i < len(assignment) else -1
        given = str(sources[a]) if _count(a) is not None and 0 <= a < len(sources) else "unmatched"
        out.append((f"t{i} {label}", f"s{a} {given}" if given != "unmatched" else given,
                    _state(oks[i] if i < len(oks) else None)))
    return out


def _problems(section: RunSection, run_dir: Path, assets: Assets) -> None:
    """``run``: a card per drawn problem; the wrong ones not drawn by id, with the command drawing one."""
    from objm.reports.plots import problem_plot_paths
    from objm.reports.runs import resume_command

    records = {str(r.get("id")): r for r in _jsonl(run_dir / "problems.jsonl", section.notes) if "id" in r}
    shown: set[Path] = set()
    undrawn: list[str] = []
    for pid, rec in records.items():
        wrong = _is_wrong(rec.get("correct"), rec.get("valid"))
        paths = [p for p in problem_plot_paths(run_dir / "plots", pid) if p.is_file()]
        if not paths:
            if wrong:
                undrawn.append(pid)
            continue
        shown.update(paths)
        pictures = [assets.picture(p, p.stem.split("_", 1)[0], section.notes) for p in paths]
        section.items.append(GalleryItem(
            kind="problem", id=pid, summary=f"{rec.get('correct')}/{rec.get('valid')} correct", wrong=wrong,
            details=_problem_details(rec), pictures=[p for p in pictures if p is not None]))
    listed = undrawn[:max(0, MAX_UNDRAWN - len(section.undrawn))]  # shards share the run's list
    section.undrawn.extend(listed)
    section.undrawn_more += len(undrawn) - len(listed)
    if undrawn and section.draw_hint is None:
        command, _ = resume_command(run_dir.resolve(), "run")  # absolute: the page may be read elsewhere
        if command:
            section.draw_hint = f"{command} {shlex.quote(f'plot_problem={undrawn[0]}')}"
    _other_pictures(section, run_dir / "plots", shown, assets)


def _episode_pictures(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in _MIME]
    rank = {name: k for k, name in enumerate(_EPISODE_ORDER)}
    return sorted(files, key=lambda p: (rank.get(p.stem, len(rank)), p.name))


def _episodes(section: RunSection, run_dir: Path, assets: Assets) -> None:
    """``rearrange``: a card per episode of ``episodes.jsonl`` with its ``episode_NNN/`` pictures."""
    records = {r["episode"]: r for r in _jsonl(run_dir / "episodes.jsonl", section.notes)
               if _count(r.get("episode")) is not None}
    for index in sorted(records):
        rec = records[index]
        matching = rec.get("matching") if isinstance(rec.get("matching"), dict) else {}
        objects = [o for o in rec.get("objects") or [] if isinstance(o, dict)]
        details = [(str(o.get("label")), f"{o.get('error_cm')} cm" + (f" — {o['failure']}" if o.get("failure") else ""),
                    _state(o.get("success"))) for o in objects]
        summary = (f"{rec.get('objects_in_place')}/{rec.get('n_objects')} objects in place, matching "
                   f"{matching.get('correct')}/{matching.get('valid')}"
                   + (f", matching failed: {matching['error']}" if matching.get("error") else ""))
        pictures = [assets.picture(p, p.stem, section.notes) for p in _episode_pictures(run_dir / f"episode_{index:03d}")]
        section.items.append(GalleryItem(
            kind="episode", id=f"episode {index}", summary=summary, details=details,
            wrong=_is_wrong(matching.get("correct"), matching.get("valid"), matching.get("error")),
            failed=not bool(rec.get("success")), pictures=[p for p in pictures if p is not None]))
    _other_pictures(section, run_dir / "plots", set(), assets)


def _other_pictures(section: RunSection, folder: Path, shown: set[Path], assets: Assets) -> None:
    if not folder.is_dir():
        return
    for path in sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in _MIME and p not in shown):
        picture = assets.picture(path, path.name, section.notes)
        if picture is not None:
            section.pictures.append(picture)


def _counts(section: RunSection, run: MergedRun) -> str:
    results = run.results
    if section.command == "rearrange":
        n = len([i for i in section.items if i.kind == "episode"])
        return (f"{n} episode(s): {sum(i.wrong for i in section.items)} with a wrong match, "
                f"{sum(bool(i.failed) for i in section.items)} failed")
    if section.command == "classify":
        return f"{results.get('n_crops', '?')} crop(s)"
    problems = run.n_problems if run.n_problems is not None else results.get("n_problems")
    m = run.metrics
    wrong = len(section.undrawn) + section.undrawn_more + sum(i.wrong for i in section.items)
    parts = [f"{problems} problem(s)" if problems is not None else "problems: ?"]
    if section.command == "run":
        parts.append(f"{wrong} with a wrong match")
        parts.append(f"{m.get('correct')}/{m.get('valid')} matches correct")
        parts.append(f"{len(section.items)} drawn")
    return ", ".join(parts)


def run_sections(table: ReportTable, runs: Iterable[MergedRun], assets: Assets) -> list[RunSection]:
    """Each run's gallery, in the table's order (rows, then columns).

    Args:
        table: the report table (where each run sits).
        runs: the merged runs of the report.
        assets: what turns their pictures into ``src`` values (and the budget left).

    Returns:
        One :class:`RunSection` per run.
    """
    placed: dict[int, tuple[MergedRun, list[str], str]] = {}
    for row in table.rows:
        for col in table.columns:
            run = table.cell(row, col).run
            if run is not None:
                placed.setdefault(id(run), (run, [], row))[1].append(table.labels[col])
    for run in runs:  # a run the table does not show still gets its gallery
        placed.setdefault(id(run), (run, ["(not in the table)"], str(run.results.get("matcher", "?"))))
    sections = []
    for k, (run, labels, row) in enumerate(placed.values()):
        command = str(run.results.get("command", "run"))
        section = RunSection(anchor=f"run-{k}", title=f"{row} · {', '.join(dict.fromkeys(labels))}", command=command,
                             dirs=[str(p) for p in run.paths], weights=run.results.get("weights"),
                             random_weights=run.random_weights, counts="", run=run,
                             links=[_relative(Path(p) / "results.json", assets.out_dir) for p in run.paths])
        for run_dir in run.paths:
            (_episodes if command == "rearrange" else _problems)(section, Path(run_dir), assets)
        section.counts = _counts(section, run)
        sections.append(section)
    return sections


def _table_context(table: ReportTable, anchors: dict[int, str]) -> dict[str, Any]:
    """The table as the template shows it, cell by cell from :func:`~objm.reports.table.to_json`'s records."""
    record = to_json(table)
    by_key = {(c["row"], c["column"]): c for c in record["cells"]}
    rows = []
    for row in table.rows:
        cells = []
        for col in table.columns:
            cell, rec = table.cell(row, col), by_key[(row, table.labels[col])]
            text = cell_text(table, cell)  # "57.3* (57.7)": ours with its marks, then the paper's figure
            ours, paper = text.rsplit(" (", 1) if cell.paper is not None else (text, None)
            tip = [f"{rec.get('correct')}/{rec.get('valid')} correct"] if rec.get("valid") is not None else []
            tip += [f"paper: {rec['paper_source']}"] if rec.get("paper_source") else []
            tip += [", ".join(rec["flags"])] if rec.get("flags") else []
            cells.append({"ours": ours, "paper": f"({paper}" if paper is not None else "", "value": json.dumps(rec["value"]),
                          "paper_value": json.dumps(rec["paper_percent"]), "flags": ";".join(rec["flags"]),
                          "missing": rec["missing"], "tip": "; ".join(tip),
                          "anchor": anchors.get(id(cell.run)) if cell.run is not None else None})
        rows.append({"name": row, "cells": cells})
    return {"columns": record["columns"], "rows": rows, "notes": record["notes"], "skipped": record["skipped"]}


def render_html(table: ReportTable, sections: list[RunSection], pictures: list[Picture], *,
                title: str = "objm report", copied: int = 0) -> str:
    """The page as a string (Jinja2, autoescaped; the template ships as ``templates/report.html.j2``).

    Args:
        table: the report table.
        sections: the runs' galleries (:func:`run_sections`).
        pictures: the report's own pictures (the deterioration plot …).
        title: the page's title.
        copied: how many pictures were copied beside the page instead of embedded (a note says so).
    """
    from importlib import metadata
    from importlib.resources import files

    import jinja2

    try:  # the distribution's metadata, as objm.__version__ reads it (importing objm itself is above this layer)
        version = metadata.version("objm")
    except metadata.PackageNotFoundError:
        version = "unknown"
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True)
    source = files("objm.reports").joinpath("templates", "report.html.j2").read_text(encoding="utf-8")
    return env.from_string(source).render(
        title=title, version=version, legend=_legend(table), row_header=_row_header(table),
        table=_table_context(table, {id(s.run): s.anchor for s in sections}), pictures=pictures, sections=sections,
        copied=copied, assets_dir=ASSETS_DIR,
        wrong_total=sum(sum(i.wrong for i in s.items) + len(s.undrawn) + s.undrawn_more for s in sections),
        failed_total=sum(bool(i.failed) for s in sections for i in s.items),
        has_episodes=any(i.kind == "episode" for s in sections for i in s.items))


def write_html(table: ReportTable, runs: list[MergedRun], out_dir: Path, *, pictures: Iterable[Path] = (),
               embed_limit: int = EMBED_LIMIT) -> list[Path]:
    """Write ``out_dir/report.html`` (and ``report_files/`` only if pictures exceed ``embed_limit``).

    Args:
        table: the report table (:func:`objm.reports.table.build_table`).
        runs: its merged runs (their directories' pictures and logs fill the galleries).
        out_dir: the report folder.
        pictures: the report's own picture files (what :func:`~objm.reports.table.write_report` wrote).
        embed_limit: bytes of pictures embedded in the page in all.

    Returns:
        ``[report.html, *copied pictures]``.
    """
    from objm.io.atomic import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    assets = Assets(out_dir, embed_limit)
    # The report's own pictures first (embedded before the galleries spend the budget); they were just
    # written, so a read error is an error of the report.
    own = [Picture(Path(p).stem.replace("_", " "), assets.src(Path(p))) for p in pictures
           if Path(p).suffix.lower() in _MIME]
    sections = run_sections(table, runs, assets)
    page = render_html(table, sections, own, copied=len(assets.copied))
    target = out_dir / HTML_NAME
    atomic_write_text(target, page)
    return [target, *assets.copied]


def _relative(target: Path, start: Path) -> str | None:
    """``target`` relative to ``start`` as a POSIX path, or None where there is none (another drive)."""
    try:
        return Path(os.path.relpath(target, start)).as_posix()
    except ValueError:
        return None
