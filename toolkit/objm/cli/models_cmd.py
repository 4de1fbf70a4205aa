"""``objm models``: the pretrained weights behind model-backed matchers and extractors.

- ``objm models list``: every model-backed plugin, its weights identity, whether the
  weights are in the local cache, their size and path.
- ``objm models pull NAME…``: download (with a progress bar) and verify weights, by plugin
  name (``clip_semfeat``: its shipped config's weights) or by identity
  (``open_clip:ViT-L-14/openai``).

A plugin is model-backed when its class has a ``weights_identity_for(**config)``
classmethod (third-party plugins may add one too). Imports stay inside the commands, so
``objm --help`` loads no model library.
"""

from __future__ import annotations

from typing import Any, List

import typer

app = typer.Typer(help="Pretrained weights of model-backed matchers and extractors: list and pull.",
                  no_args_is_help=True)

_KINDS = ("matcher", "extractor")


def _shipped_config(kind: str, name: str) -> dict[str, Any]:
    """A plugin's shipped YAML (unresolved), else its constructor defaults."""
    from omegaconf import OmegaConf

    from objm.paths import config_dir
    from objm.registry import default_registry
    from objm.io.strict_yaml import load_yaml

    path = config_dir() / kind / f"{name}.yaml"
    if path.is_file():
        from objm.config.compose import option_config

        load_yaml(path)  # a duplicate key: one line naming file, key and lines (OmegaConf's error is a traceback)
        # Composed, not read raw: the shared model options come through its defaults list.
        data = OmegaConf.to_container(option_config(kind, name), resolve=False)
        assert isinstance(data, dict)
        return {str(k): v for k, v in data.items() if not str(k).startswith("_")}
    return default_registry().defaults(kind, name)


def model_plugins() -> list[tuple[str, str, str | None, str | None]]:
    """Every model-backed plugin as (kind, name, weights identity, error).

    Returns:
        Sorted rows; ``error`` says why a plugin's identity could not be worked out.
    """
    from objm.errors import ObjmError
    from objm.protocols import ModelBackedClass
    from objm.registry import default_registry

    reg = default_registry()
    rows = []
    for kind in _KINDS:
        for name in reg.names(kind):
            try:
                cls = reg.load(kind, name)
            except ObjmError as exc:
                rows.append((kind, name, None, str(exc)))
                continue
            if not isinstance(cls, ModelBackedClass):
                continue  # weight-free (colour_hist, random, …)
            try:
                identity = cls.weights_identity_for(**_shipped_config(kind, name))
            except ObjmError as exc:
                rows.append((kind, name, None, str(exc)))
                continue
            if identity:  # None: configured with a weight-free backbone (visual + colour_hist)
                rows.append((kind, name, identity, None))
    return rows


def _size(nbytes: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if nbytes < 1000 or unit == "GB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.1f} {unit}"
        nbytes /= 1000  # type: ignore[assignment]
    return ""


@app.command("list")
def list_() -> None:
    """A table of every model-backed matcher/extractor: weights, cached or not, size, path."""
    from rich.table import Table

    from objm.console import out
    from objm.errors import ObjmError
    from objm.weights.resolve import describe_paths, locate
    from objm.weights.sources import spec_from_identity

    table = Table(title="objm models", header_style="bold")
    for col in ("name", "kind", "weights", "cached", "size", "path"):
        table.add_column(col, overflow="fold")
    specs: dict[str, Any] = {}
    for kind, name, identity, error in model_plugins():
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


@app.command("pull")
def pull(
    names: List[str] = typer.Argument(..., help="Plugin names (clip_semfeat, alexnet_s, …) or weights identities "
                                               "(open_clip:ViT-B-32/openai, torchvision:resnet50/IMAGENET1K_V1, …)."),
) -> None:
    """Download weights into objm's cache (with a progress bar) and verify their integrity."""
    from objm.console import err, out
    from objm.errors import ConfigError
    from objm.weights.resolve import pull as pull_weights
    from objm.weights.resolve import weights_dir
    from objm.weights.sources import spec_from_identity

    by_name = {(name): identity for _, name, identity, _ in model_plugins() if identity}
    identities: list[str] = []
    for name in names:
        if ":" in name:
            identities.append(name)
        elif name in by_name:
            identities.append(by_name[name])
        else:
            raise ConfigError(f"{name!r} is neither a model-backed matcher/extractor nor a weights identity",
                              hint=f"names: {', '.join(sorted(by_name))}; or e.g. open_clip:ViT-B-32/openai")
    for identity in dict.fromkeys(identities):
        spec = spec_from_identity(identity)
        err.print(f"pulling {identity} …", highlight=False)
        resolved = pull_weights(spec, progress=True)
        verb = "already cached, verified" if resolved.source == "cache" else "downloaded, verified"
        paths = ", ".join(str(p) for p in resolved.paths.values())
        out.print(f"{identity}: {verb} ({_size(resolved.size)}) {paths}", highlight=False, soft_wrap=True)
    out.print(f"weights cache: {weights_dir()}", highlight=False, soft_wrap=True)
