"""``objm runs --format markdown|csv``: the table's rows, whole, with the notes on stderr."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from run_fixture import fake_run

HEADER = ["command", "matcher", "dataset/setting", "status", "metric", "count", "weights", "wall", "date",
          "directory"]


def _outputs(root: Path) -> dict[str, Path]:
    """Two finished runs (a known order and wall time) and a partial one (a killed run: a log, no results)."""
    runs = {
        "colour": fake_run(root, "colour", dataset="sim", setting="cross_instance/easy", correct=3, valid=8,
                           created="2026-01-02T10:00:00+0000", timings_s={"total": 12.5}),
        "clip": fake_run(root, "clip | piped", command="classify", dataset="sim", matcher="clip_semfeat",
                         metrics={"top1": 0.25, "top5": 0.75}, weights="random", n_crops=40,
                         created="2026-01-03T10:00:00+0000", timings_s={"total": 75.0}),
    }
    partial = root / "partial"
    partial.mkdir()
    (partial / "overrides.yaml").write_text("- matcher=random\n- n_problems=6\n")
    (partial / "config.yaml").write_text("n_way: 8\ndataset: {_name_: sim}\nmatcher: {_name_: random}\n")
    (partial / "problems.jsonl").write_text('{"id": "a"}\n{"id": "b"}\n')
    runs["partial"] = partial
    return runs


def _records(cli, root: Path) -> list[dict]:
    code, out, err = cli("runs", str(root), "--format", "json")
    assert code == 0, err
    return json.loads(out)


def test_csv_is_the_tables_rows_and_nothing_else(cli, tmp_path):
    root = tmp_path / "outputs"
    runs = _outputs(root)
    records = _records(cli, root)
    code, out, err = cli("runs", str(root), "--format", "csv")
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == HEADER
    body = {Path(r[-1]).name: r for r in rows[1:]}
    assert len(rows) == 1 + 3 and set(body) == {"colour", "clip | piped", "partial"}
    # Newest first, as the JSON records (the partial run is dated by its files' time: now).
    assert [Path(r[-1]).name for r in rows[1:]] == [Path(r["directory"]).name for r in records]
    assert body["clip | piped"] == ["classify", "clip_semfeat", "sim", "finished", "top1 25.0%", "40 crops",
                                    "random", "1m15s", "2026-01-03 10:00", str(runs["clip"].resolve())]
    assert body["colour"] == ["run", "colour_hist", "sim/cross_instance/easy", "finished", "37.5%",
                              "10 problems", "none", "12.5 s", "2026-01-02 10:00", str(runs["colour"].resolve())]
    assert body["partial"][:6] == ["run", "random", "sim", "partial", "n/a", "2 problems"]
    # The resume note goes to stderr: stdout parses as CSV alone.
    resume = f"objm run matcher=random n_problems=6 hydra.run.dir={runs['partial'].resolve()}"
    assert f"resume: {resume}" in err and "resume" not in out


def test_markdown_table_escapes_pipes_and_keeps_every_cell(cli, tmp_path):
    root = tmp_path / "outputs"
    runs = _outputs(root)
    code, out, err = cli("runs", str(root), "--format", "markdown")
    assert code == 0, err
    lines = out.strip().splitlines()
    assert lines[0] == "**3 run(s), newest first**" and lines[1] == ""
    assert lines[2] == "| " + " | ".join(HEADER) + " |" and lines[3] == "|" + "---|" * len(HEADER)
    clip = str(runs["clip"].resolve()).replace("|", "\\|")
    assert f"| classify | clip_semfeat | sim | finished | top1 25.0% | 40 crops | random | 1m15s | " \
           f"2026-01-03 10:00 | {clip} |" in lines
    assert len(lines) == 4 + 3 and "resume: objm run" in err


def test_empty_machine_formats_print_the_header_and_json_an_empty_list(cli, tmp_path):
    (tmp_path / "none").mkdir()
    code, out, err = cli("runs", str(tmp_path / "none"), "--format", "csv")
    assert code == 0 and out == ",".join(HEADER) + "\n"
    assert "no runs under" in err
    code, out, _ = cli("runs", str(tmp_path / "none"), "--format", "json")
    assert code == 0 and json.loads(out) == []
    code, out, err = cli("runs", str(tmp_path / "none"), "--format", "yaml")
    assert code == 2 and "yaml" in err and "markdown" in err


def test_a_run_over_a_crop_folder_is_listed_by_its_folder_not_the_dataset_group(cli, tmp_path):
    root = tmp_path / "outputs"
    fake_run(root, "crops", command="classify", dataset="folder:/data/my_crops", setting=None, matcher="clip_semfeat",
             choices={"dataset": "sim", "matcher": "clip_semfeat"}, metrics={"top1": 0.5}, n_crops=72,
             crop_source="folder:/data/my_crops", created="2026-01-03T10:00:00+0000")
    partial = root / "partial"
    partial.mkdir()
    (partial / "overrides.yaml").write_text("- crops=/data/other\n")
    (partial / "config.yaml").write_text("crops: /data/other\ndataset: {_name_: sim, setting: same_instance}\n"
                                         "matcher: {_name_: clip_semfeat}\n")
    (partial / "predictions.jsonl").write_text('{"key": "a"}\n')
    code, out, err = cli("runs", str(root), "--format", "csv")
    assert code == 0, err
    rows = {Path(r[-1]).name: r for r in list(csv.reader(io.StringIO(out)))[1:]}
    assert rows["crops"][:6] == ["classify", "clip_semfeat", "folder:/data/my_crops", "finished", "top1 50.0%",
                                 "72 crops"]
    assert rows["partial"][:6] == ["classify", "clip_semfeat", "folder:/data/other", "partial", "n/a", "1 crops"]
