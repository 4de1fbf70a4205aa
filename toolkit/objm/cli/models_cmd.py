"""``objm models``: the pretrained weights behind model-backed matchers and extractors.

- ``objm models list``: every model-backed plugin, its weights identity, whether the
  weights are in the local cache, their size and path. It imports no model library
  (torch, open_clip, torchvision, timm): names come from the entry points, each plugin's
  config from the shipped YAML, and the libraries' answers about their weights from the
  weights store's memo (:mod:`objm.weights.spec_memo`); only a question never asked before
  imports a library, once, behind a progress bar.
- ``objm models pull NAME…``: download (with a progress bar) and verify weights, by plugin
  name (``clip_semfeat``: its shipped config's weights) or by identity
  (``open_clip:ViT-L-14/openai``). Every name is tried; a table reports each (ok/failed,
  why, where stored), and the exit code is 2 if any failed.

A plugin is model-backed when its class has a ``weights_identity_for(**config)``
classmethod (third-party plugins may add one too). Imports stay inside the commands, so
``objm --help`` loads no model library.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, List

import typer

from objm.errors import ObjmError

app = typer.Typer(help="Pretrained weights of model-backed matchers and extractors: list and pull.",
                  no_args_is_help=True)

_KINDS = ("matcher", "extractor")


class PullFailedError(ObjmError):
    """``objm models pull``: some of the names could not be pulled (each is in the table)."""

    exit_code = 2


_HERE = "@_here_"


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _yaml_with_defaults(path: Any, seen: tuple[Any, ...] = ()) -> dict[str, Any] | None:
    """An option file with the ``…@_here_`` entries of its defaults list merged in, read as YAML.

    What Hydra would compose for the shipped model options (``- _self_`` then
    ``- /_model_options/matcher@_here_``), in a few milliseconds instead of Hydra's ~0.3 s
    per option. None when the defaults list holds any other kind of entry (the caller then
    asks Hydra).
    """
    from objm.io.strict_yaml import load_yaml
    from objm.paths import config_dir

    raw = load_yaml(path)  # a duplicate key: one line naming file, key and lines
    if not isinstance(raw, dict) or path in seen:
        return None
    own = {k: v for k, v in raw.items() if k != "defaults"}
    entries = raw.get("defaults") or []
    if not isinstance(entries, list):
        return None
    if "_self_" not in entries:
        entries = [*entries, "_self_"]  # Hydra's rule: the file's own keys come last
    merged: dict[str, Any] = {}
    for entry in entries:
        if entry == "_self_":
            merged = _merged(merged, own)
            continue
        if not (isinstance(entry, str) and entry.endswith(_HERE)):
            return None
        ref = entry[:-len(_HERE)]
        sub = config_dir() / f"{ref[1:]}.yaml" if ref.startswith("/") else path.parent / f"{ref}.yaml"
        if not sub.is_file():
            return None
        included = _yaml_with_defaults(sub, (*seen, path))
        if included is None:
            return None
        merged = _merged(merged, included)
    return merged


def _shipped_config(kind: str, name: str) -> dict[str, Any]:
    """A plugin's shipped YAML with its defaults list applied (unresolved), else its constructor defaults."""
    from omegaconf import OmegaConf

    from objm.paths import config_dir
    from objm.registry import default_registry

    path = config_dir() / kind / f"{name}.yaml"
    if path.is_file():
        data = _yaml_with_defaults(path)
        if data is None:  # a defaults list beyond `…@_here_` entries: Hydra composes it
            from objm.config.compose import option_config

            data = OmegaConf.to_container(option_config(kind, name), resolve=False)  # type: ignore[assignment]
        assert isinstance(data, dict)
        return {str(k): v for k, v in data.items() if not str(k).startswith("_")}
    return default_registry().defaults(kind, name)


def _plugin_row(reg: Any, kind: str, name: str) -> tuple[str, str, str | None, str | None] | None:
    """(kind, name, identity, error) of one plugin, or None for a weight-free one."""
    from objm.protocols import ModelBackedClass

    try:
        cls = reg.load(kind, name)  # the plugin's module: objm's code, no model library at import
    except ObjmError as exc:
        return kind, name, None, str(exc)
    if not isinstance(cls, ModelBackedClass):
        return None  # weight-free (colour_hist, random, …)
    try:
        identity = cls.weights_identity_for(**_shipped_config(kind, name))
    except ObjmError as exc:
        return kind, name, None, str(exc)
    # None: configured with a weight-free backbone (visual + colour_hist)
    return (kind, name, identity, None) if identity else None


def model_plugins(step: Callable[[str], None] | None = None) -> list[tuple[str, str, str | None, str | None]]:
    """Every model-backed plugin as (kind, name, weights identity, error).

    Args:
        step: called with each plugin's name once it is looked at (progress).

    Returns:
        Rows in kind then name order; ``error`` says why a plugin's identity could not be worked out.
    """
    from objm.registry import default_registry

    reg = default_registry()
    rows = []
    for kind in _KINDS:
        for name in reg.names(kind):
            row = _plugin_row(reg, kind, name)
            if row is not None:
                rows.append(row)
            if step is not None:
                step(name)
    return rows


def _plugin_count() -> int:
    from objm.registry import default_registry

    reg = default_registry()
    return sum(len(reg.names(kind)) for kind in _KINDS)


def _size(nbytes: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if nbytes < 1000 or unit == "GB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.1f} {unit}"
        nbytes /= 1000  # type: ignore[assignment]
    return ""


@app.command("list")
def list_() -> None:
    """A table of every model-backed matcher/extractor: weights, cached or not, size, path.

    Imports no model library when the libraries' answers are remembered (after the first
    listing, or any run that checked those weights); otherwise a progress bar shows the lookups.
    """
    from rich.table import Table

    from objm.console import out
    from objm.runs.progress import Stages
    from objm.weights.resolve import describe_paths, locate
    from objm.weights.sources import spec_from_identity

    table = Table(title="objm models", header_style="bold")
    for col in ("name", "kind", "weights", "cached", "size", "path"):
        table.add_column(col, overflow="fold")
    specs: dict[str, Any] = {}
    # Staged progress on stderr (bars on a terminal, plain lines elsewhere): a first listing asks the
    # model libraries about their weights, which takes seconds; later ones answer from the memo.
    with Stages(summarise=False) as stages:
        asked = stages.stage("models", total=_plugin_count(), unit="plugins")
        rows = model_plugins(step=lambda name: asked.advance(1))
        asked.finish()
        stored = stages.stage("weights store", total=len(rows), unit="weights")
        for kind, name, identity, error in rows:
            stored.advance(1)
            if identity is None:
                table.add_row(name, kind, "-", "[red]error[/]", "-", error or "")
                continue
            try:
                spec = specs.get(identity) or spec_from_identity(identity)
                specs[identity] = spec
                paths = locate(spec)
            except ObjmError as exc:  # a local-file identity, or a model this library version lacks
                table.add_row(name, kind, identity, "-", "-", str(exc))
                continue
            if paths:
                size = sum(p.stat().st_size for p in paths.values())
                table.add_row(name, kind, identity, "[green]yes[/]", _size(size), describe_paths(paths.values()))
            else:
                approx = f"~{spec.approx_size_mb:.0f} MB" if spec.approx_size_mb else "-"
                table.add_row(name, kind, identity, "[yellow]no[/]", approx, f"objm models pull {identity}")
    out.print(table)


# --- pull ------------------------------------------------------------------------------------


@dataclass
class _Outcome:
    """What pulling one identity came to."""

    ok: bool
    detail: str
    stored: str = "-"
    cause: str | None = None  # offline / unreachable / None


def _reason(exc: ObjmError) -> str:
    """Why, without the error's advice (a missing-weights error advises `objm models pull`)."""
    from objm.errors import ConfigError
    from objm.weights.resolve import WeightsMissingError

    if isinstance(exc, WeightsMissingError):
        return exc.reason
    if isinstance(exc, ConfigError):  # an unknown model or tag: its hint names the valid ones
        return str(exc)
    return exc.message


def _pull_one(identity: str, requester: str | None) -> _Outcome:
    from contextlib import nullcontext

    from objm.console import err
    from objm.weights.network import requested_by
    from objm.weights.resolve import WeightsMissingError
    from objm.weights.resolve import pull as pull_weights
    from objm.weights.sources import spec_from_identity

    try:
        spec = spec_from_identity(identity)
        err.print(f"pulling {identity} …", highlight=False, markup=False)
        with requested_by(requester) if requester else nullcontext():
            resolved = pull_weights(spec, progress=True)
    except WeightsMissingError as exc:
        return _Outcome(False, _reason(exc), cause=exc.cause)
    except ObjmError as exc:
        return _Outcome(False, _reason(exc))
    verb = "already cached, verified" if resolved.source == "cache" else "downloaded, verified"
    return _Outcome(True, f"{verb} ({_size(resolved.size)})", ", ".join(str(p) for p in resolved.paths.values()))


def _model_backed_names(reg: Any) -> list[str]:
    """The names of model-backed plugins (their classes are loaded; no weights are worked out)."""
    from objm.protocols import ModelBackedClass

    names = set()
    for kind in _KINDS:
        for name in reg.names(kind):
            try:
                if isinstance(reg.load(kind, name), ModelBackedClass):
                    names.add(name)
            except ObjmError:
                continue
    return sorted(names)


def _unknown(name: str, names: list[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    known = f"did you mean {' or '.join(close)}?" if close else f"names: {', '.join(names)}"
    return (f"{name!r} is neither a model-backed matcher/extractor nor a weights identity — {known} "
            "(or an identity such as open_clip:ViT-B-32/openai)")


def _shorten(text: str, limit: int = 240) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 1].rstrip() + "…"


def _failure_hint(outcomes: list[_Outcome]) -> str | None:
    """How to go on after failures — never "run this command again"."""
    from objm.weights.fetch import offline_variable
    from objm.weights.resolve import weights_dir

    causes = {o.cause for o in outcomes if not o.ok}
    if "offline" in causes:
        return (f"{offline_variable()} is set, so nothing was downloaded: unset it where there is internet, or "
                "give each run a local file with matcher.weights=/path/to/file")
    if "unreachable" in causes:
        return (f"this machine cannot reach the host: fetch the weights on a machine with internet and copy its "
                f"weights cache folder to {weights_dir()}, or give each run a local file with "
                "matcher.weights=/path/to/file")
    return None


@app.command("pull")
def pull(
    names: List[str] = typer.Argument(..., help="Plugin names (clip_semfeat, alexnet_s, …) or weights identities "
                                               "(open_clip:ViT-B-32/openai, torchvision:resnet50/IMAGENET1K_V1, …)."),
) -> None:
    """Download weights into objm's cache (with a progress bar) and verify their integrity.

    Every name is tried; a table reports each (ok or failed, why, where stored). Exit code 2
    if any failed.
    """
    from rich.table import Table

    from objm.console import out
    from objm.weights.resolve import weights_dir

    from objm.registry import default_registry

    reg = default_registry()
    done: dict[str, _Outcome] = {}
    report: list[tuple[str, str, _Outcome]] = []
    for name in dict.fromkeys(names):
        requester = None
        if ":" in name:
            identity = name
        else:
            # Only the named plugin's weights are worked out (not every plugin's).
            row = next((r for kind in _KINDS if name in reg.names(kind)
                        for r in [_plugin_row(reg, kind, name)] if r is not None), None)
            if row is None:
                report.append((name, "-", _Outcome(False, _unknown(name, _model_backed_names(reg)))))
                continue
            kind, _, found, error = row
            if found is None:
                report.append((name, "-", _Outcome(False, error or "its weights identity is unknown")))
                continue
            identity, requester = found, f"{kind} {name}"
        if identity not in done:
            done[identity] = _pull_one(identity, requester)
        report.append((name, identity, done[identity]))

    table = Table(title="pulled weights", header_style="bold")
    for col in ("name", "weights", "status", "reason", "stored"):
        table.add_column(col, overflow="fold")
    for name, identity, outcome in report:
        status = "[green]ok[/]" if outcome.ok else "[red]failed[/]"
        table.add_row(name, identity, status, outcome.detail, outcome.stored)
    out.print(table)
    out.print(f"weights cache: {weights_dir()}", highlight=False, soft_wrap=True)
    failed = [(name, o) for name, _, o in report if not o.ok]
    if failed:
        listing = "; ".join(f"{name}: {_shorten(o.detail)}" for name, o in failed)
        raise PullFailedError(f"{len(failed)} of {len(report)} could not be pulled ({listing})",
                              hint=_failure_hint([o for _, o in failed]))
