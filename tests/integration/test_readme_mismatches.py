"""Issue 14, point 13: what the README says about tuning, matcher options, folder runs, speed and
classify's files is what the commands do."""

from __future__ import annotations

import inspect
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import REPO
from folder_fixture import build_folder
from tiny_models import TINY_CLIP_OVERRIDES as TINY

README = (REPO / "README.md").read_text(encoding="utf-8")
SIM_CANDIDATES = "pkg://objm_datasets/sim_descriptions.yaml"


def _paragraph(text: str, needle: str) -> str:
    """The blank-line-separated block of ``text`` holding ``needle``."""
    return next(p for p in re.split(r"\n\s*\n", text) if needle in p)


# --- (a) the offline prompts tune example has candidates ------------------------------------------

def test_the_shipped_sim_candidates_cover_every_sim_class_without_colour_words():
    from objm.prompts.tuning import file_candidates
    from objm_robots.world.catalogue import load_catalogue

    catalogue = load_catalogue()
    found, templates = file_candidates(SIM_CANDIDATES, catalogue.names)
    assert list(found) == catalogue.names and len(found) == 12 and templates is None
    palette = {"yellow", "blue", "red", "green", "orange", "purple", "pink", "brown", "white", "black"}
    for cls in catalogue.classes:
        descriptions = [c.description for c in found[cls.name]]
        assert len(descriptions) == 3 and len(set(descriptions)) == 3
        assert descriptions[0] == cls.description  # the catalogue's own wording comes first
        assert not palette & set(" ".join(descriptions).lower().split()), descriptions  # twins differ in colour
        assert all(c.source == "file:sim_descriptions.yaml" for c in found[cls.name])


def test_the_readme_offline_tune_command_names_the_shipped_candidates():
    block = _paragraph(README, "objm prompts tune dataset=sim n_problems=10")
    line = next(x for x in block.splitlines() if x.startswith("objm prompts tune dataset=sim"))
    assert f"--candidates {SIM_CANDIDATES}" in line and "matcher.allow_random_weights=true" in line


@pytest.mark.slow
def test_offline_tuning_on_sim_with_the_shipped_candidates_chooses_among_them(cli, tiny_clip, tmp_path, caplog):
    from objm.prompts.file_format import read_prompt_file
    from objm.prompts.templates import clean_label, fill_templates

    shipped = {k: v.descriptions for k, v in read_prompt_file(SIM_CANDIDATES).labels.items()}
    out = tmp_path / "tuned.yaml"
    code, stdout, err = cli("prompts", "tune", "dataset=sim", "n_problems=2", "n_way=4", "dataset.image_size=[160,120]",
                            *TINY, "--candidates", SIM_CANDIDATES, "--selection", "cosine", "--shots", "1",
                            "--keep", "2", "--out", str(out))
    assert code == 0, err
    assert "nothing to choose" not in caplog.text + err
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert set(report["meta"]["candidates"]) == {"current", "file:sim_descriptions.yaml"}
    tuned = [c for c, row in report["per_class"].items() if row["tuned"]]
    assert tuned  # classes with crops were tuned …
    for label in tuned:
        row = report["per_class"][label]
        sources = {c["description"]: c["source"] for c in row["candidates"]}
        # … among the current name and the file's three descriptions, one dropped where its prompt is
        # the current one ("a teddy bear" and "teddy bear" both give "A picture of a teddy bear")
        current = fill_templates([clean_label(label)], ["A picture of a {}"])
        expected = {clean_label(label)} | {d for d in shipped[label] if fill_templates([d], ["A picture of a {}"]) != current}
        assert set(sources) == expected and len(expected) >= 3
        assert len(row["kept"]) == 2 and set(row["kept"]) <= set(sources)
        # keep=2 of one current candidate: at least one kept description is the file's
        assert any(sources[d] == "file:sim_descriptions.yaml" for d in row["kept"])


def test_without_candidates_the_warning_names_the_shipped_file_for_sim(caplog):
    from omegaconf import OmegaConf

    from objm.commands.tune import gather_candidates
    from objm.embedding.crops import CropSource
    from objm.registry import create_plugin

    source = CropSource(classes=["duck", "mug"], crops=lambda skip: iter(()), name="sim")
    current = create_plugin("prompts", "template")
    with caplog.at_level("WARNING", logger="objm.tune"):
        pool, _ = gather_candidates(OmegaConf.create({"dataset": {}}), source, current, candidate_files=[],
                                    use_current=True, use_lvis=False, ask=None, from_folder=False, templates=None)
    assert [len(v) for v in pool.values()] == [1, 1]
    assert f"dataset=sim ships {SIM_CANDIDATES}" in caplog.text


# --- (b) matcher.by belongs to ground_truth, not colour_hist ----------------------------------------

def test_each_weight_free_option_in_the_readme_is_a_parameter_of_the_matcher_it_is_listed_under():
    from objm.registry import load_plugin

    row = next(x for x in README.splitlines() if x.startswith("| `matcher` |"))
    listed = re.findall(r"`(\w+)`: ((?:`matcher\.\w+[^`]*`(?:, )?)+)", row)
    owners = {name: re.findall(r"`matcher\.(\w+)", keys) for name, keys in listed}
    assert owners == {"random": ["seed"], "colour_hist": ["hue_bins", "saturation_bins", "pixels"],
                      "ground_truth": ["by"]}
    for name, keys in owners.items():
        params = inspect.signature(load_plugin("matcher", name)).parameters
        assert set(keys) <= set(params), (name, keys)
    assert "by" not in inspect.signature(load_plugin("matcher", "colour_hist")).parameters


def test_matcher_by_is_refused_for_colour_hist_and_used_by_ground_truth(cli, toy_plugins, tmp_path):
    code, _, err = cli("run", "dataset=toy", "n_problems=1", "matcher=colour_hist", "matcher.by=label",
                       f"hydra.run.dir={tmp_path / 'c'}")
    assert code == 2 and "matcher 'colour_hist' has no parameter 'by'" in err
    assert "hue_bins, pixels, saturation_bins" in err and not (tmp_path / "c" / "results.json").exists()
    code, _, err = cli("run", "dataset=toy", "n_way=3", "n_problems=2", "matcher=ground_truth", "matcher.by=label",
                       f"hydra.run.dir={tmp_path / 'g'}")
    assert code == 0, err
    results = json.loads((tmp_path / "g" / "results.json").read_text())
    m = results["metrics"]
    assert (m["accuracy"], m["correct"], m["valid"]) == (1.0, 6, 6)


# --- (c) folder runs report the objects their problems held ----------------------------------------

def test_a_folder_run_records_no_n_way_and_the_objects_per_problem(cli, tmp_path):
    root = build_folder(tmp_path / "robot")  # current scenes of 3 objects and of 2 (one hidden)
    code, stdout, err = cli("run", "dataset=folder", f"dataset.root={root}", "matcher=colour_hist",
                            f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 0, err
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert results["n_way"] is None
    assert results["objects_per_problem"] == {"min": 2, "max": 3, "mean": 2.5}
    problems = [json.loads(x) for x in (tmp_path / "r" / "problems.jsonl").read_text().splitlines()]
    assert sorted(len(p["source"]) for p in problems) == [2, 3] and results["sources_per_problem"] == [2, 3]
    assert "2–3 (mean 2.5)" in stdout and "│ 8 " not in stdout
    code, stdout, err = cli("run", "dataset=folder", f"dataset.root={root}", "matcher=colour_hist",
                            f"hydra.run.dir={tmp_path / 'r'}", "--format", "csv")
    assert code == 0, err
    header, row = [line.split(",") for line in stdout.strip().splitlines()[:2]]
    assert row[header.index("n_way")] == "2–3 (mean 2.5)"


def test_a_dataset_that_takes_n_way_records_it_and_the_same_objects_per_problem(cli, toy_plugins, tmp_path):
    code, stdout, err = cli("run", "dataset=toy", "n_way=3", "n_problems=4", "matcher=colour_hist",
                            f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 0, err
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert results["n_way"] == 3 and results["objects_per_problem"] == {"min": 3, "max": 3, "mean": 3.0}


# --- (d) speed figures point to the script that measures them --------------------------------------

def test_every_quoted_speed_names_the_benchmark_that_measures_it():
    quoted = re.findall(r"about [0-9.]+ s\b", README)
    assert len(quoted) >= 4  # LVIS index, UOIS's two stages, a rearrangement episode
    for figure in quoted:
        block = _paragraph(README, figure)
        scripts = re.findall(r"benchmarks/(\w+\.py)", block)
        assert scripts, figure
        assert all((REPO / "benchmarks" / s).is_file() for s in scripts)
    assert "about 15 s" not in README  # the stale episode time


# --- (e) classify's confusion plot is written and documented ---------------------------------------

def test_classify_writes_the_documented_confusion_plot(cli, toy_plugins, tiny_clip, tmp_path):
    code, _, err = cli("classify", "dataset=toy", "n_problems=2", *TINY, f"hydra.run.dir={tmp_path / 'c'}")
    assert code == 0, err
    png = tmp_path / "c" / "plots" / "confusion.png"
    image = cv2.imread(str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and image is not None and min(image.shape[:2]) > 100
    assert "plots/confusion.png" in _paragraph(README, "`objm classify` writes the same files")
    assert "plots/confusion.png" in _paragraph(README, "`objm classify crops=…` scores all the crops")
    code, _, err = cli("classify", "dataset=toy", "n_problems=2", *TINY, "plots=false", f"hydra.run.dir={tmp_path / 'n'}")
    assert code == 0, err
    assert not (tmp_path / "n" / "plots" / "confusion.png").exists()


# --- (f) crops=DIR for prompts tune as for classify; --crops stays an alias ------------------------

def _crop_folder(root: Path) -> Path:
    for label, colour in (("red", (0, 0, 220)), ("blue", (220, 0, 0)), ("grey", (128, 128, 128))):
        folder = root / label
        folder.mkdir(parents=True)
        for i in range(3):
            cv2.imwrite(str(folder / f"{i}.png"), np.full((20, 20, 3), colour, np.uint8) + i)
    return root


def test_prompts_tune_takes_crops_as_classify_does_and_the_alias_reads_the_same_crops(cli, tiny_clip, tmp_path):
    crops = _crop_folder(tmp_path / "my crops")  # a space: the alias quotes the path for Hydra
    reports = {}
    for name, spelling in (("override", [f"crops={crops}"]), ("alias", ["--crops", str(crops)])):
        out = tmp_path / f"{name}.yaml"
        code, _, err = cli("prompts", "tune", *TINY, *spelling, "--shots", "2", "--out", str(out))
        assert code == 0, err
        reports[name] = json.loads(out.with_suffix(".report.json").read_text())
    for report in reports.values():
        assert report["classes"] == ["blue", "grey", "red"] and (report["n_tune"], report["n_held_out"]) == (6, 3)
        assert report["meta"]["crops"] == f"folder:{crops.resolve()}"
    split = {n: {c: (r["tune_keys"], r["held_out_keys"]) for c, r in rep["per_class"].items()}
             for n, rep in reports.items()}
    assert split["override"] == split["alias"]
    for label, (tune, held) in split["alias"].items():
        assert len(tune) == 2 and len(held) == 1
        assert sorted(tune + held) == [f"crops:{label}/{i}.png" for i in range(3)]
    code, _, err = cli("classify", *TINY, f"crops={crops}", f"hydra.run.dir={tmp_path / 'c'}")
    assert code == 0, err
    assert json.loads((tmp_path / "c" / "results.json").read_text())["n_crops"] == 9


def test_the_two_spellings_naming_different_folders_are_refused(cli, tiny_clip, tmp_path):
    a, b = _crop_folder(tmp_path / "a"), _crop_folder(tmp_path / "b")
    code, _, err = cli("prompts", "tune", *TINY, f"crops={a}", "--crops", str(b), "--out", str(tmp_path / "t.yaml"))
    assert code == 2 and f"--crops {b} and crops={a} name different folders" in err
    assert not (tmp_path / "t.yaml").exists()
    code, _, err = cli("prompts", "tune", *TINY, f"crops={a}", "--crops", str(a), "--shots", "2",
                       "--out", str(tmp_path / "same.yaml"))
    assert code == 0, err  # both spellings of one folder: fine
    code, stdout, err = cli("config", "show", "--command", "prompts_tune")
    assert code == 0, err
    lines = stdout.splitlines()
    at = lines.index("crops: null")
    assert "`--crops DIR` is an alias" in lines[at - 1] and "objm classify crops=DIR" in "\n".join(lines[at - 4:at])
