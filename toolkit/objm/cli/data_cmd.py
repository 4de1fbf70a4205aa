"""``objm data``: fetch a dataset's files (``objm data fetch lvis --root DIR``)."""

from __future__ import annotations

from typing import Any, List, Optional

import typer

app = typer.Typer(help="Download and prepare datasets.", no_args_is_help=True)


#: Option names whose values are text, never YAML numbers (``sha256=000…0`` is a checksum, not 0).
_TEXT_SUFFIXES = ("sha256", "md5", "expected_size")
_TEXT_KEYS = ("max_extract_bytes",)


def _is_text_option(key: str, annotation: Any = None) -> bool:
    """Whether ``key``'s value is taken as typed: a checksum, a size, or a parameter annotated ``str``."""
    if key.endswith(_TEXT_SUFFIXES) or key in _TEXT_KEYS:
        return True
    text = annotation if isinstance(annotation, str) else ("str" if annotation is str else "")
    return text.replace(" ", "") in ("str", "str|None", "Optional[str]")


def parse_options(pairs: list[str], text_keys: Any = ()) -> dict[str, Any]:
    """``KEY=VALUE`` words as keyword arguments; values are read as YAML (``min_area=900``, ``classes=[mug,cup]``).

    Checksums (keys ending in ``sha256``/``md5``), sizes (``…expected_size``,
    ``max_extract_bytes``) and the keys in ``text_keys`` keep their text as typed, so
    ``sha256=0000…`` stays a 64-digit checksum instead of becoming the number 0.

    Args:
        pairs: the words.
        text_keys: further keys whose values are text.

    Returns:
        ``{key: value}``.

    Raises:
        ConfigError: on a word without ``=`` or with a key that is not a Python name.
    """
    import yaml

    from objm.errors import ConfigError

    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        key = key.strip().removeprefix("dataset.")
        if not sep or not key.isidentifier():
            raise ConfigError(f"expected KEY=VALUE, got {pair!r}", hint="e.g. objm data fetch lvis --root DIR workers=4")
        if key in text_keys or _is_text_option(key):
            options[key] = raw.strip()
            continue
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError:
            value = raw  # not YAML: take the text as it is (a URL with odd characters, say)
        options[key] = raw if isinstance(value, dict) else value  # "a: b" is text here, not a mapping
    return options


@app.command("fetch", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def fetch(
    name: str = typer.Argument(..., help="Dataset plugin name, e.g. lvis."),
    root: str = typer.Option(..., "--root", help="Folder to put the data in (pass it as dataset.root later)."),
    split: Optional[str] = typer.Option(None, "--split", help="Which split, where the dataset has several."),
    options: Optional[List[str]] = typer.Argument(None, help="KEY=VALUE options of the dataset's fetch "
                                                  "(e.g. classes=[mug,cup] workers=4).", show_default=False),
) -> None:
    """Download a dataset's files into ROOT (resumable: rerun to continue)."""
    import inspect

    from objm.console import out
    from objm.errors import ConfigError, DataError
    from objm.protocols import FetchableDataset
    from objm.registry import load_plugin

    cls = load_plugin("dataset", name)
    if not isinstance(cls, FetchableDataset):  # checked on the class: fetch is a classmethod
        raise DataError(f"dataset {name!r} has nothing to fetch (its plugin has no fetch method)",
                        hint="put its files in place by hand, as its documentation says")
    fetcher = cls.fetch
    from objm.io.download import validate_fetch_options

    params = inspect.signature(fetcher).parameters
    text_keys = {k for k, p in params.items() if _is_text_option(k, p.annotation)}
    kwargs = parse_options(list(options or []), text_keys)
    if split is not None:
        kwargs["split"] = split
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(kwargs) - set(params))
        if unknown:
            raise ConfigError(f"dataset {name!r} fetch has no option {unknown[0]!r}",
                              hint=f"options: {', '.join(p for p in params if p != 'root')}")
    kwargs = validate_fetch_options(kwargs)  # checksums, sizes: before anything is downloaded
    summary = fetcher(root=root, **kwargs)
    if isinstance(summary, dict):
        for key, value in summary.items():
            out.print(f"{key}: {value}", highlight=False, markup=False)
    out.print(f"{name} data ready in {root}", highlight=False, markup=False)
