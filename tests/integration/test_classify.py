"""objm classify: top-1/top-5 per class and overall beside random guessing, the run directory, resuming, report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import read_jsonl
from objm.commands.classify import random_guess, rank_predictions, summarise
from tiny_models import TINY_CLIP_OVERRIDES

TINY = TINY_CLIP_OVERRIDES
TOY_CLASSES = ["blue", "cyan", "green", "grey", "magenta", "orange", "red", "yellow"]



def test_ranks_break_ties_like_argmax_and_random_guess_is_one_over_k():
    scores = np.array([[0.1, 0.9, 0.9, 0.2], [0.5, 0.4, 0.3, 0.2]])
    top, rank = rank_predictions(scores, [2, 3], k=3)
    assert top.tolist() == [[1, 2, 3], [0, 1, 2]] and rank.tolist() == [2, 4]
    assert random_guess(39) == pytest.approx((0.0256, 0.1282), abs=1e-4)  # Table II's 2.6 / 12.8
    assert random_guess(3) == (1 / 3, 1.0)


def test_summary_counts_per_class_and_confusion():
    records = [{"label": "a", "rank": 1, "predictions": [{"label": "a"}]},
               {"label": "a", "rank": 2, "predictions": [{"label": "b"}]},
               {"label": "b", "rank": 7, "predictions": [{"label": "a"}]}]
    m = summarise(records, ["a", "b", "c"])
    assert (m["top1"], m["top5"], m["n_crops"]) == (1 / 3, 2 / 3, 3)
    assert m["per_class"]["a"] == {"n": 2, "top1": 0.5, "top5": 1.0}
    assert m["per_class"]["c"] == {"n": 0, "top1": None, "top5": None}
    assert m["confusion"] == {"classes": ["a", "b", "c"], "matrix": [[1, 1, 0], [1, 0, 0], [0, 0, 0]]}


@pytest.mark.slow
def test_classify_writes_a_run_directory_whose_numbers_the_predictions_reproduce(cli, toy_plugins, tiny_clip,
                                                                                 tmp_path):
    run = tmp_path / "run"
    args = ["classify", "dataset=toy", "n_problems=3", "prompts=ensemble", *TINY, f"hydra.run.dir={run}"]
    code, out, err = cli(*args)
    assert code == 0, err
    results = json.loads((run / "results.json").read_text())
    preds = read_jsonl(run / "predictions.jsonl")
    m = results["metrics"]
    # Top-1 / top-5 recomputed here from the predictions, independently of objm's summary.
    assert len(preds) == m["n_crops"] == 3 * 16 and len({p["key"] for p in preds}) == len(preds)
    top1 = np.mean([p["predictions"][0]["label"] == p["label"] for p in preds])
    top5 = np.mean([p["label"] in [q["label"] for q in p["predictions"][:5]] for p in preds])
    assert m["top1"] == pytest.approx(top1) and m["top5"] == pytest.approx(top5)
    assert all(len(p["predictions"]) == 5 and p["predictions"][0]["score"] >= p["predictions"][-1]["score"]
               for p in preds)
    assert (m["random_top1"], m["random_top5"]) == (1 / 8, 5 / 8)
    for label in TOY_CLASSES:
        mine = [p for p in preds if p["label"] == label]
        assert m["per_class"][label]["n"] == len(mine)
        if mine:
            assert m["per_class"][label]["top1"] == pytest.approx(
                np.mean([p["predictions"][0]["label"] == label for p in mine]))
    matrix = np.array(results["confusion"]["matrix"])
    assert results["confusion"]["classes"] == TOY_CLASSES and matrix.sum() == len(preds)
    assert np.trace(matrix) == m["correct_top1"]
    assert results["command"] == "classify" and results["prompts"] == "ensemble"
    assert results["choices"]["prompts"] == "ensemble" and results["weights"] == "random"
    assert len(results["example_prompts"]["blue"]) == 4  # the paper's four templates × the name
    assert (run / "config.yaml").exists() and (run / "overrides.yaml").exists()
    assert (run / "plots" / "confusion.png").stat().st_size > 1000
    # Printed: the prompts row, the random-guess row beside it, and where results.json is.
    assert "random guess" in out and "12.5%" in out and "62.5%" in out
    assert f"results: {run}/results.json" in out and "random weights" in out

    # Rerun into the same directory: resumed, nothing classified again, the same numbers.
    code, _, err = cli(*args)
    assert code == 0, err
    again = json.loads((run / "results.json").read_text())
    assert again["crops_classified"] == 0 and again["crops_reused"] == len(preds)
    assert again["metrics"] == m
    # Another prompt set is another config: not mixed into this directory.
    code, _, err = cli(*[a if a != "prompts=ensemble" else "prompts=template" for a in args])
    assert code == 2 and "holds a run with a different config" in err


@pytest.mark.slow
def test_a_resumed_run_classifies_only_the_missing_crops(cli, toy_plugins, tiny_clip, tmp_path):
    run = tmp_path / "run"
    args = ["classify", "dataset=toy", "n_problems=2", *TINY, f"hydra.run.dir={run}", "plots=false"]
    assert cli(*args)[0] == 0
    full = json.loads((run / "results.json").read_text())
    lines = (run / "predictions.jsonl").read_text().splitlines()
    (run / "predictions.jsonl").write_text("\n".join(lines[:10]) + "\n" + lines[10][:15])  # killed mid-write
    (run / "results.json").unlink()
    assert cli(*args)[0] == 0
    resumed = json.loads((run / "results.json").read_text())
    assert resumed["crops_reused"] == 10 and resumed["crops_classified"] == len(lines) - 10
    assert resumed["metrics"] == full["metrics"]
    assert not (run / "plots").exists()


@pytest.mark.slow
def test_classify_a_folder_of_crops_per_class(cli, tiny_clip, tmp_path):
    import cv2

    root = tmp_path / "crops"
    for label, colour in (("mug", (0, 0, 200)), ("bowl", (200, 0, 0))):
        (root / label).mkdir(parents=True)
        for i in range(2):
            cv2.imwrite(str(root / label / f"{i}.png"), np.full((24, 24, 3), colour, np.uint8))
    cv2.imwrite(str(root / "mug" / "0.mask.png"), np.pad(np.full((12, 12), 255, np.uint8), 6))  # a mask, not a crop
    rgba = np.zeros((24, 24, 4), np.uint8)
    rgba[4:20, 4:20] = (0, 200, 0, 255)
    cv2.imwrite(str(root / "bowl" / "2.png"), rgba)  # alpha = mask
    code, out, err = cli("classify", *TINY, f"crops={root}", f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 0, err
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["classes"] == ["bowl", "mug"] and results["n_crops"] == 5
    assert results["crop_source"] == f"folder:{root.resolve()}"
    assert (results["metrics"]["random_top1"], results["metrics"]["random_top5"]) == (0.5, 1.0)
    keys = {p["key"] for p in read_jsonl(tmp_path / "run" / "predictions.jsonl")}
    assert keys == {"crops:bowl/0.png", "crops:bowl/1.png", "crops:bowl/2.png", "crops:mug/0.png", "crops:mug/1.png"}
    from objm.embedding.crops import folder_crops

    crops = {c.key: c for c in folder_crops(root).crops(set())}
    assert crops["crops:mug/0.png"].mask.sum() == 144 and crops["crops:mug/1.png"].mask.all()
    assert crops["crops:bowl/2.png"].mask.sum() == 256
    code, _, err = cli("classify", *TINY, f"crops={tmp_path / 'none'}", f"hydra.run.dir={tmp_path / 'x'}")
    assert code == 1 and "crop folder" in err and "does not exist" in err


def test_classify_needs_a_semantic_matcher(cli, toy_plugins, tmp_path):
    code, _, err = cli("classify", "dataset=toy", "matcher=colour_hist", f"hydra.run.dir={tmp_path / 'run'}")
    assert code == 2 and "matcher=colour_hist has no text side" in err and err.count("\n") == 1
    assert not (tmp_path / "run" / "config.yaml").exists()


@pytest.mark.slow
def test_a_prompt_sweep_then_report_tabulates_each_prompt_set_without_table_ii_off_apc(cli, toy_plugins, tiny_clip, tmp_path):
    sweep = tmp_path / "sweep"
    code, out, err = cli("classify", "-m", "prompts=template,ensemble", "dataset=toy", "n_problems=1", *TINY,
                         "plots=false", f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    assert "objm classify sweep: 2 job(s)" in out
    code, out, err = cli("report", str(sweep), "--out", str(tmp_path / "rep"))
    assert code == 0, err
    cells = {(c["row"], c["column"]): c for c in json.loads((tmp_path / "rep" / "report.json").read_text())["cells"]}
    # Table II is zero-shot classification of APC crops: toy crops get no paper figure beside them
    # (like with like); on APC the same rows get Table II's (tests/unit/test_report_sort.py).
    assert cells[("template", "classify toy top1")]["paper_percent"] is None
    assert cells[("ensemble", "classify toy top1")]["paper_percent"] is None
    assert cells[("ensemble", "classify toy top5")]["value"] is not None
    # The random-guess baseline is not reported as a result column.
    assert not any(column.endswith(("random_top1", "random_top5")) for _, column in cells)
    assert (tmp_path / "rep" / "confusion_ensemble_classify_toy.png").exists()


def test_a_dataset_that_lists_its_crops_is_not_walked_problem_by_problem():
    from objm.embedding.crops import dataset_crops
    from tiny_models import make_crop

    class Listed:
        classes = ["red", "green"]

        def labelled_crops(self, seed):
            yield make_crop("red", "r/0")
            yield make_crop("green", "g/0")
            yield make_crop("red", "r/0")  # a repeat: once only
            yield make_crop("blue", "b/0")  # not one of the classes: left out, counted

        def problems(self, seed):  # pragma: no cover - must not be called
            raise AssertionError("walked the problems")

    source = dataset_crops(Listed(), 0, "listed")
    assert [c.key for c in source.crops({"g/0"})] == ["r/0"]
    assert source.stats["unknown_label"] == 1


@pytest.mark.slow
def test_every_semantic_matcher_classifies_with_the_configured_prompt_file(cli, tiny_clip, tmp_path):
    import cv2

    root = tmp_path / "crops"
    for label in ("mug", "teddy_bear"):
        (root / label).mkdir(parents=True)
        cv2.imwrite(str(root / label / "0.png"), np.full((24, 24, 3), 90, np.uint8))
    prompts = tmp_path / "p.yaml"
    prompts.write_text("templates: ['a photo of {}']\nlabels:\n  mug: [a white mug, a cup]\n  teddy_bear: [a bear]\n")
    for matcher in ("clip_semfeat", "clip_discrete"):
        run = tmp_path / matcher
        code, _, err = cli("classify", f"matcher={matcher}", *TINY, f"crops={root}", "prompts=file",
                           f"prompts.path={prompts}", f"hydra.run.dir={run}")
        assert code == 0, err
        results = json.loads((run / "results.json").read_text())
        assert results["matcher"] == matcher and results["prompts"] == "file"
        assert results["example_prompts"] == {"mug": ["a photo of a white mug", "a photo of a cup"]}
