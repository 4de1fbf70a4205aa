"""Unbalanced problems end to end: sim and lvis distractors/missing, the open-world figures of `objm run`,
their re-derivation on resume, and `objm calibrate` → `assigner.calibration=FILE`."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from conftest import read_jsonl

from objm.errors import ConfigError
from objm.io.strict_yaml import load_yaml
from objm.runs.resume import seal
from objm_datasets.sim import SimDataset

pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy keyword")

SIM = ["dataset=sim", "n_way=3", "dataset.distractors=1", "dataset.missing=1", "n_problems=4", "plots=false",
       "dataset.image_size=[160,120]", "dataset.shadows=false"]


def _run(cli, *args):
    code, out, err = cli("run", *args)
    assert code == 0, err
    return out, err


def _results(run_dir: Path) -> dict:
    return json.loads((run_dir / "results.json").read_text())


# --------------------------------------------------------------------------- sim


def test_sim_distractors_and_missing_objects_stand_where_they_should():
    ds = SimDataset(n_way=4, distractors=2, missing=1, n_problems=6)
    for i in range(6):
        src, tgt = ds.plan(i, 0)
        extra = ds.unbalance(i, 0)
        source, target = src.scene.instances, tgt.scene.instances
        assert (len(source), len(target)) == (4 - 1 + 2, 4)
        label = lambda iid: ds.catalogue.instance(iid).label  # noqa: E731
        assert len(extra.distractors) == 2 and set(extra.distractors) <= set(source)
        assert not {label(d) for d in extra.distractors} & {label(t) for t in target}  # classes no target has
        assert len(extra.missing_instances) == 1 and extra.missing_instances[0] in target
        assert extra.missing_instances[0] not in source  # same_instance: its partner is the same object
        assert sorted(source) == sorted([t for t in target if t not in extra.missing_instances] + extra.distractors)


def test_sim_counts_drawn_per_problem_from_ranges_and_recorded_in_meta():
    ds = SimDataset(n_way=4, distractors=[0, 2], missing=[0, 1], n_problems=40, setting="cross_instance")
    seen = set()
    for i in range(40):
        extra = ds.unbalance(i, 0)
        src, tgt = ds.plan(i, 0)
        d, m = len(extra.distractors), len(extra.missing)
        assert 0 <= d <= 2 and 0 <= m <= 1 and len(src.scene.instances) == 4 - m + d
        seen.add((d, m))
    assert seen == {(d, m) for d in range(3) for m in range(2)}
    problem = ds.problem(3, 0)
    extra = ds.unbalance(3, 0)
    assert problem.meta == {"distractors": len(extra.distractors), "missing": len(extra.missing),
                            "distractor_objects": extra.distractors, "missing_objects": extra.missing_instances}
    # Cross-instance: a missing target's class is nowhere among the sources.
    assert not {ds.catalogue.instance(i).label for i in extra.missing_instances} & {c.label for c in problem.source}


def test_default_problems_are_the_ones_objm_built_before_the_knobs():
    # Crop keys hash the render key (scene, camera, look), pinned from objm before distractors existed.
    pinned = {("same_instance", "easy"): ("a7091e1a098d23c8", "38b4727b3f408224",
                                          ["bunny/white", "wooden_block/natural", "cylinder/green", "duck/yellow",
                                           "cube/blue", "ring/purple", "teddy_bear/pink", "football/orange"]),
              ("cross_instance", "hardest"): ("3140b9c7be59cfd1", "92d043c036e488b5",
                                              ["cube/blue", "cylinder/green", "bunny/green", "mug/blue",
                                               "wooden_block/natural", "teddy_bear/pink", "prism/pink", "duck/blue"])}
    for (setting, difficulty), (src_tag, tgt_tag, src_instances) in pinned.items():
        default = SimDataset(setting=setting, difficulty=difficulty, n_problems=2).problem(1, 0)
        zeros = SimDataset(setting=setting, difficulty=difficulty, n_problems=2, distractors=0,
                           missing=[0, 0]).problem(1, 0)
        for p in (default, zeros):
            assert p.id == "sim:000001" and p.meta == {}
            assert [c.key for c in p.source] == [f"sim:{src_tag}/{j}" for j in range(8)]
            assert [c.key for c in p.target] == [f"sim:{tgt_tag}/{j}" for j in range(8)]
            assert [c.instance for c in p.source] == src_instances
        assert all((a.image == b.image).all() and (a.mask == b.mask).all()
                   for a, b in zip(default.source + default.target, zeros.source + zeros.target))


@pytest.mark.parametrize("kwargs, message", [
    ({"distractors": -1}, r"distractors=-1 is not valid for dataset 'sim': use an integer >= 0 or \[low, high\]"),
    ({"missing": [2, 1]}, r"missing=\[2, 1\] is not valid"),
    ({"distractors": "two"}, "distractors='two' is not valid"),
    ({"n_way": 8, "distractors": [0, 5]},
     r"n_way=8 with distractors up to 5 needs 13 classes, but dataset 'sim' has 12"),
    ({"n_way": 3, "missing": 4}, "missing=4 but a problem has only n_way=3 targets"),
])
def test_bad_knobs_are_one_line_errors(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        SimDataset(**kwargs)


# --------------------------------------------------------------------------- lvis


def test_lvis_distractors_and_missing(tmp_path):
    from lvis_fixture import make_lvis

    from objm_datasets.lvis import LvisDataset, default_classes

    make_lvis(tmp_path / "lvis", classes=default_classes())
    plain = LvisDataset(root=tmp_path / "lvis", n_way=6, n_problems=5, show_progress=False)
    zeros = LvisDataset(root=tmp_path / "lvis", n_way=6, n_problems=5, show_progress=False, distractors=0, missing=0)
    odd = LvisDataset(root=tmp_path / "lvis", n_way=6, n_problems=5, show_progress=False, distractors=2, missing=1)
    for i in range(3):
        assert plain.plan(i, 0) == zeros.plan(i, 0)  # the paper's problems, drawn as before
        p, u = plain.plan(i, 0), odd.plan(i, 0)
        assert u.target == p.target and u.labels == p.labels and len(u.source) == 6 - 1 + 2
        problem = odd.problem(i, 0)
        target_labels = {c.label for c in problem.target}
        assert sum(c.label not in target_labels for c in problem.source) == 2  # distractors: other classes
        assert sum(c.label not in {s.label for s in problem.source} for c in problem.target) == 1
        assert (problem.meta["distractors"], problem.meta["missing"]) == (2, 1)
        assert problem.meta["missing_objects"] == [odd.crop_key(odd.index.ann_id[r]) for r in u.missing]
        assert "distractors" not in plain.problem(i, 0).meta


# --------------------------------------------------------------------------- objm run


def _expected(lines: list[dict], *, threshold: bool) -> dict:
    """The ground-truth matcher's figures, from the problems' identities: with a threshold of 0.5 it
    pairs exactly the partnered targets; without one, Hungarian pairs min(targets, sources) of them."""
    partnered = sum(sum(t in r["source_instances"] for t in r["target_instances"]) for r in lines)
    targets = sum(len(r["target"]) for r in lines)
    predicted = partnered if threshold else sum(min(len(r["source"]), len(r["target"])) for r in lines)
    return {"targets": targets, "partnered": partnered, "pairs_predicted": predicted, "pairs_correct": partnered,
            "left_unmatched": targets - predicted}


def test_run_records_and_prints_the_open_world_figures(cli, tmp_path):
    out, _ = _run(cli, *SIM, "matcher=ground_truth", f"hydra.run.dir={tmp_path / 'r'}")
    lines = read_jsonl(tmp_path / "r" / "problems.jsonl")
    assert all(r["meta"]["distractors"] == 1 and r["meta"]["missing"] == 1 for r in lines)
    assert all(len(r["source"]) == 3 and len(r["target"]) == 3 for r in lines)  # 3 - 1 + 1 sources
    assert [(r["partnered"], r["pairs_predicted"], r["pairs_correct"], r["left_unmatched"]) for r in lines] \
        == [(2, 3, 2, 0)] * 4  # the missing target takes the distractor: 0 right "no match"
    m = _results(tmp_path / "r")["metrics"]
    assert {k: m[k] for k in _expected(lines, threshold=False)} == _expected(lines, threshold=False)
    assert (m["accuracy"], m["correct_match_rate"], m["recall"]) == (1.0, 1.0, 1.0)
    assert (m["no_match_rate"], m["precision"], m["f1"]) == (0.0, 8 / 12, pytest.approx(16 / 20))
    assert "no-match" in out and "F1" in out and "0.0%  (0/4)" in out and "80.0%" in out

    _run(cli, *SIM, "matcher=ground_truth", "assigner.threshold=0.5", f"hydra.run.dir={tmp_path / 't'}")
    m = _results(tmp_path / "t")["metrics"]
    assert (m["accuracy"], m["no_match_rate"], m["precision"], m["recall"], m["f1"]) == (1.0, 1.0, 1.0, 1.0, 1.0)


@pytest.mark.slow
def test_resume_rederives_the_open_world_counts(cli, tmp_path):
    run_dir = tmp_path / "r"
    args = [*SIM, "matcher=ground_truth", f"hydra.run.dir={run_dir}"]
    _run(cli, *args)
    clean = _results(run_dir)["metrics"]
    path = run_dir / "problems.jsonl"
    lines = read_jsonl(path)
    # Line 0 claims another count under a valid seal; line 1 has no open-world counts (an older objm).
    lines[0] = seal({**lines[0], "pairs_predicted": 1}, lines[0]["config_hash"], lines[0]["config_knobs"])
    lines[1] = seal({k: v for k, v in lines[1].items()
                     if k not in ("partnered", "pairs_predicted", "pairs_correct", "left_unmatched")},
                    lines[1]["config_hash"], lines[1]["config_knobs"])
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    (run_dir / "results.json").unlink()
    _, err = _run(cli, *args)
    again = _results(run_dir)
    assert again["metrics"] == clean
    assert (again["problems_reused"], again["problems_scored"]) == (3, 1)  # line 0 redone, line 1 derived
    log = err + (run_dir / "run.log").read_text()
    assert "1 problem line(s)" in log and "counts do not follow from the assignment" in log

    # A results.json whose open-world figures were edited is recomputed, not reused.
    results = _results(run_dir)
    results["metrics"]["f1"] = 0.123
    (run_dir / "results.json").write_text(json.dumps(results))
    _run(cli, *args)
    final = _results(run_dir)
    assert final["metrics"] == clean and not final.get("reused") and final["problems_scored"] == 0


# --------------------------------------------------------------------------- objm calibrate


@pytest.mark.slow
def test_calibrate_then_run_with_the_calibration(cli, tmp_path):
    cal = tmp_path / "cal.yaml"
    code, out, err = cli("calibrate", *SIM, "matcher=ground_truth", "calibrate.heldout_problems=3",
                         f"hydra.run.dir={tmp_path / 'c'}", "--out", str(cal))
    assert code == 0, err
    doc = load_yaml(cal)  # strict YAML
    assert doc["format"] == "objm-calibration/1" and doc["matcher"]["name"] == "ground_truth"
    # Ground truth scores 1.5 for the same object (instance and label), 0 else: the one midpoint, 0.75,
    # leaves every missing target unmatched.
    assert (doc["normalise"], doc["threshold"]) == ("none", 0.75)
    assert (doc["fit"]["seed"], doc["fit"]["n_problems"], doc["fit"]["f1"]) == (0, 4, 1.0)
    assert (doc["held_out"]["seed"], doc["held_out"]["n_problems"], doc["held_out"]["f1"]) == (1, 3, 1.0)
    assert doc["fit"]["f1_uncalibrated"] == pytest.approx(0.8) and doc["held_out"]["no_match_rate"] == 1.0
    assert (tmp_path / "cal.pr.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"calibration: {cal}" in out + err and "held out (seed 1)" in out
    assert _results(tmp_path / "c")["metrics"]["f1"] == 1.0

    run_dir = tmp_path / "r"
    args = [*SIM, "matcher=ground_truth", "seed=7", f"assigner.calibration={cal}", f"hydra.run.dir={run_dir}"]
    _run(cli, *args)
    results = _results(run_dir)
    assert results["calibration"]["blake2b"] == hashlib.blake2b(cal.read_bytes()).hexdigest()
    assert (results["calibration"]["threshold"], results["metrics"]["f1"]) == (0.75, 1.0)

    code, _, err = cli("run", *SIM, "matcher=colour_hist", f"assigner.calibration={cal}",
                       f"hydra.run.dir={tmp_path / 'other'}")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "was fitted for another matcher (name ground_truth vs colour_hist" in err

    cal.write_text(cal.read_text().replace("threshold: 0.75", "threshold: 0.25"))  # another file, same name
    code, _, err = cli("run", *args)
    assert code == 2 and "holds a run with a different config (assigner.calibration_blake2b:" in err


@pytest.mark.slow
def test_calibrate_config_and_its_one_line_refusals(cli, tmp_path):
    import yaml

    code, out, err = cli("calibrate", "--cfg", "job", "matcher=colour_hist", "--out", "x.yaml")
    assert code == 0, err
    node = yaml.safe_load(out)["calibrate"]
    assert node == {"out": "x.yaml", "heldout_seed": None, "heldout_problems": None,
                    "normalise": ["none", "zscore", "softmax"], "temperatures": [0.05, 0.1, 0.2, 0.5, 1.0, 2.0],
                    "n_thresholds": 64}
    code, shown, err = cli("config", "show", "--command", "calibrate", "matcher=colour_hist", "calibrate.out=x.yaml")
    assert code == 0 and yaml.safe_load(shown) == yaml.safe_load(out)
    for args, message in ((["calibrate.heldout_seed=0"], "calibrate.heldout_seed=0 is the fit seed"),
                          (["calibrate.normalise=[rank]"], "calibrate.normalise must list some of none, zscore"),
                          (["assigner.calibration=x.yaml"], "objm calibrate fits a calibration; it does not read one"),
                          (["--out"], "--out needs a value")):
        code, _, err = cli("calibrate", *SIM, "matcher=colour_hist", f"hydra.run.dir={tmp_path / 'c'}", *args)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_report_merges_open_world_shards_exactly_and_tabulates_any_of_them(cli, tmp_path):
    from run_fixture import fake_run

    from objm.method.metrics import OpenWorldCounts, open_world_metrics
    from objm.reports.collect import collect
    from objm.reports.table import build_table, cell_text

    parts = [OpenWorldCounts(targets=8, partnered=7, pairs_predicted=8, pairs_correct=6, left_unmatched=0),
             OpenWorldCounts(targets=16, partnered=14, pairs_predicted=14, pairs_correct=13, left_unmatched=2)]
    for i, c in enumerate(parts):
        fake_run(tmp_path / "runs", f"s{i}", dataset="sim", setting="same_instance/easy", correct=c.pairs_correct,
                 valid=c.partnered, shard=f"{i}/2",
                 metrics={"accuracy": c.pairs_correct / c.partnered, "correct": c.pairs_correct,
                          "valid": c.partnered, **open_world_metrics(c)})
    runs, _, _ = collect([tmp_path / "runs"])
    (merged,) = runs
    whole = open_world_metrics(parts[0] + parts[1])
    assert {k: merged.metrics[k] for k in whole} == whole and not merged.approximate
    assert whole["f1"] == 2 * 19 / (22 + 21) and whole["no_match_rate"] == 2 / 3  # by hand: 19 right of 22 pairs
    table = build_table(runs, metrics=["f1", "no_match_rate", "unpartnered"])
    cells = {c.column.metric: cell_text(table, table.cell(table.rows[0], c.column)) for c in table.cells.values()}
    assert cells == {"f1": f"{100 * 38 / 43:.1f}", "no_match_rate": "66.7", "unpartnered": "3"}  # a count, not %
    code, _, err = cli("report", str(tmp_path / "runs"), "--metric", "f1", "--out", str(tmp_path / "rep"), "--no-plots")
    assert code == 0, err
    assert "sim same_instance/easy f1" in (tmp_path / "rep" / "report.md").read_text()
