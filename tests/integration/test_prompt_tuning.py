"""Prompt tuning: a test-only encoder whose best descriptions are known, the split, both selections, the CLI."""

from __future__ import annotations

import hashlib
import io
import json
import re

import numpy as np
import pytest
import yaml

from objm.commands.classify import text_features
from objm.prompts.selection import select_by_accuracy, select_by_cosine, split_per_class
from objm.prompts.tuning import Candidate, Embedded, tune_prompts
from objm.types import Crop
from objm_plugins.prompts.file import FilePrompts, read_prompt_file
from objm_plugins.prompts.template import TemplatePrompts
from tiny_models import TINY_CLIP_OVERRIDES

DIM = 8
E = np.eye(DIM)


def _unit(v):
    return v / np.linalg.norm(v)


class ConstructedEncoder:
    """Test-only CLIP stand-in: crops of class i embed near axis i; texts embed as ``TEXTS`` says.

    Any other text (the current prompts, e.g. the bare label) lands near axis 7, far from every crop.
    """

    def __init__(self, labels, texts):
        self.axis = {lab: i for i, lab in enumerate(labels)}
        self.texts = {t: _unit(np.asarray(v, float)) for t, v in texts.items()}

    def encode_images(self, crops):
        out = []
        for c in crops:
            rng = np.random.default_rng(int(hashlib.sha256(c.key.encode()).hexdigest()[:8], 16))
            out.append(_unit(E[self.axis[c.label]] + 0.05 * rng.normal(size=DIM)))
        return np.stack(out).astype(np.float32)

    def encode_texts(self, texts):
        out = []
        for t in texts:
            if t in self.texts:
                out.append(self.texts[t])
            else:
                rng = np.random.default_rng(int(hashlib.sha256(t.encode()).hexdigest()[:8], 16))
                out.append(_unit(E[7] + 0.05 * rng.normal(size=DIM)))
        return np.stack(out).astype(np.float32)


def _crops(labels, per_class):
    img, mask = np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), bool)
    return [Crop(image=img, mask=mask, label=lab, instance=None, key=f"{lab}/{i:02d}")
            for lab in labels for i in range(per_class)]


def _embedded(enc, crops):
    return Embedded([c.key for c in crops], [c.label for c in crops], enc.encode_images(crops))


def _cands(names, label):
    return [Candidate(n, ("{}",), "test") for n in names]


LABELS = ["apple", "bowl", "cup"]
# Per class: the best description (its crops' axis), a mediocre one, an unrelated one.
TEXTS = {**{f"good {lab}": E[i] for i, lab in enumerate(LABELS)},
         **{f"meh {lab}": 0.5 * E[i] + 0.87 * E[6] for i, lab in enumerate(LABELS)},
         **{f"off {lab}": E[5] for lab in LABELS}}


def _tune(enc, crops, candidates, **kw):
    kw = {"shots": 2, "keep": 1, "seed": 0, "templates": ("{}",), **kw}
    return tune_prompts(enc, _embedded(enc, crops), LABELS if "labels" not in kw else kw.pop("labels"), candidates,
                        TemplatePrompts("{}"), **kw)


def test_tuning_picks_the_best_description_of_every_class():
    enc = ConstructedEncoder(LABELS, TEXTS)
    crops = _crops(LABELS, 6)
    candidates = {lab: _cands([f"off {lab}", f"meh {lab}", f"good {lab}"], lab) for lab in LABELS}
    result = _tune(enc, crops, candidates)
    for lab in LABELS:
        assert result.prompt_file.labels[lab].descriptions == (f"good {lab}",)
        row = result.report["per_class"][lab]
        cos = {c["description"]: c["cosine"] for c in row["candidates"]}
        assert cos[f"good {lab}"] > cos[f"meh {lab}"] > cos[f"off {lab}"]
    held = result.report["held_out"]
    assert held["after"]["top1"] == 1.0 and held["before"]["top1"] < 1.0
    assert held["n"] == 3 * (6 - 2)


def test_keep_bounds_the_descriptions_and_the_written_file_gives_the_evaluated_features(tmp_path):
    from objm_plugins.prompts.file import write_prompt_file

    enc = ConstructedEncoder(LABELS, TEXTS)
    candidates = {lab: _cands([f"off {lab}", f"meh {lab}", f"good {lab}"], lab) for lab in LABELS}
    result = _tune(enc, _crops(LABELS, 5), candidates, keep=2, selection="cosine")
    assert all(result.prompt_file.labels[lab].descriptions == (f"good {lab}", f"meh {lab}") for lab in LABELS)
    path = write_prompt_file(tmp_path / "tuned.yaml", result.prompt_file)
    back = FilePrompts(str(path))
    assert back.prompts("apple") == ["good apple", "meh apple"]
    # The label feature a matcher gets from the file: the normalised mean of both descriptions.
    want = _unit(_unit(TEXTS["good apple"]) + _unit(TEXTS["meh apple"]))
    np.testing.assert_allclose(text_features(enc, back, ["apple"])[0], want, atol=1e-6)
    assert read_prompt_file(path).meta["shots"] == 2 and read_prompt_file(path).meta["selection"] == "cosine"


def test_held_out_crops_are_disjoint_from_the_tuning_crops_and_alone_are_measured():
    enc = ConstructedEncoder(LABELS, TEXTS)
    crops = _crops(LABELS, 7)
    candidates = {lab: _cands([f"meh {lab}", f"good {lab}"], lab) for lab in LABELS}
    report = _tune(enc, crops, candidates, shots=3).report
    held_keys = []
    for lab in LABELS:
        row = report["per_class"][lab]
        tune, held = set(row["tune_keys"]), set(row["held_out_keys"])
        assert len(tune) == 3 and not tune & held and tune | held == {c.key for c in crops if c.label == lab}
        assert row["n_tune"] == 3 and row["n_held_out"] == 4
        held_keys += row["held_out_keys"]
    # The after-numbers recomputed by hand from the held-out crops only.
    prompts = FilePrompts.from_prompt_file(_tune(enc, crops, candidates, shots=3).prompt_file)
    s = text_features(enc, prompts, LABELS)
    held_crops = [c for c in crops if c.key in set(held_keys)]
    pred = np.argmax(enc.encode_images(held_crops) @ s.T, axis=1)
    assert report["held_out"]["after"]["top1"] == np.mean([LABELS[p] == c.label for p, c in zip(pred, held_crops)])
    assert report["held_out"]["n"] == len(held_crops) == 12


def test_the_split_is_deterministic_per_seed_and_independent_of_crop_order():
    keys = [f"{lab}/{i}" for lab in LABELS for i in range(10)]
    labels = [k.split("/")[0] for k in keys]
    tune, held = split_per_class(keys, labels, 3, seed=0)
    assert len(tune) == 9 and len(held) == 21 and not set(tune) & set(held)
    again, _ = split_per_class(keys, labels, 3, seed=0)
    assert list(again) == list(tune)
    other, _ = split_per_class(keys, labels, 3, seed=1)
    assert {keys[i] for i in other} != {keys[i] for i in tune}
    order = list(reversed(range(len(keys))))
    shuffled, _ = split_per_class([keys[i] for i in order], [labels[i] for i in order], 3, seed=0)
    assert {keys[order[i]] for i in shuffled} == {keys[i] for i in tune}
    one, rest = split_per_class(["a/0", "b/0", "b/1"], ["a", "b", "b"], 5, seed=0)
    assert [["a/0", "b/0", "b/1"][i] for i in rest][0] == "a/0" and len(one) == 1  # a lone crop is held out


def test_the_accuracy_selection_rejects_a_description_closer_to_another_class():
    labels = ["apple", "bowl"]
    texts = {"trap apple": _unit(E[0] + 1.3 * E[1]),  # cos 0.61 to apple crops, but 0.79 to bowl's
             "good apple": 0.55 * E[0] + 0.835 * E[6],  # cos 0.55 to apple crops, ~0 to bowl's
             "weak bowl": 0.5 * E[1] + 0.866 * E[5]}  # the bowl's only description: cos 0.5
    enc = ConstructedEncoder(labels, texts)
    crops = _crops(labels, 6)
    candidates = {"apple": _cands(["trap apple", "good apple"], "apple"), "bowl": _cands(["weak bowl"], "bowl")}
    emb = _embedded(enc, crops)
    truth = np.array([labels.index(lab) for lab in emb.labels])
    sums = {0: enc.encode_texts(["trap apple", "good apple"]), 1: enc.encode_texts(["weak bowl"])}
    cosine = select_by_cosine(emb.features, truth, sums, keep=1)
    assert cosine == {0: [0], 1: [0]}  # mean cosine alone prefers the trap
    base = text_features(enc, TemplatePrompts("{}"), labels)
    assert select_by_accuracy(emb.features, truth, base, sums, cosine, keep=1) == {0: [1], 1: [0]}

    result = tune_prompts(enc, emb, labels, candidates, TemplatePrompts("{}"), shots=3, keep=1, templates=("{}",))
    assert result.report["selection"] == "accuracy"
    assert result.prompt_file.labels["apple"].descriptions == ("good apple",)
    assert result.report["tuning"]["accuracy"]["top1"] == 1.0 > result.report["tuning"]["cosine"]["top1"]
    assert result.report["held_out"]["after"]["top1"] == 1.0
    trap = next(c for c in result.report["per_class"]["apple"]["candidates"] if c["description"] == "trap apple")
    assert trap["kept_by"] == ["cosine"]
    forced = tune_prompts(enc, emb, labels, candidates, TemplatePrompts("{}"), shots=3, keep=1, templates=("{}",),
                          selection="cosine")
    assert forced.prompt_file.labels["apple"].descriptions == ("trap apple",)


def test_untuned_classes_keep_their_current_prompts():
    enc = ConstructedEncoder(LABELS, TEXTS)
    result = _tune(enc, _crops(LABELS, 4), {"apple": _cands(["good apple"], "apple")})
    labels = result.prompt_file.labels
    assert labels["apple"].descriptions == ("good apple",)
    assert labels["bowl"].descriptions == ("bowl",) and labels["bowl"].templates is None  # "{}": the top level
    assert not result.report["per_class"]["bowl"]["tuned"]


# --- the command ----------------------------------------------------------------------------------



TINY = TINY_CLIP_OVERRIDES
TOY_CANDIDATES = {"red": ["a red square", "a tomato"], "green": ["a green square", "grass"],
                  "blue": ["a blue square"], "grey": ["a grey square", "concrete"]}


@pytest.mark.slow
def test_tune_on_the_simulated_dataset_writes_a_file_that_prompts_file_uses(cli, tiny_clip, tmp_path):
    cands = tmp_path / "cands.yaml"
    cands.write_text(yaml.safe_dump({"mug": ["a coffee mug", "a cup"], "duck": ["a rubber duck", "a yellow toy"],
                                     "cube": ["a small cube"]}))
    out = tmp_path / "tuned.yaml"
    sim = ["dataset=sim", "n_problems=2", "n_way=4", "dataset.image_size=[160,120]", *TINY]
    code, stdout, err = cli("prompts", "tune", *sim, "--shots", "1", "--keep", "2", "--candidates", str(cands),
                            "--out", str(out))
    assert code == 0, err
    assert "held-out top-1" in stdout and f"prompt file: {out}" in stdout and "random weights" in stdout
    tuned = read_prompt_file(out)
    assert tuned.meta["weights"] == "random" and tuned.meta["shots"] == 1 and tuned.meta["keep"] == 2
    assert len(tuned.labels) == 12  # every sim class, tuned or not
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["prompt_file"] == str(out) and set(report["per_class"]) == set(tuned.labels)
    assert {"current", "file:cands.yaml"} <= set(report["meta"]["candidates"])
    code, stdout, err = cli("classify", *sim, "prompts=file", f"prompts.path={out}", f"hydra.run.dir={tmp_path / 'c'}")
    assert code == 0, err
    results = json.loads((tmp_path / "c" / "results.json").read_text())
    assert results["metrics"]["n_crops"] == report["n_tune"] + report["n_held_out"]
    assert results["example_prompts"] == {"duck": FilePrompts(str(out)).prompts("duck")}
    code, _, err = cli("run", *sim, "prompts=file", f"prompts.path={out}", f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 0, err


def test_interactive_candidates_are_read_per_class(cli, toy_plugins, tiny_clip, tmp_path, monkeypatch):
    classes = ["blue", "cyan", "green", "grey", "magenta", "orange", "red", "yellow"]
    typed = {"red": "a red square; a tomato", "blue": "a blue square"}
    monkeypatch.setattr("sys.stdin", io.StringIO("".join(typed.get(c, "") + "\n" for c in classes)))
    out = tmp_path / "typed.yaml"
    code, stdout, err = cli("prompts", "tune", "dataset=toy", "n_problems=2", *TINY, "--interactive",
                            "--template", "a photo of {}", "--out", str(out))
    assert code == 0, err
    report = json.loads(out.with_suffix(".report.json").read_text())
    got = {c["description"] for c in report["per_class"]["red"]["candidates"] if c["source"] == "typed"}
    assert got == {"a red square", "a tomato"}
    assert read_prompt_file(out).templates == ("a photo of {}",)


def test_tune_from_a_candidate_file_and_a_crop_folder(cli, tiny_clip, tmp_path):
    import cv2

    for label, colour in (("red", (0, 0, 220)), ("blue", (220, 0, 0)), ("grey", (128, 128, 128))):
        folder = tmp_path / "crops" / label
        folder.mkdir(parents=True)
        for i in range(3):
            cv2.imwrite(str(folder / f"{i}.png"), np.full((20, 20, 3), colour, np.uint8) + i)
    cands = tmp_path / "cands.yaml"
    cands.write_text(yaml.safe_dump({"templates": ["A photo of a {}"],
                                     "labels": {k: {"descriptions": v} for k, v in TOY_CANDIDATES.items()}}))
    out = tmp_path / "tuned.yaml"
    code, stdout, err = cli("prompts", "tune", *TINY, "--crops", str(tmp_path / "crops"), "--candidates", str(cands),
                            "--no-current", "--shots", "2", "--keep", "1", "--out", str(out))
    assert code == 0, err
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["classes"] == ["blue", "grey", "red"] and report["n_tune"] == 6 and report["n_held_out"] == 3
    tuned = read_prompt_file(out)
    assert tuned.templates == ("A photo of a {}",)
    assert tuned.labels["red"].descriptions[0] in TOY_CANDIDATES["red"]


@pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy keyword")
def test_on_lvis_the_categories_synonyms_and_definitions_are_candidates(cli, tiny_clip, tmp_path):
    from lvis_fixture import make_lvis

    classes = ["mug", "bowl", "teddy_bear"]
    made = make_lvis(tmp_path / "lvis", classes=classes, n_images=6)
    data = made["data"]
    data["categories"][0].update(synonyms=["mug", "coffee_mug"], **{"def": "a cup with a handle"})
    made["json"].write_text(json.dumps(data))
    out = tmp_path / "tuned.yaml"
    code, _, err = cli("prompts", "tune", "dataset=lvis", f"dataset.root={tmp_path / 'lvis'}",
                       f"dataset.classes=[{','.join(classes)}]", "n_way=2", "n_problems=6", *TINY,
                       "--shots", "2", "--out", str(out))
    assert code == 0, err
    report = json.loads(out.with_suffix(".report.json").read_text())
    lvis = [c["description"] for c in report["per_class"]["mug"]["candidates"] if c["source"] == "lvis"]
    assert lvis == ["coffee mug", "mug, a cup with a handle"]  # "mug" itself came from the current prompts
    assert "lvis" in report["meta"]["candidates"]


@pytest.mark.parametrize(("args", "message"), [
    (["--shots", "0"], "--shots must be an integer >= 1"),
    (["--selection", "best"], "--selection must be one of auto, cosine, accuracy"),
    (["--lvis-synonyms"], "--lvis-synonyms needs dataset=lvis"),
    (["prompts=file"], "prompts=file needs the prompt file"),
    (["matcher=colour_hist"], "matcher=colour_hist has no text side"),
])
def test_bad_tuning_options_fail_in_one_line_before_any_work(cli, toy_plugins, tiny_clip, tmp_path, args, message):
    tiny = TINY if "matcher=colour_hist" not in args else ["device=cpu"]
    out = tmp_path / "t.yaml"
    code, _, err = cli("prompts", "tune", "dataset=toy", "n_problems=1", *tiny, *args, "--out", str(out))
    assert code != 0 and message in err and err.count("\n") == 1
    assert not out.exists()


def test_a_tuning_appends_its_log_beside_the_prompt_file(cli, toy_plugins, tiny_clip, tmp_path):
    out = tmp_path / "tuned" / "toy.yaml"
    code, stdout, err = cli("prompts", "tune", "dataset=toy", "n_problems=2", *TINY, "--out", str(out))
    assert code == 0, err
    log = (tmp_path / "tuned" / "toy.log").read_text().splitlines()
    assert log[0].endswith(f"[objm.job][INFO] command: objm prompts tune dataset=toy n_problems=2 "
                           f"{' '.join(TINY)} --out {out}")
    assert any("embedding" in line for line in log)  # the stages' counts and times
    assert re.search(r"\[objm\.job\]\[INFO\] finished in \d+\.\d s$", log[-1])
    assert f"log: {tmp_path / 'tuned' / 'toy.log'}" in stdout
    code, _, err = cli("prompts", "tune", "dataset=toy", "n_problems=2", *TINY, "--selection", "best",
                       "--out", str(out))
    assert code == 2
    again = (tmp_path / "tuned" / "toy.log").read_text().splitlines()
    assert again[:len(log)] == log  # appended, never rewritten
    assert "[objm.job][ERROR] failed after" in again[-1] and "--selection" in again[-1]
    fresh = tmp_path / "fresh" / "toy.yaml"  # a tuning that fails before writing anything leaves nothing
    code, _, err = cli("prompts", "tune", "dataset=toy", "n_problems=2", *TINY, "--selection", "best",
                       "--out", str(fresh))
    assert code == 2 and not (tmp_path / "fresh").exists()
