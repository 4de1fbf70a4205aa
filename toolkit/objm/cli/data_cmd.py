"""``objm data``: fetch a dataset's files (``objm data fetch lvis --root DIR``); export its crops
as a crop folder for ``objm prompts tune crops=DIR`` and ``objm classify crops=DIR`` (``objm data crops``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, List, Optional

import typer

app = typer.Typer(help="Download and prepare datasets; export their crops.", no_args_is_help=True)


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


_CROPS_HELP = (
    "Write a dataset's labelled crops as a crop folder: OUT/<label>/NNNN.png (8-bit RGB) and "
    "OUT/<label>/NNNN.mask.png (255 = object), and OUT/crops.csv (file, label, instance, source key). "
    "The crops are those objm classify and objm prompts tune take from the same overrides (the unique "
    "labelled crops of the first n_problems problems); read the folder back with crops=OUT.\n\n"
    "Example: objm data crops dataset=sim n_problems=10 --per-class 6 --out my_crops"
)


@app.command("crops", context_settings={"allow_extra_args": True, "ignore_unknown_options": True}, help=_CROPS_HELP)
def crops(
    overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides selecting the crops: dataset=…, "
                                                    "n_problems=…, seed=…, dataset.setting=…", show_default=False),
    out: Optional[Path] = typer.Option(None, "--out", help="The crop folder to create (new, or empty); "
                                       "required unless --cfg or --info.", show_default=False),
    per_class: Optional[int] = typer.Option(None, "--per-class", min=1, help="At most this many crops per class "
                                            "(the first met) \\[default: all]", show_default=False),
    cfg_part: Optional[str] = typer.Option(None, "--cfg", "-c", help="Print the composed config and stop: job, "
                                           "hydra or all (as Hydra's --cfg).", show_default=False),
    package: Optional[str] = typer.Option(None, "--package", "-p", help="With --cfg: only this node."),
    resolve: bool = typer.Option(False, "--resolve", help="With --cfg: resolve interpolations."),
    info: bool = typer.Option(False, "--info", help="Print the config search path, defaults list and chosen "
                              "options, and stop."),
) -> None:
    from objm.cli.config_cmd import print_config, print_info
    from objm.config.compose import compose
    from objm.config.knobs import validate_knobs
    from objm.console import progress
    from objm.embedding.crop_export import check_out_folder, export_crops
    from objm.embedding.crops import crop_source

    # The classify config: its dataset node and knobs select the crops exactly as objm classify does.
    overrides = list(overrides or [])
    if info:
        print_info("classify", overrides)
        return
    if cfg_part is not None:
        print_config("classify", overrides, part=cfg_part, package=package, resolve=resolve)
        return
    if out is None:
        from objm.errors import ConfigError

        raise ConfigError("objm data crops needs --out DIR, the crop folder to create",
                          hint="e.g. objm data crops dataset=sim n_problems=10 --out my_crops")
    check_out_folder(out)  # before any scene is rendered
    cfg = compose("classify", overrides)
    knobs = validate_knobs(cfg)
    source = crop_source(cfg, knobs.seed, cfg.get("crops"))
    bar = progress(transient=True)
    task = bar.add_task("exporting crops", total=None)
    with bar:
        result = export_crops(source, out, per_class=per_class, advance=lambda n: bar.update(task, advance=n))
    print_export(result, source.name)


def print_export(result: Any, source_name: str) -> None:
    """The crops written per class, where the folder is, and the commands that read it."""
    from rich.table import Table

    from objm.console import emit_table, note

    table = Table(title=f"objm data crops: {result.n_crops} crops of {len(result.per_class)} classes "
                  f"from {source_name}", header_style="bold")
    table.add_column("class", overflow="fold")
    table.add_column("crops", justify="right")
    for label, n in sorted(result.per_class.items()):  # as crops=DIR lists them
        table.add_row(label, str(n))
    emit_table(table)
    if result.stats.get("failures"):
        note(f"[yellow]warning:[/] {result.stats['failures']} problem(s) could not be built and gave no crops",
             highlight=False)
    note(f"crop folder: {result.out} (crops.csv lists each crop's source)", highlight=False, soft_wrap=True)
    note(f"use it: objm prompts tune crops={result.out} --candidates FILE  |  objm classify crops={result.out}",
         highlight=False, soft_wrap=True, markup=False)
