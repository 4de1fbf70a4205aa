"""objm report --html without a browser: the page parsed back with Python's HTML parser.

Its table equals report.json (and shows report.md's text), its galleries hold the pictures the
runs wrote (byte for byte), the wrong-only filter's data attributes follow problems.jsonl and
episodes.jsonl, and nothing refers to the network. The browser half is tests/e2e/test_report_html.py.
"""

from __future__ import annotations

import base64
import json
import shlex
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import FAKES, read_jsonl
from report_page import assert_table_is_the_report, external_references, parse_page, run_items
from run_fixture import fake_run


@pytest.fixture(scope="module")
def toy_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A random and a colour_hist run on the toy dataset, made once (random gets most matches wrong)."""
    from objm.cli import main
    from objm.registry import default_registry

    root = tmp_path_factory.mktemp("toy-runs")
    random_run, colour_run = root / "random", root / "colour"
    imported = "objm_toy_plugins" in sys.modules
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(FAKES / "toy_plugins"))
        default_registry.cache_clear()
        for matcher, run, drawn in (("random", random_run, 2), ("colour_hist", colour_run, 2)):
            assert main(["run", "dataset=toy", f"matcher={matcher}", "n_way=4", "n_problems=6",
                         f"plot_problems={drawn}", f"hydra.run.dir={run}"]) == 0
    default_registry.cache_clear()
    if not imported:
        sys.modules.pop("objm_toy_plugins", None)  # the toy_plugins fixture imports its own copy
    return random_run, colour_run


def _copy(run: Path, root: Path) -> Path:
    """A run directory copied (a test that changes it leaves the module's runs as they were)."""
    return Path(shutil.copytree(run, root / run.name))


def _episode_run(root: Path) -> Path:
    """A rearrange run directory as objm rearrange writes it: two episodes, the first one wrong."""
    run = fake_run(root, "rearrange", command="rearrange", dataset="sim", setting="same_instance", n_way=2,
                   matcher="colour_hist", correct=2, valid=4)
    for i, (correct, success) in enumerate(((0, False), (2, True))):
        line = {"episode": i, "n_objects": 2, "objects_in_place": 2 * success, "success": success,
                "matching": {"correct": correct, "valid": 2, "error": None},
                "objects": [{"label": "mug", "error_cm": 0.5 if success else 21.0, "success": success,
                             "failure": None if success else "matched to the goal of a duck"},
                            {"label": "duck", "error_cm": 1.0, "success": success, "failure": None}]}
        with (run / "episodes.jsonl").open("a") as fh:
            fh.write(json.dumps(line) + "\n")
        folder = run / f"episode_{i:03d}"
        folder.mkdir()
        Image.fromarray(np.full((30, 40, 3), 60 * i, np.uint8)).save(folder / "overview.png")
        frames = [Image.fromarray(np.full((12, 16, 3), v, np.uint8)) for v in (0, 128, 255)]
        frames[0].save(folder / "rollout.gif", save_all=True, append_images=frames[1:])
    return run


def _embedded(src: str) -> bytes:
    assert src.startswith("data:image/") and ";base64," in src, src[:60]
    return base64.b64decode(src.split(",", 1)[1])


def test_html_page_table_equals_report_json_and_galleries_hold_the_runs_pictures(cli, toy_runs, tmp_path):
    random_run, colour_run = toy_runs
    episodes = _episode_run(tmp_path / "runs")
    rep = tmp_path / "rep"
    code, out, err = cli("report", str(random_run), str(colour_run), str(episodes), "--html", "--out", str(rep))
    assert code == 0, err
    assert f"        {rep}/report.html" in out  # listed with the report's other files
    page = parse_page((rep / "report.html").read_text(encoding="utf-8"))

    assert_table_is_the_report(page, rep)
    assert external_references(page) == []
    assert any(m.get("http-equiv") == "Content-Security-Policy" and "default-src 'none'" in m["content"]
               for m in page.meta)
    # The deterioration plot, embedded as the very bytes report wrote.
    assert (rep / "accuracy_vs_setting.png").read_bytes() in {_embedded(s) for s in page.images}

    # Each run's drawn problems: a card with its two PNGs (byte for byte), wrong exactly where
    # problems.jsonl counts fewer correct than valid matches.
    embedded = [_embedded(s) for s in page.images]
    for run in (random_run, colour_run):
        items = run_items(page, run)
        for rec in read_jsonl(run / "problems.jsonl"):
            name = rec["id"].replace(":", "_")
            drawn = (run / "plots" / f"match_{name}.png").exists()
            item = items.get(("problem", rec["id"]))
            if drawn:
                assert item["data-wrong"] == ("true" if rec["correct"] < rec["valid"] else "false"), rec
                for kind in ("match", "similarity"):
                    assert (run / "plots" / f"{kind}_{name}.png").read_bytes() in embedded
            elif rec["correct"] < rec["valid"]:  # wrong but not drawn: listed by id, shown by the filter
                assert item is not None and item["data-wrong"] == "true" and "undrawn" in item["class"]
            else:
                assert item is None
    assert sum(i["data-wrong"] == "false" for i in page.items if i["data-kind"] == "problem") >= 2  # colour_hist's

    # Episodes: wrong and failed from episodes.jsonl, the overview and the rollout GIF embedded.
    items = run_items(page, episodes)
    assert items[("episode", "episode 0")]["data-wrong"] == "true"
    assert items[("episode", "episode 0")]["data-failed"] == "true"
    assert items[("episode", "episode 1")]["data-wrong"] == "false"
    assert items[("episode", "episode 1")]["data-failed"] == "false"
    for i in (0, 1):
        for name in ("overview.png", "rollout.gif"):
            assert (episodes / f"episode_{i:03d}" / name).read_bytes() in embedded
    assert any(s.startswith("data:image/gif;base64,") for s in page.images)
    wrong = sum(i["data-wrong"] == "true" for i in page.items)
    assert f"wrong matches only ({wrong})" in page.text
    assert "failed episodes only (1)" in page.text


def test_the_command_offered_for_an_undrawn_wrong_problem_draws_it(cli, toy_runs, toy_plugins, tmp_path):
    random_run = _copy(toy_runs[0], tmp_path)
    code, _, err = cli("report", str(random_run), "--html", "--out", str(tmp_path / "rep"))
    assert code == 0, err
    html = (tmp_path / "rep" / "report.html").read_text()
    undrawn = [i["data-id"] for i in parse_page(html).items if "undrawn" in i["class"]]
    assert undrawn, "the random run has wrong problems beyond the drawn ones"
    hint = html.split("nothing else is recomputed): <code>", 1)[1].split("</code>", 1)[0]
    import html as html_module

    words = shlex.split(html_module.unescape(hint))
    assert words[:2] == ["objm", "run"] and words[-1] == f"plot_problem={undrawn[0]}"
    assert f"hydra.run.dir={random_run}" in words
    code, _, err = cli(*words[1:])
    assert code == 0, err
    assert (random_run / "plots" / f"match_{undrawn[0].replace(':', '_')}.png").exists()
    cli("report", str(random_run), "--html", "--out", str(tmp_path / "rep"))
    after = parse_page((tmp_path / "rep" / "report.html").read_text())
    drawn = next(i for i in after.items if i["data-id"] == undrawn[0])
    assert "undrawn" not in drawn["class"] and drawn["data-wrong"] == "true"


def test_text_is_escaped_and_html_is_off_by_default(cli, tmp_path):
    runs = tmp_path / "runs"
    fake_run(runs, "a", matcher="<script>alert(1)</script>&co", correct=1, valid=4, weights="random")
    fake_run(runs, "b", matcher="colour_hist", n_way=20, correct=2, valid=4)
    code, _, err = cli("report", str(runs), "--out", str(tmp_path / "plain"))
    assert code == 0, err
    assert not (tmp_path / "plain" / "report.html").exists()
    code, _, err = cli("report", str(runs), "--html", "--no-plots", "--out", str(tmp_path / "rep"))
    assert code == 0, err
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "<script>alert" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;&amp;co" in html
    page = parse_page(html)
    assert "<script>alert(1)</script>&co" in page.row_names  # the name itself, read back unescaped
    assert_table_is_the_report(page, tmp_path / "rep")  # missing cells ("—"), the random-weights mark "*"
    assert "random weights" in page.text and page.images == []  # --no-plots; fake runs drew nothing


def test_pictures_over_the_embedding_budget_are_copied_beside_the_page(toy_runs, tmp_path):
    from objm.reports.collect import collect
    from objm.reports.html import ASSETS_DIR, write_html
    from objm.reports.table import build_table

    random_run = toy_runs[0]
    runs, skipped, notes = collect([random_run])
    table = build_table(runs, skipped=skipped, notes=notes)
    written = write_html(table, runs, tmp_path / "rep", embed_limit=0)
    page = parse_page(written[0].read_text())
    assert len(page.images) == 4 and all(s.startswith(f"{ASSETS_DIR}/") for s in page.images)
    assert sorted(p.name for p in written[1:]) == sorted(Path(s).name for s in page.images)
    originals = {p.read_bytes() for p in (random_run / "plots").iterdir()}
    assert {(tmp_path / "rep" / s).read_bytes() for s in page.images} == originals
    assert external_references(page) == []
    assert "4 picture(s) over the page's embedding budget" in page.text
