"""Run every benchmark, write one dated performance report, and compare it with the last one.

    python benchmarks/run_all.py --quick             # a few minutes on 2 cores: fewer crops, problems, repeats
    python benchmarks/run_all.py --full              # the real scale (LVIS train's size, 20,000 problems …)
    python benchmarks/run_all.py --quick --only matching_speed,lvis_scale
    python benchmarks/run_all.py --list              # the benchmarks it would run

A benchmark is any ``benchmarks/*.py`` (not ``_*.py``, not this file) that defines, at
top level, ``run(quick: bool) -> list[Record]`` (see ``_common.py``): a new script is
picked up by being dropped here. Each runs in a fresh process (its own imports, memory
and torch threads; a crash or ``--timeout`` costs only its own rows). One that cannot run
— it raises ``_common.Skip``, or an optional dependency is missing — is reported as
skipped with its reason; one that fails is reported as failed with its error line, and
the others still run.

Output, in ``--out`` (default ``benchmarks/results/``):

- ``<YYYY-MM-DD>.json``: the mode, the machine (CPU model, cores, torch version and
  threads, GPU, load), the git commit, every record and every benchmark's status and time.
  A second run on the same day never overwrites the first: it is ``<date>-2.json``, then
  ``-3`` … (earlier days' files are kept too);
- ``<same name>.md``: the Markdown table (figure, goal, ratio, met?, Δ, notes), also printed.

The Δ column compares each figure with the most recent earlier report *of the same mode*
(``--quick`` with ``--quick``, ``--full`` with ``--full``); ``--compare FILE`` names
another. Exit status: 0, or 1 when a benchmark failed (unmet goals are reported, not errors),
2 for bad arguments.
"""

from __future__ import annotations

import argparse
import ast
import datetime as _dt
import importlib.util
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import Record, Skip, describe_machine, format_number, machine_info, skipped  # noqa: E402

RESULTS = HERE / "results"
NOT_BENCHMARKS = {"run_all"}
_RESULT_NAME = re.compile(r"^(\d{4}-\d{2}-\d{2})(?:-(\d+))?\.json$")


class UsageError(Exception):
    """A bad command line: printed as one line, exit status 2."""


# ------------------------------------------------------------------------------------------- discovery

def defines_run(path: Path) -> bool:
    """True when ``path`` defines a top-level ``run`` function taking ``quick`` (read, not imported)."""
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except (OSError, SyntaxError, UnicodeDecodeError):
        return False
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name == "run":
            names = [a.arg for a in (*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs)]
            return "quick" in names
    return False


def discover(folder: Path) -> dict[str, Path]:
    """Benchmark name (file stem) → script, sorted by name."""
    return {p.stem: p for p in sorted(folder.glob("*.py"))
            if not p.name.startswith("_") and p.stem not in NOT_BENCHMARKS and defines_run(p)}


def select(found: dict[str, Path], only: Sequence[str] | None) -> dict[str, Path]:
    """The benchmarks ``--only`` names (all when None); an unknown name is a :class:`UsageError`."""
    if not only:
        return found
    names = [n.strip().removesuffix(".py") for item in only for n in item.split(",") if n.strip()]
    unknown = [n for n in names if n not in found]
    if unknown:
        raise UsageError(f"no benchmark named {unknown[0]!r}; known: {', '.join(found) or 'none'} "
                         f"(python benchmarks/run_all.py --list)")
    return {n: found[n] for n in dict.fromkeys(names)}


# ------------------------------------------------------------------------------------------- running one

def _child(path: Path, quick: bool, out: Path) -> int:
    """In the benchmark's own process: import it, call ``run(quick)``, write its records as JSON to ``out``."""
    name = path.stem
    sys.path.insert(0, str(path.parent))
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        records = list(module.run(quick=quick))
        for r in records:
            if not isinstance(r, Record):
                raise TypeError(f"run() returned a {type(r).__name__}, not a _common.Record")
    except Skip as exc:
        records = [skipped(name, str(exc) or "skipped")]
    except ModuleNotFoundError as exc:
        records = [skipped(name, f"missing optional dependency {exc.name or exc}: pip install it to run this")]
    except Exception as exc:  # reported in the table; the other benchmarks still run
        import traceback

        traceback.print_exc()
        message = " ".join(str(exc).split())[:300]
        records = [skipped(name, f"{type(exc).__name__}: {message}" if message else type(exc).__name__, "failed")]
    for r in records:
        r.benchmark = name
    out.write_text(json.dumps([r.to_json() for r in records]))
    return 0


def run_one(name: str, path: Path, quick: bool, timeout: float | None) -> tuple[list[Record], float]:
    """Run one benchmark in a fresh process; its records (a failed one if it crashed) and its seconds."""
    with tempfile.TemporaryDirectory(prefix="objm-bench-run-") as tmp:
        out = Path(tmp) / "records.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(path), "--records", str(out),
               "--quick" if quick else "--full"]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        t = time.perf_counter()
        try:
            code = subprocess.run(cmd, cwd=str(HERE.parent), env=env, timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            return [skipped(name, f"timed out after {timeout:g} s (--timeout)", "failed")], time.perf_counter() - t
        seconds = time.perf_counter() - t
        if not out.is_file():
            return [skipped(name, f"its process exited with status {code} before reporting", "failed")], seconds
        return [Record.from_json(r) for r in json.loads(out.read_text())], seconds


# ------------------------------------------------------------------------------------------- results files

def result_files(folder: Path) -> list[Path]:
    """The reports in ``folder``, oldest first (by date, then same-day number)."""
    found = []
    for p in folder.glob("*.json"):
        m = _RESULT_NAME.match(p.name)
        if m:
            found.append(((m.group(1), int(m.group(2) or 1)), p))
    return [p for _, p in sorted(found)]


def next_result_path(folder: Path, day: str) -> Path:
    """``<day>.json``, or ``<day>-N.json`` with the first N >= 2 not taken: a same-day rerun never overwrites."""
    path, n = folder / f"{day}.json", 2
    while path.exists() or path.with_suffix(".md").exists():
        path, n = folder / f"{day}-{n}.json", n + 1
    return path


def previous_report(folder: Path, mode: str, before: Path | None = None) -> Path | None:
    """The most recent report of ``mode`` in ``folder`` (other than ``before``), or None."""
    for p in reversed(result_files(folder)):
        if before is not None and p.resolve() == before.resolve():
            continue
        try:
            if json.loads(p.read_text()).get("mode") == mode:
                return p
        except (OSError, ValueError):
            continue  # an unreadable report is not compared with
    return None


def _git() -> dict[str, Any]:
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=str(HERE.parent), capture_output=True, text=True,
                              timeout=20).stdout.strip()

    try:
        return {"commit": git("rev-parse", "--short", "HEAD") or None,
                "dirty": bool(git("status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


# ------------------------------------------------------------------------------------------- the table

def _delta(record: Record, previous: dict[tuple[str, str], Record]) -> str:
    old = previous.get((record.benchmark, record.name))
    if record.status != "ok" or old is None or old.status != "ok" or old.figure in (None, 0) or record.figure is None:
        return "—" if old is None or record.status != "ok" else "n/a"
    change = (record.figure - old.figure) / abs(old.figure)
    text = f"{100 * change:+.1f} %"
    if record.higher_is_better is not None and abs(change) >= 0.005:
        text += " (better)" if (change > 0) == record.higher_is_better else " (worse)"
    return text


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown(report: dict[str, Any], records: Sequence[Record], previous: dict[tuple[str, str], Record]) -> str:
    """The report's Markdown: a header (date, mode, machine, comparison) and one table row per record."""
    m = report["machine"]
    git = report.get("git") or {}
    lines = [f"## objm benchmarks, {report['date']} ({report['mode']})", "",
             f"- machine: {describe_machine(m)}",
             f"- git: {git.get('commit') or 'unknown'}{' (uncommitted changes)' if git.get('dirty') else ''}; "
             f"{report['seconds']:.0f} s in all",
             f"- Δ: against {report['compared_with'] or 'nothing (no earlier report of this mode)'}", "",
             "| benchmark | figure | goal | ratio | met? | Δ | notes |",
             "|---|---|---|---|---|---|---|"]
    for r in records:
        if r.status != "ok":
            lines.append(f"| {_cell(r.benchmark)} | {r.status.upper()} | — | — | — | — | {_cell(r.reason)} |")
            continue
        figure = f"{format_number(r.figure)} {r.unit}".strip()
        ratio = "—" if r.ratio is None else format_number(r.ratio) + (f" ({r.ratio_of})" if r.ratio_of else "")
        met = {True: "yes", False: "**no**", None: "—"}[r.met()]
        lines.append(f"| {_cell(r.benchmark)}: {_cell(r.name)} | {_cell(figure)} | "
                     f"{_cell(r.goal.text) if r.goal else '—'} | {_cell(ratio)} | {met} | {_delta(r, previous)} | "
                     f"{_cell(r.notes)} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------- main

def parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog="See the module docstring for the "
                                "report's files and the benchmark protocol.")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="small sizes: a few minutes on 2 cores")
    mode.add_argument("--full", action="store_true", help="the real scale")
    p.add_argument("--only", action="append", metavar="NAME[,NAME]", help="run only these benchmarks")
    p.add_argument("--list", action="store_true", help="list the benchmarks found and exit")
    p.add_argument("--out", type=Path, default=RESULTS, help="folder of the reports (default benchmarks/results)")
    p.add_argument("--benchmarks", type=Path, default=HERE, help="folder to find benchmark scripts in")
    p.add_argument("--compare", type=Path, default=None, help="report to compute Δ against (default: the last one)")
    p.add_argument("--timeout", type=float, default=None, help="seconds one benchmark may take (default: no limit)")
    p.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--records", type=Path, help=argparse.SUPPRESS)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks; returns the exit status."""
    args = parser().parse_args(argv)
    if args.child:
        return _child(args.child, not args.full, args.records)
    try:
        if not args.benchmarks.is_dir():
            raise UsageError(f"--benchmarks {args.benchmarks} is not a folder")
        found = discover(args.benchmarks.resolve())
        if args.list:
            for name, path in found.items():
                print(f"{name:24s} {path}")
            return 0
        if not (args.quick or args.full):
            raise UsageError("say --quick (a few minutes) or --full (the real scale)")
        chosen = select(found, args.only)
        if not chosen:
            raise UsageError(f"no benchmark scripts in {args.benchmarks} (a script defines run(quick: bool))")
        if args.compare is not None and not args.compare.is_file():
            raise UsageError(f"--compare {args.compare}: no such report")
        if args.out.exists() and not args.out.is_dir():
            raise UsageError(f"--out {args.out} is a file; name a folder")
        if args.timeout is not None and args.timeout <= 0:
            raise UsageError(f"--timeout {args.timeout:g} must be a positive number of seconds")
    except UsageError as exc:
        print(f"run_all: error: {exc}", file=sys.stderr)
        return 2
    mode = "quick" if args.quick else "full"
    from objm.io.atomic import atomic_write_json, atomic_write_text

    started = _dt.datetime.now()
    info = machine_info()
    records: list[Record] = []
    benchmarks: dict[str, Any] = {}
    t_all = time.perf_counter()
    for name, path in chosen.items():
        print(f"\n=== {name} ({mode}) ===", flush=True)
        got, seconds = run_one(name, path, args.quick, args.timeout)
        status = "failed" if any(r.status == "failed" for r in got) else \
            "skipped" if all(r.status == "skipped" for r in got) else "ok"
        benchmarks[name] = {"status": status, "seconds": round(seconds, 1),
                            "reason": next((r.reason for r in got if r.status != "ok"), "")}
        records.extend(got)
    args.out.mkdir(parents=True, exist_ok=True)
    path = next_result_path(args.out, started.date().isoformat())
    compared = args.compare or previous_report(args.out, mode, before=path)
    previous: dict[tuple[str, str], Record] = {}
    if compared is not None:
        try:
            previous = {(r.benchmark, r.name): r for r in
                        (Record.from_json(x) for x in json.loads(compared.read_text()).get("records", []))}
        except (OSError, ValueError, TypeError) as exc:
            print(f"run_all: warning: cannot read {compared} to compare with ({exc}); Δ left empty", file=sys.stderr)
            compared, previous = None, {}
    report = {"date": started.date().isoformat(), "started": started.isoformat(timespec="seconds"), "mode": mode,
              "seconds": round(time.perf_counter() - t_all, 1), "machine": info, "git": _git(),
              "compared_with": compared.name if compared is not None else None,
              "benchmarks": benchmarks, "records": [r.to_json() for r in records]}
    table = markdown(report, records, previous)
    atomic_write_json(path, report)
    atomic_write_text(path.with_suffix(".md"), table)
    print("\n" + table)
    print(f"wrote {path} and {path.with_suffix('.md').name}")
    return 1 if any(b["status"] == "failed" for b in benchmarks.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
