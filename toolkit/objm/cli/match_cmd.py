"""``objm match GOAL CURRENT``: match one goal image's objects to one current image's (a robot's step).

The masks come from folders (``--goal-masks DIR``: one PNG per object, or an instance-label
PNG) or from a segmenter (``segmenter=depth_tabletop --goal-depth … --current-depth …
--camera cam.yaml``). The config is ``objm run``'s (:func:`objm.deploy.api.compose_match_config`);
the pairs and unmatched objects are printed and written, with ``matches.png``, to ``--out``
(default ``outputs/match/<date_time>``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, List, Optional

import typer

from objm.console import FORMAT_HELP

HELP = (
    "Match the objects of a goal image to those of a current image (one pair, as a robot does).\n\n"
    "Masks from folders (--goal-masks DIR / --current-masks DIR: one PNG per object, non-zero = "
    "object, or one instance-label PNG: pixel = object id, 0 = background), or from a segmenter "
    "(segmenter=depth_tabletop with --goal-depth/--current-depth and --camera). The overrides are "
    "objm run's (matcher, prompts, assigner, device, dataset.padding/square/min_area …). Labels are "
    "optional: --labels mug,bowl (or a prompt file, or a text file of one label a line); without them "
    "only visual matchers work. Writes matches.json and matches.png into --out.\n\n"
    "Example: objm match goal.png current.png --goal-masks goal_masks --current-masks current_masks "
    "matcher=colour_hist"
)

OVERRIDES_HELP = "Hydra overrides as for objm run, e.g. matcher=colour_hist assigner.threshold=0.3 segmenter=depth_tabletop."
MASKS_HELP = "The {side} image's objects: a folder of one PNG per object, or an instance-label PNG."
DEPTH_HELP = ("With a segmenter: the {side} image's depth, a 16-bit PNG (units of the camera file's depth_scale, "
              "default millimetres) or a .npy array of metres.")
CAMERA_HELP = "With a depth segmenter: the camera file (YAML: fx, fy, cx, cy in pixels; optional depth_scale, far)."
LABELS_HELP = ("The class names that may be present: mug,bowl, or a file (a prompt file, or one label a line). "
               "Default: the prompt file's labels with prompts=file, else none (visual matchers only).")
OUT_HELP = "Where matches.json and matches.png go (default: outputs/match/<date_time>, as objm run)."


def parse_labels(value: str | None) -> list[str] | None:
    """``--labels``: a comma list, a prompt file (YAML, its labels), or a text file of one label a line."""
    from objm.errors import DataError

    if value is None:
        return None
    path = Path(value).expanduser()
    if path.is_file():
        if path.suffix.lower() in (".yaml", ".yml"):
            from objm.prompts.file_format import read_prompt_file

            labels = list(read_prompt_file(path).labels)
        else:
            try:
                lines = path.read_text(encoding="utf-8").splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                raise DataError(f"cannot read the labels file {path}: {exc}") from exc
            labels = [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
        if not labels:
            raise DataError(f"--labels {path}: the file names no label")
        return labels
    labels = [part.strip() for part in value.split(",") if part.strip()]
    if not labels:
        raise DataError(f"--labels {value!r} names no label", hint="e.g. --labels mug,bowl")
    return labels


def _side(side: str, image_path: Path, masks_path: Optional[Path], depth_path: Optional[Path], camera: Any,
          matcher: Any) -> tuple[Any, list[str], list[Any], str]:
    """One side's image, object names and masks, and where the masks came from."""
    from objm.errors import ConfigError, DataError
    from objm.io.images import read_masks, read_rgb

    rgb = read_rgb(image_path)
    if masks_path is not None:
        names, masks = read_masks(masks_path)
        if masks and masks[0].shape != rgb.shape[:2]:
            raise DataError(f"the masks in {masks_path} are {masks[0].shape[1]}×{masks[0].shape[0]} but "
                            f"{image_path} is {rgb.shape[1]}×{rgb.shape[0]}: masks must have their image's size")
        return rgb, names, masks, str(masks_path)
    if matcher.segmenter is None:
        raise ConfigError(f"no masks for the {side} image",
                          hint=f"give --{side}-masks DIR (one PNG per object, or an instance-label PNG), or a "
                               f"segmenter: segmenter=depth_tabletop --{side}-depth D.png --camera cam.yaml")
    depth = None
    if depth_path is not None:
        from objm.deploy.camera import read_depth

        if camera is None:
            raise ConfigError(f"--{side}-depth needs --camera FILE (fx, fy, cx, cy in pixels)")
        depth = read_depth(depth_path, camera, rgb.shape)
    masks = matcher.segment(rgb, depth, camera)
    return rgb, [str(i) for i in range(len(masks))], masks, f"segmenter {matcher.names.get('segmenter')}"


def _shown(index: int, name: str) -> str:
    """An object as the tables show it: ``2 mug_a``, or ``2`` where its name is its index."""
    return str(index) if name == str(index) else f"{index} {name}"


def _print(record: dict[str, Any], fmt: str) -> None:
    """The pairs table and the unmatched objects, in ``fmt``."""
    from rich.markup import escape
    from rich.table import Table

    from objm.console import emit_json, emit_table

    if fmt == "json":
        emit_json(record)
        return
    objects = record["objects"]
    if fmt == "csv":  # one document that parses: a row per pair, then a row per unmatched object
        emit_table(_csv_table(record))
        return
    pairs = Table(title=f"objm match: {len(record['pairs'])} pair(s) ({record['matcher']})", header_style="bold")
    for col in ("goal", "current", "score"):
        pairs.add_column(col, overflow="fold", justify="right" if col == "score" else "left")
    for p in record["pairs"]:
        pairs.add_row(escape(_shown(p["goal"], p["goal_name"])), escape(_shown(p["current"], p["current_name"])),
                      f"{p['score']:.4f}")
    emit_table(pairs)
    rest = Table(title="unmatched objects", header_style="bold")
    for col in ("image", "object", "why"):
        rest.add_column(col, overflow="fold")
    for side in ("goal", "current"):
        for i in record[f"unmatched_{side}"]:
            entry = objects[side][i]
            rest.add_row(side, escape(_shown(i, entry["name"])), _unmatched_why(entry))
    if rest.row_count or fmt != "table":
        emit_table(rest)


def _unmatched_why(entry: dict[str, Any]) -> str:
    """Why an object has no pair: skipped as too small, or no partner."""
    return f"skipped: {entry['area']} px < min_area" if entry["skipped"] else "no partner"


def _csv_table(record: dict[str, Any]) -> Any:
    """Pairs and unmatched objects in one table: goal, current, score, status."""
    from rich.table import Table
    from rich.text import Text

    objects = record["objects"]
    table = Table("goal", "current", "score", "status")
    for p in record["pairs"]:  # Text cells: a name is never read as markup
        table.add_row(Text(_shown(p["goal"], p["goal_name"])), Text(_shown(p["current"], p["current_name"])),
                      f"{p['score']:.4f}", "matched")
    for side in ("goal", "current"):
        for i in record[f"unmatched_{side}"]:
            entry = objects[side][i]
            shown = Text(_shown(i, entry["name"]))
            table.add_row(shown if side == "goal" else "", shown if side == "current" else "", "", _unmatched_why(entry))
    return table


def register(app: typer.Typer) -> None:
    """Add the ``match`` command to ``app``."""

    @app.command("match", help=HELP, context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                                                       "help_option_names": ["-h", "--help"]})
    def match(
        goal: Path = typer.Argument(..., help="The goal image (8-bit colour PNG or JPEG).", show_default=False),
        current: Path = typer.Argument(..., help="The current image.", show_default=False),
        overrides: Optional[List[str]] = typer.Argument(None, help=OVERRIDES_HELP, show_default=False),
        goal_masks: Optional[Path] = typer.Option(None, "--goal-masks", help=MASKS_HELP.format(side="goal")),
        current_masks: Optional[Path] = typer.Option(None, "--current-masks", help=MASKS_HELP.format(side="current")),
        goal_depth: Optional[Path] = typer.Option(None, "--goal-depth", help=DEPTH_HELP.format(side="goal")),
        current_depth: Optional[Path] = typer.Option(None, "--current-depth", help=DEPTH_HELP.format(side="current")),
        camera_file: Optional[Path] = typer.Option(None, "--camera", help=CAMERA_HELP),
        labels: Optional[str] = typer.Option(None, "--labels", help=LABELS_HELP),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help=OUT_HELP),
        fmt: str = typer.Option("table", "--format", help=FORMAT_HELP, metavar="table|markdown|csv|json"),
        cfg_part: Optional[str] = typer.Option(None, "--cfg", "-c", help="Print the composed config (job, hydra or "
                                               "all) and match nothing.", metavar="job|hydra|all"),
        package: Optional[str] = typer.Option(None, "--package", "-p", help="With --cfg: print only this node."),
        resolve: bool = typer.Option(False, "--resolve", help="With --cfg: resolve ${…} interpolations."),
    ) -> None:
        from objm.console import formatted, note

        with formatted(fmt):
            if cfg_part is not None:
                from objm.cli.config_cmd import print_config
                from objm.deploy.api import CONFIG_NAME, match_overrides

                return print_config(CONFIG_NAME, match_overrides(list(overrides or [])), part=cfg_part,
                                    package=package, resolve=resolve)
            from objm.runs.runlog import console_logging

            with console_logging():  # warnings as `objm run` prints them (no Hydra job here)
                record, where = run_match(goal, current, list(overrides or []), goal_masks=goal_masks,
                                          current_masks=current_masks, goal_depth=goal_depth,
                                          current_depth=current_depth, camera_file=camera_file,
                                          labels=parse_labels(labels), out=out)
            _print(record, fmt)
            if record["settings"].get("weights") == "random":
                note("[yellow]warning:[/] random weights — not a pretrained result")
            note(f"matches: {where / 'matches.json'}  picture: {where / 'matches.png'}", highlight=False,
                 soft_wrap=True)


def run_match(goal: Path, current: Path, overrides: list[str], *, goal_masks: Optional[Path] = None,
              current_masks: Optional[Path] = None, goal_depth: Optional[Path] = None,
              current_depth: Optional[Path] = None, camera_file: Optional[Path] = None,
              labels: list[str] | None = None, out: Optional[Path] = None) -> tuple[dict[str, Any], Path]:
    """What ``objm match`` does: build the matcher, read both sides, match, write the two files.

    Returns:
        ``(record, out_dir)``: the ``matches.json`` content and where it was written.
    """
    from objm.config.compose import check_writable
    from objm.deploy.api import Matcher

    matcher = Matcher.from_config(overrides, labels=labels, labels_required=True)
    target = Path(out if out is not None else matcher.output_dir).expanduser().absolute()
    existed = target.exists()
    where = check_writable(target)  # before any work, as objm run does
    try:
        return _match_into(where, matcher, goal, current, goal_masks=goal_masks, current_masks=current_masks,
                           goal_depth=goal_depth, current_depth=current_depth, camera_file=camera_file)
    except BaseException:
        if not existed:  # a bad input leaves no empty output folder behind
            try:
                where.rmdir()  # only if still empty
            except OSError:
                pass
        raise


def _match_into(where: Path, matcher: Any, goal: Path, current: Path, *, goal_masks: Optional[Path],
                current_masks: Optional[Path], goal_depth: Optional[Path], current_depth: Optional[Path],
                camera_file: Optional[Path]) -> tuple[dict[str, Any], Path]:
    """Read both sides, match them with ``matcher`` and write ``matches.json``/``matches.png`` into ``where``."""
    from objm import __version__
    from objm.deploy.picture import draw_matches
    from objm.io.atomic import atomic_write_json
    from objm.runs.header import timestamp

    camera = None
    if camera_file is not None:
        from objm.deploy.camera import read_camera

        camera = read_camera(camera_file)
    g_rgb, g_names, g_masks, g_from = _side("goal", goal, goal_masks, goal_depth, camera, matcher)
    c_rgb, c_names, c_masks, c_from = _side("current", current, current_masks, current_depth, camera, matcher)
    result = matcher.match(g_rgb, g_masks, c_rgb, c_masks)
    record = {"command": "match", "objm_version": __version__, "date": timestamp(),
              "goal": str(goal), "current": str(current), "goal_masks": g_from, "current_masks": c_from,
              "matcher": matcher.names["matcher"], "assigner": matcher.names["assigner"],
              **result.to_record(g_names, c_names), "settings": matcher.describe(), "stats": matcher.stats()}
    atomic_write_json(where / "matches.json", record)
    draw_matches(where / "matches.png", result, g_rgb, c_rgb, g_masks, c_masks, g_names, c_names,
                 title=f"{goal} → {current}: {len(result.pairs)} pair(s) ({matcher.names['matcher']})")
    return record, where
