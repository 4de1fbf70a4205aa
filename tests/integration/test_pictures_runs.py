"""Pictures of real runs: the random-weights mark on a run's plots, the deterioration plot over
mixed runs, the overview's goal marks and the captioned rollout (PNG and GIF files read back)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import read_png
from run_fixture import fake_run
from tiny_models import TINY_CLIP_OVERRIDES

RED = np.array([0xD7, 0x30, 0x27])  # objm.reports.plots.WRONG: the random-weights label, wrong matches
GREEN = np.array([0x1A, 0x98, 0x50])


def _count(pixels: np.ndarray, colour: np.ndarray, tol: int = 30) -> int:
    return int((np.abs(pixels - colour).max(axis=-1) <= tol).sum())


def _label_corner(pixels: np.ndarray) -> np.ndarray:
    """The top-right corner where the random-weights label goes (its 30 top rows, right 40 %)."""
    h, w = pixels.shape[:2]
    return pixels[:30, int(w * 0.6):]


# --- runs and reports ---------------------------------------------------------------------------


def _mixed_runs(root):
    for i, d in enumerate(["easy", "hard"]):
        fake_run(root, f"apc{i}", dataset="apc", setting=d, matcher="colour_hist", correct=9 - 4 * i, valid=10)
        for n_way in (4, 8):  # two sizes of one setting: two panels, never one with repeated ticks
            fake_run(root, f"sim{n_way}{i}", dataset="sim", setting=f"same_instance/{d}", n_way=n_way,
                     matcher="colour_hist", correct=10 - i - n_way // 4, valid=10)
        fake_run(root, f"rw{i}", dataset="sim", setting=f"same_instance/{d}", n_way=8, matcher="alexnet_s",
                 correct=5, valid=10, weights="random")
    fake_run(root, "l8", dataset="lvis", n_way=8, matcher="colour_hist", correct=2, valid=10)
    fake_run(root, "l20", dataset="lvis", n_way=20, matcher="colour_hist", correct=1, valid=10)
    for setting, correct in (("same_instance", 7), ("cross_instance", 3)):
        fake_run(root, f"r_{setting}", command="rearrange", dataset="sim", setting=setting, n_way=4,
                 matcher="colour_hist", correct=correct, valid=10)


def test_deterioration_panels_compare_like_with_like(tmp_path):
    from objm.reports.collect import collect
    from objm.reports.table import build_table, curve_groups

    _mixed_runs(tmp_path / "runs")
    runs, skipped, _ = collect([tmp_path / "runs"])
    assert not skipped
    groups = {g.title: g for g in curve_groups(build_table(runs))}
    assert list(groups) == ["apc", "lvis", "sim same_instance 4-way", "sim same_instance 8-way", "rearrange sim"]
    apc = groups["apc"]
    assert (apc.x_labels, apc.ours, apc.paper) == (["easy", "hard"], {"colour_hist": [90.0, 50.0]},
                                                   {"colour_hist": [89.4, 48.0]})
    assert apc.paper_source == "Table I, APC Easy/Hard" and apc.note == ""
    assert (groups["lvis"].x_labels, groups["lvis"].paper) == (["8-way", "20-way"], {"colour_hist": [20.3, 9.8]})
    for title in ("sim same_instance 4-way", "sim same_instance 8-way"):
        sim = groups[title]
        assert sim.x_labels == ["easy", "hard"] and sim.paper == {}  # no real-robot Table III line here
        assert sim.note == "no paper line: Table III is the real robot, not these simulated difficulties"
    assert groups["sim same_instance 8-way"].ours == {"colour_hist": [80.0, 70.0], "alexnet_s": [50.0, 50.0]}
    assert groups["sim same_instance 8-way"].random_weights == ["alexnet_s"]
    assert groups["sim same_instance 4-way"].random_weights == []
    robot = groups["rearrange sim"]  # the robot experiment beside the paper's robot table
    assert (robot.x_labels, robot.ours, robot.paper) == (["same-instance", "cross-instance"],
                                                         {"colour_hist": [70.0, 30.0]}, {"colour_hist": [69.6, 13.7]})
    assert robot.paper_source == "Table III (real robot), same-instance/cross-instance"


def test_report_over_mixed_runs_marks_the_random_weights_curve(cli, tmp_path):
    _mixed_runs(tmp_path / "runs")
    code, _, err = cli("report", str(tmp_path / "runs"), "--out", str(tmp_path / "rep"))
    assert code == 0, err
    pixels = read_png(tmp_path / "rep" / "accuracy_vs_setting.png")
    assert _count(_label_corner(pixels), RED) > 200
    fake = tmp_path / "plain"
    fake_run(fake, "a", dataset="apc", setting="easy", matcher="colour_hist", correct=9, valid=10)
    assert cli("report", str(fake), "--out", str(tmp_path / "rep2"))[0] == 0
    assert _count(_label_corner(read_png(tmp_path / "rep2" / "accuracy_vs_setting.png")), RED) == 0


@pytest.mark.slow
def test_a_random_weights_run_marks_its_match_and_similarity_plots(cli, toy_plugins, tiny_clip, tmp_path):
    args = ["run", "dataset=toy", "n_way=3", "n_problems=2"]
    code, _, err = cli(*args, "matcher=clip_semfeat", *TINY_CLIP_OVERRIDES, f"hydra.run.dir={tmp_path / 'rw'}")
    assert code == 0, err
    assert json.loads((tmp_path / "rw" / "results.json").read_text())["weights"] == "random"
    code, _, err = cli(*args, "matcher=colour_hist", f"hydra.run.dir={tmp_path / 'plain'}")
    assert code == 0, err
    for name in ("match_toy_00000.png", "similarity_toy_00000.png"):
        assert _count(_label_corner(read_png(tmp_path / "rw" / "plots" / name)), RED) > 200, name
        assert _count(_label_corner(read_png(tmp_path / "plain" / "plots" / name)), RED) == 0, name


# --- rearrangement pictures ---------------------------------------------------------------------


def test_overview_marks_each_goal_on_the_final_panel(tmp_path):
    from objm_robots.pictures import GoalMark, save_overview

    img = np.full((120, 160, 3), 235, np.uint8)
    marks = [GoalMark("mug", (40.0, 30.0), (40.0, 30.5), 0.4, True),
             GoalMark("bowl", (120.0, 90.0), (60.0, 80.0), 12.5, False)]
    plain = read_png(save_overview(tmp_path / "plain.png", img, img, img, "episode 0"))
    marked = read_png(save_overview(tmp_path / "marked.png", img, img, img, "episode 0", marks=marks, success_cm=3.0))
    w = marked.shape[1]
    final, others = marked[:, 2 * w // 3:], marked[:, : 2 * w // 3]
    assert _count(final, GREEN) > 30 and _count(final, RED) > 30  # the in-place goal and the missed one
    assert _count(others, GREEN) == 0 and _count(others, RED) == 0  # goal and initial panels unmarked
    assert _count(plain, RED) == 0 and _count(plain, GREEN) == 0
    tagged = read_png(save_overview(tmp_path / "rw.png", img, img, img, "episode 0", random_weights=True))
    assert _count(_label_corner(tagged), RED) > 200


def test_rollout_gif_carries_captions_and_keeps_its_size(tmp_path):
    from PIL import Image, ImageSequence

    from objm_robots.pictures import save_rollout

    frames = []
    for k in range(6):  # flat colours: the GIF's palette holds them exactly
        f = np.full((240, 320, 3), (90, 140, 200), np.uint8)
        f[100:140, 40 * k:40 * k + 40] = (250, 220, 30)
        frames.append(f)
    captions = [[f"step {96 * (k + 1)} · carry", "moving: mug -> goal of mug"] for k in range(6)]
    path = save_rollout(tmp_path / "rollout.gif", frames, fps=2.5, captions=captions, random_weights=True)
    with Image.open(path) as gif:
        decoded = [np.asarray(f.convert("RGB")).astype(int) for f in ImageSequence.Iterator(gif)]
        assert gif.size == (320, 240) and len(decoded) == 6
    for raw, out in zip(frames, decoded):
        diff = np.abs(out - raw).max(axis=-1) > 12
        rows = np.nonzero(diff.any(axis=1))[0]
        assert rows.min() == 0 and rows.max() < 30  # the caption band along the top, nothing below it
        assert _count(out[:30, 200:], RED) > 100  # the random-weights tag in the corner
    assert (np.abs(decoded[0][:30, :150] - decoded[3][:30, :150]).max(axis=-1) > 60).any()  # "step 96" ≠ "step 384"


@pytest.mark.slow
def test_rearrange_pictures_mark_goals_and_caption_the_rollout(cli, tmp_path):
    """One PyBullet episode with small images: the overview's goal marks, the captioned video."""
    from PIL import Image, ImageSequence

    code, _, err = cli("rearrange", "scene.n_objects=2", "episodes=1", "record=true", "robot.image_size=[240,180]",
                       "robot.shadows=false", "robot.video_size=[320,240]", "robot.video_every=192",
                       f"hydra.run.dir={tmp_path}")
    assert code == 0, err
    record = json.loads((tmp_path / "episodes.jsonl").read_text().splitlines()[0])
    assert record["events"] and all(e["steps"][0] < e["steps"][1] <= record["steps"] for e in record["events"])
    overview = read_png(tmp_path / "episode_000" / "overview.png")
    final = overview[:, 2 * overview.shape[1] // 3:]
    assert _count(final, GREEN) > 30  # ground-truth matching puts both objects back: green goal marks
    with Image.open(tmp_path / "episode_000" / "rollout.gif") as gif:
        assert gif.size == (320, 240) and gif.n_frames == record["steps"] // 192
        frames = [np.asarray(f.convert("RGB")).astype(int) for f in ImageSequence.Iterator(gif)]
    band = np.stack([f[:12].mean(axis=(0, 1)) for f in frames])
    below = np.stack([f[40:60].mean(axis=(0, 1)) for f in frames])
    assert (band.mean(axis=1) < below.mean(axis=1)).all()  # every frame's darkened caption band
