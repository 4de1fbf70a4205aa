"""objm report --html in a real browser: the system's headless Chromium renders the page.

Real runs (a toy matcher run with wrong matches, a one-episode rearrangement with its rollout
GIF), ``objm report --html`` in a subprocess, then Chromium: the DOM read back holds the
table exactly as report.json, every picture decoded, no network reference; ``#wrong`` filters
the galleries; a screenshot is a real PNG. Skipped, with the reason, where no Chromium exists
(``.ci/run`` installs one from the system's packages).
"""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from conftest import FAKES, read_jsonl, run_objm
from report_page import assert_table_is_the_report, external_references, find_chromium, parse_page, run_items

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes

CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium on PATH (chromium, chromium-browser, google-chrome): install the system's "
    "package, e.g. `sudo apt-get install chromium` (Debian) or `chromium-browser` (Ubuntu); .ci/run does")
WINDOW = (1280, 2000)


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Two real runs and their ``objm report --html`` (run once for the module)."""
    root = tmp_path_factory.mktemp("html-report")
    toy = {"PYTHONPATH": os.pathsep.join(p for p in (str(FAKES / "toy_plugins"), os.environ.get("PYTHONPATH")) if p)}
    runs = {"random": root / "random", "rearrange": root / "rearrange"}
    res = run_objm("run", "dataset=toy", "matcher=random", "n_way=4", "n_problems=6", "plot_problems=3",
                   f"hydra.run.dir={runs['random']}", env=toy)
    assert res.returncode == 0, res.stderr
    res = run_objm("rearrange", "matcher=colour_hist", "scene.n_objects=2", "episodes=1", "record=true",
                   "robot.image_size=[240,180]", "robot.shadows=false", "robot.video_size=[96,72]",
                   "robot.video_every=96", f"hydra.run.dir={runs['rearrange']}")
    assert res.returncode == 0, res.stderr
    out = root / "report"
    res = run_objm("report", *map(str, runs.values()), "--html", "--out", str(out), env=toy)
    assert res.returncode == 0, res.stderr
    assert f"{out}/report.html" in res.stdout
    return {"out": out, "page": out / "report.html", "runs": runs, "profile": root / "chromium-profile"}


def _chromium(report: dict, *args: str, fragment: str = "") -> subprocess.CompletedProcess[str]:
    """Headless Chromium on the page (JavaScript runs; virtual time lets the load event fire first)."""
    base = [CHROMIUM, "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run", "--no-default-browser-check",
            f"--user-data-dir={report['profile']}", "--virtual-time-budget=10000", *args,
            report["page"].as_uri() + fragment]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        base.insert(1, "--no-sandbox")  # Chromium's sandbox refuses to run as root (containers, CI)
    for headless in ("--headless=new", "--headless"):  # older Chromium knows only the old headless mode
        res = subprocess.run([base[0], headless, *base[1:]], capture_output=True, text=True, timeout=180)
        if res.returncode == 0 and (res.stdout.strip() or "--dump-dom" not in args):
            return res
    raise AssertionError(f"chromium failed ({res.returncode}): {res.stderr[-2000:]}")


def _dom(report: dict, fragment: str = "") -> str:
    return _chromium(report, "--dump-dom", fragment=fragment).stdout


@needs_chromium
def test_chromium_renders_the_table_of_report_json_and_decodes_every_picture(report):
    page = parse_page(_dom(report))
    assert page.body.get("data-filter") == ""  # the script ran (it sets it), unfiltered
    assert_table_is_the_report(page, report["out"])
    assert external_references(page) == []
    images = int(page.body["data-images"])
    assert images == len(page.images) >= 1 + 2 * 3 + 3  # plot; 3 problems × 2; overview, matches, rollout
    assert page.body["data-images-decoded"] == str(images)  # every embedded PNG/GIF decoded in the browser
    assert all(s.startswith("data:image/") for s in page.images)
    assert sum(s.startswith("data:image/gif;base64,") for s in page.images) == 1  # the rollout
    assert page.by_id["filter-status"] == f"showing {len(page.items)} of {len(page.items)}"


@needs_chromium
def test_the_wrong_only_filter_hides_the_right_ones_in_the_browser(report):
    page = parse_page(_dom(report, "#wrong"))
    assert page.body["data-filter"] == "wrong"
    items = run_items(page, report["runs"]["random"])
    for rec in read_jsonl(report["runs"]["random"] / "problems.jsonl"):
        item = items.get(("problem", rec["id"]))
        if rec["correct"] < rec["valid"]:
            assert item is not None and "hidden" not in item, rec["id"]  # drawn or listed, always shown
        elif item is not None:
            assert "hidden" in item, rec["id"]
    (episode,) = read_jsonl(report["runs"]["rearrange"] / "episodes.jsonl")
    item = run_items(page, report["runs"]["rearrange"])[("episode", "episode 0")]
    wrong = episode["matching"]["correct"] < episode["matching"]["valid"]
    assert item["data-wrong"] == json.dumps(wrong) and ("hidden" in item) == (not wrong)
    shown = sum("hidden" not in i for i in page.items)
    assert shown == sum(i["data-wrong"] == "true" for i in page.items) >= 1
    assert page.by_id["filter-status"] == f"showing {shown} of {len(page.items)}"


@needs_chromium
def test_a_screenshot_of_the_page_is_a_real_png(report, tmp_path):
    from PIL import Image

    shot = tmp_path / "report.png"
    _chromium(report, f"--screenshot={shot}", f"--window-size={WINDOW[0]},{WINDOW[1]}")
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    with Image.open(shot) as img:
        assert img.format == "PNG" and img.size == WINDOW
        pixels = np.asarray(img.convert("RGB"))
    assert pixels.std() > 10 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100  # text, table and pictures
