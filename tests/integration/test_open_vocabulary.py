"""Labels without an oracle and fused matching through the commands (issue 15): ``objm run`` with
``matcher.labels=vocabulary|auto`` and ``matcher=fused``, ``objm classify`` against a vocabulary,
and the weight sweep that ``objm report`` tabulates — tiny random CLIP, the toy dataset, in-process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import read_jsonl
from objm.method.vocabulary import read_vocabulary
from tiny_models import TINY_CLIP, TINY_CLIP_OVERRIDES

pytestmark = pytest.mark.usefixtures("isolated_caches")

TINY = TINY_CLIP_OVERRIDES
# The toy classes (colours), "red" and "grey" under other names, and a few that are not there.
VOCAB = "crimson, red\nblue\ngreen\ngray, grey\ncyan\nmagenta\norange\nyellow\nmug\nteddy_bear\nbanana\n"
TOY = ["dataset=toy", "n_way=3", "n_problems=3"]
FUSED_TINY = [f"matcher.part_args.{p}.{k}={v}" for p in ("clip_visual", "clip_semfeat")
              for k, v in (("model", TINY_CLIP), ("pretrained", "null"))] + ["matcher.allow_random_weights=true",
                                                                              "device=cpu"]


@pytest.fixture
def vocab(tmp_path):
    path = tmp_path / "colours.txt"
    path.write_text(VOCAB)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("labels", ["vocabulary", "auto"])
def test_semfeat_without_an_oracle_runs_and_records_its_label_set(cli, toy_plugins, tiny_clip, tmp_path, vocab,
                                                                  labels):
    args = ["run", "matcher=clip_semfeat", f"matcher.labels={labels}", f"matcher.vocabulary={vocab}",
            "matcher.auto_top=4", "matcher.auto_per_crop=2", *TOY, *TINY]
    code, out, err = cli(*args, f"hydra.run.dir={tmp_path / 'a'}")
    assert code == 0, err
    assert "random weights" in out + err
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    stats = results["matcher_stats"]
    assert results["weights"] == "random" and results["n_problems"] == 3
    assert stats["vocabulary"]["size"] == 11 and stats["vocabulary"]["sources"] == {"colours.txt": 11}
    assert stats["texts_embedded"] == 11
    if labels == "vocabulary":
        assert stats["label_set"] == "vocabulary"
    else:
        assert stats["label_set"] == "auto/top4/per_crop2" and stats["auto_problems"] >= 3
        assert 2 <= stats["auto_labels_mean"] <= 4 and 0 <= stats["auto_label_coverage"] <= 1
    assert len(read_jsonl(tmp_path / "a" / "problems.jsonl")) == 3
    # Another run: the vocabulary's text features come from the cache.
    code, _, err = cli(*args, f"hydra.run.dir={tmp_path / 'b'}")
    assert code == 0, err
    again = json.loads((tmp_path / "b" / "results.json").read_text())
    assert again["matcher_stats"]["texts_embedded"] == 0 and again["matcher_stats"]["text_cache_hits"] == 11
    assert again["metrics"] == results["metrics"]


@pytest.mark.slow
def test_fused_run_embeds_each_crop_once_for_both_parts(cli, toy_plugins, tiny_clip, tmp_path):
    code, out, err = cli("run", "matcher=fused", *TOY, *FUSED_TINY, f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 0, err
    assert "random weights" in out + err
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    stats = results["matcher_stats"]
    assert results["weights"] == "random" and results["matcher"] == "fused"
    assert results["crops_embedded"] == 3 * 6  # 3 problems × 6 unique crops, once for both parts
    assert stats["shared_embeddings"] == [["clip_visual", "clip_semfeat"]]
    assert stats["weights"] == [0.5, 0.5] and stats["normalise"] == "zscore"
    assert stats["parts"]["clip_semfeat"]["label_set"] == "present/both"


@pytest.mark.slow
def test_classify_against_a_vocabulary_counts_a_synonym_as_the_class(cli, toy_plugins, tiny_clip, tmp_path, vocab):
    run = tmp_path / "c"
    args = ["classify", "dataset=toy", "n_problems=2", "matcher.labels=vocabulary", f"matcher.vocabulary={vocab}",
            *TINY, f"hydra.run.dir={run}"]
    code, out, err = cli(*args)
    assert code == 0, err
    assert "open vocabulary: 11 candidate labels (vocabulary)" in out
    results = json.loads((run / "results.json").read_text())
    m = results["metrics"]
    preds = read_jsonl(run / "predictions.jsonl")
    names = read_vocabulary(vocab).names
    named = {"red": "crimson", "grey": "gray"}  # the rest are named by themselves
    # Top-1/top-5 recomputed here from the predictions by the rule: correct = the entry naming the class.
    top1 = np.mean([p["predictions"][0]["label"] == named.get(p["label"], p["label"]) for p in preds])
    top5 = np.mean([named.get(p["label"], p["label"]) in [q["label"] for q in p["predictions"]] for p in preds])
    assert m["top1"] == pytest.approx(top1) and m["top5"] == pytest.approx(top5)
    assert all(q["label"] in names for p in preds for q in p["predictions"]) and len(preds[0]["predictions"]) == 5
    assert (m["random_top1"], m["random_top5"], m["n_candidates"]) == (1 / 11, 5 / 11, 11)
    assert m["unnamed_classes"] == [] and m["confusion"]["classes"][-1] == "(other)"
    assert results["open_vocabulary"]["label_set"] == "vocabulary" and results["open_vocabulary"]["candidates"] == 11
    code, _, err = cli(*args)  # a rerun resumes: every prediction is reused
    assert code == 0, err
    assert json.loads((run / "results.json").read_text())["crops_reused"] == m["n_crops"]


@pytest.mark.slow
def test_classify_counts_a_class_no_candidate_names_as_wrong(cli, toy_plugins, tiny_clip, tmp_path):
    vocab = tmp_path / "no-red.yaml"
    vocab.write_text("- blue\n- green\n- grey\n- cyan\n- magenta\n- orange\n- yellow\n")
    run = tmp_path / "c"
    code, out, err = cli("classify", "dataset=toy", "n_problems=2", "matcher.labels=auto", "matcher.auto_top=7", "matcher.auto_per_crop=7",
                         f"matcher.vocabulary={vocab}", *TINY, f"hydra.run.dir={run}")
    assert code == 0, err
    results = json.loads((run / "results.json").read_text())
    m = results["metrics"]
    assert m["unnamed_classes"] == ["red"] and "no candidate names red" in err + out
    reds = [p for p in read_jsonl(run / "predictions.jsonl") if p["label"] == "red"]
    assert reds and all(p["rank"] is None for p in reds)
    assert m["per_class"]["red"]["top5"] == 0.0
    assert results["open_vocabulary"]["label_set"] == "auto/top7/per_crop7"
    assert sorted(results["open_vocabulary"]["auto_labels"]) == sorted(read_vocabulary(vocab).names)


@pytest.mark.slow
def test_a_weight_sweep_gives_one_report_row_per_weighting(cli, toy_plugins, tiny_clip, tmp_path):
    sweep = tmp_path / "sweep"
    code, out, err = cli("run", "-m", "matcher=fused", "matcher.weights=[1,0],[0.5,0.5],[0,1]", *TOY, *FUSED_TINY,
                         f"hydra.sweep.dir={sweep}")
    assert code == 0, err
    runs = sorted(sweep.glob("*/results.json"))
    weights = sorted(json.loads(p.read_text())["matcher_stats"]["weights"] for p in runs)
    assert weights == [[0.0, 1.0], [0.5, 0.5], [1.0, 0.0]]
    code, out, err = cli("report", str(sweep), "--format", "json", "--no-plots")
    assert code == 0, err
    rows = {c["row"] for c in json.loads(out)["cells"]} if isinstance(json.loads(out), dict) else set()
    assert len(rows) == 3, out
