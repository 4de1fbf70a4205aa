"""The command that resumes (or recomputes) a run directory, from its own records.

``objm runs`` prints it beside every unfinished run, ``objm report`` beside every run it had to
leave out, and the HTML report beside wrong problems that were not drawn: the real command line
(``objm <command> <overrides…> hydra.run.dir=<dir>``, each argument shell-quoted), never advice.
"""

from __future__ import annotations

import shlex
from pathlib import Path

__all__ = ["HEADLINE", "OVERRIDES", "resume_command", "hydra_command"]

OVERRIDES = "overrides.yaml"
#: Each command's headline metric (also: the commands whose run directories objm knows).
HEADLINE = {"run": "accuracy", "classify": "top1", "rearrange": "object_success", "calibrate": "f1"}


def resume_command(path: Path, command: str | None) -> tuple[str | None, str | None]:
    """(command line, problem): ``objm <command> <overrides…> hydra.run.dir=<dir>``, each argument shell-quoted.

    Returns ``(None, why)`` when ``overrides.yaml`` is missing or unreadable, or the command is unknown.
    """
    from objm.errors import ObjmError
    from objm.io.strict_yaml import load_yaml

    if command is None:
        return None, "the command that made it is unknown"
    file = path / OVERRIDES
    if not file.is_file():
        return None, f"no {OVERRIDES}: rerun its command with hydra.run.dir={path}"
    try:
        overrides = load_yaml(file)
    except ObjmError as exc:
        return None, f"{OVERRIDES} is unreadable ({exc.message})"
    if overrides is None:
        overrides = []
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        return None, f"{OVERRIDES} is not a list of overrides"
    args = ["objm", command, *(o for o in overrides if not o.startswith("hydra.run.dir=")), f"hydra.run.dir={path}"]
    return " ".join(shlex.quote(a) for a in args), None


def hydra_command(path: Path) -> str | None:
    """The command from Hydra's own record (``.hydra/hydra.yaml``: ``hydra.job.config_name``), if readable."""
    from objm.errors import ObjmError
    from objm.io.strict_yaml import load_yaml

    file = path / ".hydra" / "hydra.yaml"
    try:
        job = load_yaml(file)["hydra"]["job"] if file.is_file() else None
    except (ObjmError, KeyError, TypeError):
        return None
    name = job.get("config_name") if isinstance(job, dict) else None
    return name if name in HEADLINE else None
