"""``objm rearrange`` end to end: rollouts that succeed, the run directory, resuming, videos,
a perception-only run that fails gracefully, and the Table III preset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import read_jsonl
from objm.config.compose import compose

pytestmark = pytest.mark.slow  # subprocesses, installs, launchers or PyBullet episodes

# Small, shadow-free images keep the tests fast; the physics is the same as at full size.
FAST = ["robot.image_size=[240,180]", "robot.shadows=false"]
GT_RUN = ["matcher=ground_truth", "segmenter=sim_ground_truth", "scene.n_objects=3", "episodes=5", "seed=0", *FAST]


def _main(*args: str) -> int:
    from objm.cli import main

    return main(list(args))


@pytest.fixture(scope="module")
def gt_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five 3-object episodes with ground-truth segmentation and matching (run once)."""
    out = tmp_path_factory.mktemp("rearrange") / "gt"
    assert _main("rearrange", *GT_RUN, f"hydra.run.dir={out}") == 0
    return out


def test_ground_truth_rollouts_put_objects_within_3_cm(gt_run):
    results = json.loads((gt_run / "results.json").read_text())
    m = results["metrics"]
    assert results["episodes"] == 5 and m["objects"] == 15
    assert m["accuracy"] == 1.0 and m["correct"] == m["valid"] == 15
    assert m["object_success"] >= 0.9, results["failures"]
    errors = [o["error_cm"] for e in results["per_episode"] for o in e["objects"]]
    assert sum(e <= 3.0 for e in errors) >= 0.9 * len(errors)
    assert all(o["success"] == (o["error_cm"] <= 3.0) for e in results["per_episode"] for o in e["objects"])
    assert results["success_cm"] == 3.0 and results["setting"] == "same_instance"
    assert results["steps"] > 0 and results["grasp_attempts"] >= results["moves"] - results["grasp_failures"]
    assert set(results["timings_s"]) >= {"physics", "rendering", "perception", "matching", "planning", "total"}
    assert results["matcher"] == "ground_truth" and results["robot"] == "pybullet_panda"


def test_run_directory_holds_episodes_and_pictures(gt_run):
    from PIL import Image

    assert {"config.yaml", "overrides.yaml", "results.json", "episodes.jsonl"} <= {p.name for p in gt_run.iterdir()}
    records = read_jsonl(gt_run / "episodes.jsonl")
    assert [r["episode"] for r in records] == [0, 1, 2, 3, 4]
    for r in records:
        # Same-instance: the current scene holds the goal's own objects, in other poses.
        assert r["current_instances"] == r["goal_instances"] and len(set(r["labels"])) == 3
        assert all(set(o) >= {"label", "error_cm", "success", "attempts", "failure"} for o in r["objects"])
        folder = gt_run / f"episode_{r['episode']:03d}"
        overview = Image.open(folder / "overview.png")
        assert overview.width > 2.5 * overview.height  # goal | initial | final
        assert Image.open(folder / "matches.png").size[0] > 0
        assert not (folder / "rollout.gif").exists()  # only with record=true


def test_episodes_are_deterministic_by_seed_and_index(gt_run):
    from objm_plugins.assigners import HungarianAssigner
    from objm_plugins.matchers.ground_truth import GroundTruthMatcher
    from objm_plugins.segmenters.sim_ground_truth import SimGroundTruthSegmenter
    from objm_robots.episode import run_episode
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    first = read_jsonl(gt_run / "episodes.jsonl")[1]
    env = PandaEnv(image_size=(240, 180), shadows=False)
    again, _ = run_episode(env, RearrangeTask(n_objects=3), SimGroundTruthSegmenter(), GroundTruthMatcher(),
                           HungarianAssigner(), seed=0, index=1)
    env.close()
    for key in ("labels", "goal_instances", "objects", "steps", "events", "matching"):
        assert again[key] == first[key], key


def test_rerun_into_the_same_directory_resumes(gt_run, cli):
    before = (gt_run / "episodes.jsonl").read_text()
    code, out, err = cli("rearrange", *GT_RUN, f"hydra.run.dir={gt_run}")
    assert code == 0, err
    assert f"{gt_run}/results.json" in out.replace("\n", "")
    assert "objects in place" in out and "matching accuracy" in out
    results = json.loads((gt_run / "results.json").read_text())
    assert results["episodes_reused"] == 5
    assert (gt_run / "episodes.jsonl").read_text() == before


def test_another_config_in_the_same_directory_is_refused(gt_run, cli):
    code, _, err = cli("rearrange", *GT_RUN, "scene.n_objects=4", f"hydra.run.dir={gt_run}")
    assert code == 2
    assert "different config" in err and "scene.n_objects" in err and "Traceback" not in err


def test_record_writes_a_rollout_video(tmp_path, cli):
    from PIL import Image

    code, _, err = cli("rearrange", "scene.n_objects=2", "episodes=1", "record=true", "pictures=false", *FAST,
                       "robot.video_size=[96,72]", "robot.video_every=96", f"hydra.run.dir={tmp_path}")
    assert code == 0, err
    gif = Image.open(tmp_path / "episode_000" / "rollout.gif")
    assert gif.n_frames > 5 and gif.size == (96, 72)
    assert not (tmp_path / "episode_000" / "overview.png").exists()


def test_mp4_rollouts_are_written_too(tmp_path):
    from objm_robots.pictures import save_rollout

    frames = [np.full((48, 64, 3), i * 20, np.uint8) for i in range(8)]
    path = save_rollout(tmp_path / "rollout.mp4", frames, fps=5)
    assert path is not None and path.stat().st_size > 0


def test_cross_instance_colour_hist_with_depth_segmentation_runs_to_the_end(tmp_path, cli):
    code, out, err = cli("rearrange", "matcher=colour_hist", "segmenter=depth_tabletop",
                         "scene.setting=cross_instance", "scene.n_objects=3", "episodes=1", *FAST,
                         f"hydra.run.dir={tmp_path}")
    assert code == 0, err
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["setting"] == "cross_instance" and results["segmenter"] == "depth_tabletop"
    (record,) = read_jsonl(tmp_path / "episodes.jsonl")
    # Twins: the same classes as the goal, but other instances.
    assert all(g != c for g, c in zip(record["goal_instances"], record["current_instances"]))
    assert record["segments"]["current"] >= 1
    out_of_place = [o for o in record["objects"] if not o["success"]]
    assert all(o["failure"] for o in out_of_place)  # every failure says why
    if out_of_place:
        assert "what failed" in out
    assert results["paper"] == {"row": "ColourHist", "accuracy": 13.7}


def test_bad_scene_settings_are_one_line_errors(tmp_path, cli):
    code, _, err = cli("rearrange", "scene.setting=sideways", f"hydra.run.dir={tmp_path}")
    assert code == 2 and "scene.setting='sideways'" in err and "Traceback" not in err
    code, _, err = cli("rearrange", "+scene.colour=red", f"hydra.run.dir={tmp_path}")
    assert code == 2 and "unknown scene setting" in err
    code, _, err = cli("rearrange", "robot.grasp=ggcnn", f"hydra.run.dir={tmp_path}")
    assert code == 2 and "robot.ggcnn_weights=PATH" in err and "Traceback" not in err
    assert not (tmp_path / "episodes.jsonl").exists()  # failed before any work


def test_table3_preset_is_the_papers_protocol():
    cfg = compose("rearrange", ["experiment=table3_sim"], with_hydra=True)
    assert cfg.episodes == 60 and cfg.scene.rearrangements_per_goal == 3
    assert list(cfg.scene.n_objects) == [2, 10]
    assert cfg.hydra.sweeper.params["scene.setting"] == "same_instance,cross_instance"


def test_table3_lays_runs_beside_the_paper():
    from objm_robots.table3 import paper_row, table3

    assert paper_row("clip_semfeat", {"labels": "present"}, "cross_instance") == \
        {"row": "CLIP-SemFeat-N", "accuracy": 74.2}
    assert paper_row("clip_semfeat", {"labels": "all"}, "cross_instance") is None  # -K is not in Table III
    assert paper_row("ground_truth", {}, "same_instance") is None

    def result(matcher, setting, acc, ok):
        return {"matcher": matcher, "choices": {"matcher": matcher}, "setting": setting, "matcher_config": {},
                "metrics": {"accuracy": acc, "object_success": ok, "episode_success": ok / 2}}

    header, rows = table3([result("colour_hist", "same_instance", 0.7, 0.6),
                           result("colour_hist", "cross_instance", 0.1, 0.05),
                           result("ground_truth", "same_instance", 1.0, 1.0)])
    assert header[:2] == ["matcher", "paper row"] and len(rows) == 2
    colour = rows[0]
    assert colour[:2] == ["colour_hist", "ColourHist"]
    assert colour[2:4] == ["70.0%", "69.6%"] and colour[6:8] == ["10.0%", "13.7%"]
    assert rows[1][0] == "ground_truth" and rows[1][6:] == ["-", "-", "-", "-"]
