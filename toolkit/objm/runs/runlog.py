"""What a run directory's ``run.log`` holds, and what of it also reaches the console.

Every Hydra-backed command (``run``, ``classify``, ``rearrange``) logs into
``<run dir>/run.log`` (``conf/hydra/job_logging/objm.yaml``):

- the command line as typed, the job's own command (the one that resumes it), the run
  directory and the chosen config options (:func:`log_job`);
- every record at INFO and above from objm's loggers (``objm.*``: resuming, skipped problems,
  warnings, errors), and WARNING and above from any other library (:class:`FileFilter`);
- each stage of the work with its counts and timings (:mod:`objm.runs.progress`), and how the
  job ended (:func:`log_job_end`).

Records marked :data:`FILE_ONLY` (the command line, the stage summary) go to ``run.log``
only: on the console the command is what the user just typed and the progress display
already shows the stages (:class:`ConsoleFilter`).
"""

from __future__ import annotations

import logging
import os
import shlex
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

__all__ = ["RUN_LOG", "resume_hint", "console_logging", "file_logging", "FILE_FORMAT", "FILE_ONLY", "ConsoleFilter", "FileFilter", "PlainConsoleHandler", "console_handler",
           "release_job_logging", "command_line", "log_job", "log_job_end"]

#: The log file of every run directory.
RUN_LOG = "run.log"
#: ``extra=`` of a record meant for ``run.log`` only.
FILE_ONLY: dict[str, Any] = {"objm_file_only": True}

log = logging.getLogger("objm.job")


class ConsoleFilter(logging.Filter):
    """Keeps :data:`FILE_ONLY` records off the console."""

    def filter(self, record: logging.LogRecord) -> bool:  # noqa: A003 - logging's name
        return not getattr(record, "objm_file_only", False)


class FileFilter(logging.Filter):
    """``run.log``'s records: objm's at INFO and above, other libraries' at WARNING and above."""

    def filter(self, record: logging.LogRecord) -> bool:  # noqa: A003 - logging's name
        return record.name == "objm" or record.name.startswith("objm.") or record.levelno >= logging.WARNING


class PlainConsoleHandler(logging.StreamHandler):
    """Log records as plain lines on stderr (``warning: …`` for WARNING and above): no wrapping, no colour."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr  # whatever stderr is now (not setStream: it flushes the old one, maybe closed)
        super().emit(record)

    def format(self, record: logging.LogRecord) -> str:  # noqa: A003 - logging's name
        text = super().format(record)
        return text if record.levelno < logging.WARNING else f"{record.levelname.lower()}: {text}"


def console_handler(**options: Any) -> logging.Handler:
    """The console's log handler: rich on objm's stderr console where that is a terminal, plain lines elsewhere.

    Args:
        options: :class:`rich.logging.RichHandler` options (used on a terminal only).
    """
    from objm.console import err

    if err.is_terminal:
        from rich.logging import RichHandler

        handler: logging.Handler = RichHandler(console=err, **options)
    else:
        handler = PlainConsoleHandler()
    handler._objm_job = True  # type: ignore[attr-defined]  # release_job_logging's mark
    return handler


@contextmanager
def console_logging() -> Iterator[None]:
    """Log on the console as a Hydra job does, for commands that run no Hydra job (``prompts tune``,
    ``match``, ``serve``): records at INFO and above, plain ``warning: …`` lines off a terminal, rich
    on one; PIL's and matplotlib's at WARNING. Nothing is added where a console handler is already
    attached (a job's, or the caller's own logging setup), and everything is put back on exit.
    """
    root = logging.getLogger()
    if root.handlers:
        yield
        return
    handler = console_handler(show_path=False, rich_tracebacks=False)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.addFilter(ConsoleFilter())
    quiet = {name: logging.getLogger(name).level for name in ("PIL", "matplotlib")}
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    for name in quiet:
        logging.getLogger(name).setLevel(logging.WARNING)
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
        for name, was in quiet.items():
            logging.getLogger(name).setLevel(was)


#: The line format of ``run.log`` (``conf/hydra/job_logging/objm.yaml``'s ``plain`` formatter).
FILE_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"


class _LinesHandler(logging.Handler):
    """Keeps each record as the formatted line ``run.log`` would hold."""

    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.lines.append(self.format(record))
        except Exception:  # noqa: BLE001 - logging's rule: a record that cannot be formatted is skipped
            self.handleError(record)


@contextmanager
def file_logging(path: str | os.PathLike[str], keep: Callable[[], bool] = lambda: True) -> Iterator[None]:
    """Append what ``run.log`` would hold (:class:`FileFilter`'s records, :data:`FILE_FORMAT`) to
    ``path`` when the block ends, if ``keep()`` says so: the log of a command that has no run
    directory (``objm prompts tune`` writes ``<out stem>.log`` beside its prompt file, and only
    where that file exists: a tuning that fails before writing anything leaves nothing behind).
    A log that cannot be written is reported once as a warning; the command's outcome stands."""
    root = logging.getLogger()
    handler = _LinesHandler()
    handler.setFormatter(logging.Formatter(FILE_FORMAT))
    handler.addFilter(FileFilter())
    level = root.level
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.INFO:
        root.setLevel(logging.INFO)
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
        if handler.lines and keep():
            target = os.fspath(path)
            try:
                os.makedirs(os.path.dirname(target) or ".", exist_ok=True)
                with open(target, "a", encoding="utf-8") as fh:
                    fh.write("\n".join(handler.lines) + "\n")
            except OSError as exc:
                logging.getLogger("objm.job").warning("could not write the log %s: %s", target, exc.strerror or exc)


def release_job_logging() -> None:
    """Detach and close what a job's logging config put on the root logger: the console handler and ``run.log``'s.

    Called when a command's jobs are done, so that whatever the same process logs afterwards (a
    second command in-process, a test) neither lands in the last job's ``run.log`` nor on a console
    handler meant for that job; ``run.log`` is flushed and closed.
    """
    root = logging.getLogger()
    for handler in list(root.handlers):
        ours = getattr(handler, "_objm_job", False) or (
            isinstance(handler, logging.FileHandler) and os.path.basename(handler.baseFilename) == RUN_LOG)
        if ours:
            root.removeHandler(handler)
            handler.close()


def command_line(command: str, args: Sequence[str]) -> str:
    """``objm <command> <args…>`` as a shell would take it (each argument quoted where needed)."""
    return shlex.join(["objm", *command.split(), *args])


_RESUME: list[str | None] = [None]  # the running job's own command line (log_job sets it)


def resume_hint(run_dir: Any) -> str:
    """What resumes the running job: its own command line where :func:`log_job` recorded it
    (``objm run matcher=… hydra.run.dir=DIR``), else "rerun with hydra.run.dir=DIR"."""
    line = _RESUME[0]
    return f"run {line}" if line and str(run_dir) in line else f"rerun with hydra.run.dir={run_dir}"


def log_job(command: str, typed: Sequence[str], job_overrides: Sequence[str], run_dir: Any,
            choices: Mapping[str, Any] | None = None) -> None:
    """Write the head of ``run.log``: the command as typed, the job's own command, its directory, its choices.

    Args:
        command: the command's name (``run``, ``classify``, ``rearrange``).
        typed: the arguments as typed after the command (options and overrides; a sweep's lists).
        job_overrides: this job's overrides (one combination of a sweep).
        run_dir: the job's run directory.
        choices: the config groups' chosen options (``matcher: colour_hist``…).
    """
    own = [o for o in job_overrides if not o.startswith("hydra.run.dir=")]
    typed_line, job_line = command_line(command, typed), command_line(command, [*own, f"hydra.run.dir={run_dir}"])
    _RESUME[0] = job_line
    log.info("command: %s", typed_line, extra=FILE_ONLY)
    if job_line != typed_line:  # a sweep's job, or a directory Hydra chose: the command that resumes it
        log.info("job: %s", job_line, extra=FILE_ONLY)
    log.info("run directory: %s", run_dir, extra=FILE_ONLY)
    shown = {k: v for k, v in (choices or {}).items() if k not in ("local", "paths")}  # not chosen on the line
    if shown:
        log.info("choices: %s", " ".join(f"{k}={v}" for k, v in sorted(shown.items())), extra=FILE_ONLY)


def log_job_end(seconds: float, error: BaseException | None = None) -> None:
    """The last line of ``run.log``: finished (and in how long), or the error that stopped the job."""
    if error is None:
        log.info("finished in %.1f s", seconds, extra=FILE_ONLY)
    elif isinstance(error, KeyboardInterrupt):
        log.info("interrupted after %.1f s", seconds, extra=FILE_ONLY)
    else:
        text = " ".join(str(error).split()) or type(error).__name__
        log.error("failed after %.1f s: %s", seconds, text, extra=FILE_ONLY)
