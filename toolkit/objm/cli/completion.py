"""Shell completion: objm's commands (Typer's own), and the Hydra overrides of the Hydra-backed commands.

``objm --install-completion`` installs Typer's completion script for the current shell
(``--show-completion`` prints it). Commands and options complete as Typer completes them; the
overrides of ``run``, ``classify``, ``rearrange`` and ``prompts tune`` complete from the config
the command composes (:func:`complete_override`), with the overrides already typed applied:

- ``matcher=<TAB>``: the group's options (shipped YAMLs and entry-point-only plugins, from
  metadata: no plugin is imported); ``matcher=random,<TAB>`` completes a sweep's next option;
- ``dataset.<TAB>``: the keys of the chosen dataset (``dataset.setting=``, …), nested nodes with a
  trailing ``.``; ``dataset.setting=<TAB>``: its current value (``true``/``false`` for a flag);
- a bare ``<TAB>``: the config groups (``dataset=``, ``hydra/launcher=``), the top-level knobs
  (``n_way=``, ``seed=``, …), the groups' nodes (``matcher.``) and ``hydra.run.dir=``.

Bash splits words at ``=`` (``COMP_WORDBREAKS``), so ``matcher=cl`` reaches a completer as
``matcher``, ``=``, ``cl``; :class:`BashComplete` joins them again and answers with the part
after ``=``, which is what bash replaces.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["overrides_completion", "complete_override", "register_shells", "HIDDEN_GROUPS"]

#: Config groups a user does not choose on the command line (paths: set the variables; local: a file).
HIDDEN_GROUPS = ("local", "paths")
#: Hydra's own groups that are worth offering.
_HYDRA_GROUPS = ("hydra/launcher", "hydra/sweeper")


def overrides_completion(config_name: str) -> Callable[..., list[tuple[str, str]]]:
    """A Typer ``autocompletion`` callback for the overrides argument of the command composing ``config_name``."""

    def complete(ctx, incomplete):  # noqa: ANN001, ANN202 - Typer binds the parameters by these names
        previous = [str(a) for a in (*(ctx.params.get("overrides") or ()), *(ctx.args or ()))]
        return complete_override(config_name, previous, incomplete or "")

    return complete


def _compose(config_name: str, previous: Sequence[str]) -> tuple[Any, dict[str, Any]]:
    """The command's config with the typed overrides (those that compose; a sweep's lists left out)."""
    from omegaconf import OmegaConf

    from objm.config.compose import compose

    usable = [o for o in previous if "=" in o and not o.startswith("-") and "," not in o and "(" not in o]
    for attempt in (usable, []):
        try:
            cfg = compose(config_name, attempt, job_name=config_name, with_hydra=True)
        except Exception:  # noqa: BLE001 - a half-typed override must not break completion
            continue
        choices = OmegaConf.to_container(cfg.hydra.runtime.choices)
        assert isinstance(choices, dict)
        return cfg, choices
    return None, {}


def _groups(choices: dict[str, Any]) -> list[str]:
    """The groups to offer: the command's own (``dataset``, ``matcher``…) and Hydra's launcher and sweeper."""
    own = [g for g in choices if not g.startswith("hydra/") and g not in HIDDEN_GROUPS]
    return sorted(own) + [g for g in _HYDRA_GROUPS if g in choices]


def _shown(value: Any) -> str:
    """A config value as an override writes it (``true``, ``null``, ``[320, 240]``)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _raw(cfg: Any, path: str) -> Any:
    """The value at ``path``, interpolations unresolved (None where there is none)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    node = OmegaConf.select(cfg, path, default=None, throw_on_resolution_failure=False)
    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=False)
    try:
        parent, _, key = path.rpartition(".")
        holder = OmegaConf.select(cfg, parent) if parent else cfg
        return OmegaConf.to_container(holder, resolve=False)[key] if isinstance(holder, DictConfig) else node
    except Exception:  # noqa: BLE001
        return node


def _children(cfg: Any, path: str) -> list[tuple[str, str]]:
    """``path.key=`` (a value, its current one as help) or ``path.key.`` (a node) for each key under ``path``."""
    raw = _raw(cfg, path) if path else None
    if path and not isinstance(raw, dict):
        return []
    node = raw if path else {k: _raw(cfg, k) for k in cfg if k != "hydra"}
    out = []
    for key, value in node.items():
        name = f"{path}.{key}" if path else str(key)
        if isinstance(value, dict):
            out.append((f"{name}.", f"{len(value)} keys"))
        elif not str(key).startswith("_"):
            out.append((f"{name}=", f"now {_shown(value)}"[:80]))
    return out


def _values(cfg: Any, choices: dict[str, Any], key: str, value: str) -> list[tuple[str, str]]:
    """Completions of ``key=value``: a group's options (a sweep's next one after a comma), or a key's value."""
    if key in _groups(choices) or key in choices:
        from objm.config.compose import group_options

        head, sep, _ = value.rpartition(",")
        now = choices.get(key)
        return [(f"{key}={head}{sep}{o}", "chosen now" if o == now else "") for o in group_options(key)]
    if cfg is None:
        return []
    current = _raw(cfg, key)
    if isinstance(current, dict):
        return []
    values = [_shown(current)] + (["false" if current else "true"] if isinstance(current, bool) else [])
    return [(f"{key}={v}", "now" if i == 0 else "") for i, v in enumerate(dict.fromkeys(values))]


def complete_override(config_name: str, previous: Sequence[str], incomplete: str) -> list[tuple[str, str]]:
    """Completions of one Hydra override of the command composing ``config_name``.

    Args:
        config_name: the command's primary config (``run``, ``classify``, ``rearrange``, ``prompts_tune``).
        previous: the overrides typed before it (their choices apply: ``matcher=visual matcher.<TAB>``).
        incomplete: what is typed of it so far (``matcher=cl``, ``dataset.``, ``+…``/``~…`` allowed).

    Returns:
        ``(completion, help)`` pairs that start with ``incomplete``, e.g. ``("matcher=clip_semfeat", "")``.
    """
    prefix = next((p for p in ("++", "+", "~") if incomplete.startswith(p)), "")
    typed = incomplete[len(prefix):]
    cfg, choices = _compose(config_name, previous)
    key, eq, value = typed.partition("=")
    if eq:
        found = _values(cfg, choices, key, value)
    elif "." in typed:
        found = _children(cfg, typed.rpartition(".")[0]) if cfg is not None else []
    else:
        found = [(f"{g}=", f"config group, now {choices.get(g) or 'none'}") for g in _groups(choices)]
        found += _children(cfg, "") if cfg is not None else []
        found += [("hydra.run.dir=", "the run directory (rerunning into it resumes)"),
                  ("hydra.sweep.dir=", "with -m: the sweep's directory")]
    return [(prefix + c, h) for c, h in dict(found).items() if (prefix + c).startswith(incomplete)]


def _joined(words: Sequence[str]) -> list[str]:
    """Words as bash split them at ``=`` (``key``, ``=``, ``value``) joined back into overrides."""
    out: list[str] = []
    i = 0
    while i < len(words):
        if words[i] == "=" and out:
            out[-1] += "=" + (words[i + 1] if i + 1 < len(words) else "")
            i += 2
            continue
        out.append(words[i])
        i += 1
    return out


def _bash_class() -> Any:
    """Typer's bash completion with the words bash split at ``=`` joined again (None without Typer's class)."""
    try:
        from typer._completion_classes import BashComplete as TyperBash
    except ImportError:  # a Typer without it: its own completion stands
        return None

    class BashComplete(TyperBash):  # type: ignore[misc, valid-type]
        """Bash: ``matcher`` ``=`` ``cl`` is the override ``matcher=cl``; answers are what follows ``=``."""

        _cut = ""

        def get_completion_args(self) -> tuple[list[str], str]:
            args, incomplete = super().get_completion_args()
            if incomplete == "=" and args:  # the cursor right after "key="
                args, incomplete = args[:-1], args[-1] + "="
            elif len(args) >= 2 and args[-1] == "=":  # "key=" then a partial value
                args, incomplete = args[:-2], f"{args[-2]}={incomplete}"
            # Bash replaces only the text after the last "=": answer with that part.
            self._cut = incomplete.rpartition("=")[0] + "=" if "=" in incomplete else ""
            return _joined(args), incomplete

        def format_completion(self, item: Any) -> str:
            value = str(item.value)
            return value[len(self._cut):] if self._cut and value.startswith(self._cut) else value

    return BashComplete


def register_shells() -> None:
    """Register objm's bash completion over Typer's (call after Typer registered its own)."""
    cls = _bash_class()
    if cls is None:
        return
    try:
        from typer._click.shell_completion import add_completion_class
    except ImportError:  # a Typer on the installed click
        from click.shell_completion import add_completion_class
    add_completion_class(cls, "bash")
