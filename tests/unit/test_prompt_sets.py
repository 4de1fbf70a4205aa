"""Prompt sets: label cleaning, ensembles (and their averaging), prompt files, LVIS synonyms, config."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from objm.errors import ConfigError, DataError
from objm.registry import create_plugin
from objm_plugins.prompts.ensemble import PAPER_TEMPLATES, EnsemblePrompts
from objm_plugins.prompts.file import (FilePrompts, LabelEntry, PromptFile, fill_template, read_prompt_file,
                                       write_prompt_file)
from objm_plugins.prompts.lvis_synonyms import LvisSynonymPrompts, lvis_categories
from objm_plugins.prompts.template import TemplatePrompts, clean_label

# pycocotools (the LVIS fixture's masks) against numpy 2: its warning, not ours.
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy keyword")


class HashTextEncoder:
    """Test-only text tower: a fixed pseudo-random, *unnormalised* vector per text."""

    def __init__(self, dim: int = 16) -> None:
        self.dim = dim
        self.calls: list[list[str]] = []

    def vector(self, text: str) -> np.ndarray:
        seed = int(hashlib.sha256(text.encode()).hexdigest()[:8], 16)
        rng = np.random.default_rng(seed)
        return rng.normal(size=self.dim) * rng.uniform(0.5, 3.0)  # norms differ: averaging must normalise first

    def encode_texts(self, texts):
        self.calls.append(list(texts))
        return np.stack([self.vector(t) for t in texts]).astype(np.float32)

    def encode_images(self, crops):  # pragma: no cover - not used by these tests
        raise AssertionError("no images here")


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


# --- cleaning -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "clean"), [
    ("bow_(weapon)", "bow"), ("glass_(drink_container)", "glass"), ("teddy_bear", "teddy bear"),
    ("cap (headwear)", "cap"), ("  Crayola__24_ct ", "Crayola 24 ct"), ("(misc)", "(misc)"),
    ("orange_(fruit)", "orange"), ("mug", "mug"),
])
def test_label_names_are_cleaned_of_lvis_qualifiers_and_underscores(name, clean):
    assert clean_label(name) == clean
    assert TemplatePrompts().prompts(name) == [f"A picture of a {clean}"]
    assert EnsemblePrompts(templates=["{}"]).prompts(name) == [clean]


def test_cleaning_can_be_turned_off_and_an_empty_label_is_an_error():
    assert EnsemblePrompts(templates=["{}"], clean_labels=False).prompts("bow_(weapon)") == ["bow_(weapon)"]
    with pytest.raises(DataError, match="empty after cleaning"):
        clean_label(" _ ")


def test_an_article_in_the_template_is_not_doubled_by_a_description_with_its_own():
    assert fill_template("A picture of a {}", "a box of crayons") == "A picture of a box of crayons"
    assert fill_template("A {}, a product", "an apple") == "An apple, a product"
    assert fill_template("A picture of a {}", "mug") == "A picture of a mug"
    assert fill_template("{}", "a mug") == "a mug"
    assert fill_template("a photo of {}", "a mug") == "a photo of a mug"


# --- ensembles ------------------------------------------------------------------------------------


def _descriptions_file(tmp_path):
    path = tmp_path / "descriptions.yaml"
    path.write_text("mug: [white coffee mug, cup with a handle]\nteddy_bear: brown plush bear\n")
    return path


def test_ensemble_is_every_template_times_every_description(tmp_path):
    ens = EnsemblePrompts(descriptions=str(_descriptions_file(tmp_path)))
    descriptions = ["mug", "white coffee mug", "cup with a handle"]
    assert ens.prompts("mug") == [t.format(d) for d in descriptions for t in PAPER_TEMPLATES]
    assert len(ens.prompts("mug")) == 12
    assert ens.prompts("teddy_bear")[:4] == [t.format("teddy bear") for t in PAPER_TEMPLATES]
    assert ens.prompts("bowl") == [t.format("bowl") for t in PAPER_TEMPLATES]  # not in the file: its name only
    only_file = EnsemblePrompts(templates=["{}"], descriptions=str(_descriptions_file(tmp_path)), include_label=False)
    assert only_file.prompts("mug") == ["white coffee mug", "cup with a handle"]
    with pytest.raises(DataError, match="no description for label 'bowl'.*include_label"):
        only_file.prompts("bowl")


def test_an_ensembles_label_feature_is_the_normalised_mean_of_its_normalised_prompt_embeddings(tmp_path):
    from objm.commands.classify import text_features
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    enc = HashTextEncoder()
    ens = EnsemblePrompts(templates=["A picture of a {}", "A {}, a product"],
                          descriptions=str(_descriptions_file(tmp_path)))
    prompts = {"mug": ["A picture of a mug", "A mug, a product", "A picture of a white coffee mug",
                       "A white coffee mug, a product", "A picture of a cup with a handle",
                       "A cup with a handle, a product"],
               "teddy_bear": ["A picture of a teddy bear", "A teddy bear, a product",
                              "A picture of a brown plush bear", "A brown plush bear, a product"]}
    assert {lab: ens.prompts(lab) for lab in prompts} == prompts
    # By hand: normalise each prompt's embedding, average, normalise the mean.
    want = np.stack([_unit(np.mean([_unit(enc.vector(t)) for t in texts], axis=0)) for texts in prompts.values()])
    matcher = ClipSemFeatMatcher.from_extractor(enc, prompts=ens, cache=False)
    np.testing.assert_allclose(matcher.label_features(list(prompts)), want, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(text_features(enc, ens, list(prompts)), want, rtol=1e-5, atol=1e-6)
    # Not the mean of the raw (unnormalised) embeddings.
    raw = np.stack([_unit(np.mean([enc.vector(t) for t in texts], axis=0)) for texts in prompts.values()])
    assert not np.allclose(raw, want, atol=1e-3)


def test_ensemble_rejects_a_template_without_a_placeholder():
    with pytest.raises(ConfigError, match=r"prompts.templates\[1\].*exactly one '\{\}'"):
        EnsemblePrompts(templates=["A picture of a {}", "no placeholder"])


# --- prompt files ---------------------------------------------------------------------------------


def test_prompt_file_round_trips(tmp_path):
    written = PromptFile(
        labels={"mug": LabelEntry(("white coffee mug", "a mug with a handle")),
                "bow_(weapon)": LabelEntry(("archery bow",), ("{}", "a photo of a {}")),
                "teddy_bear": LabelEntry(("brown teddy bear",))},
        templates=("A picture of a {}", "A {}, a product"),
        meta={"model": "ViT-B-32/openai", "weights": "random", "shots": 3, "seed": 0, "date": "2024-01-01"})
    path = write_prompt_file(tmp_path / "tuned.yaml", written)
    assert read_prompt_file(path) == written
    assert yaml.safe_load(path.read_text())["labels"]["mug"] == {"descriptions": ["white coffee mug",
                                                                                  "a mug with a handle"]}
    prompts = FilePrompts(str(path))
    assert prompts.prompts("mug") == ["A picture of a white coffee mug", "A white coffee mug, a product",
                                      "A picture of a mug with a handle", "A mug with a handle, a product"]
    assert prompts.prompts("bow_(weapon)") == ["archery bow", "a photo of a archery bow"]
    assert prompts.prompts("teddy bear") == prompts.prompts("teddy_bear")  # found by its cleaned name
    assert FilePrompts.from_prompt_file(written).prompts("mug") == prompts.prompts("mug")
    # Written, read, written again: the same bytes.
    again = write_prompt_file(tmp_path / "again.yaml", read_prompt_file(path))
    assert again.read_text().split("\n", 2)[2] == path.read_text().split("\n", 2)[2]


def test_the_simple_label_to_descriptions_form_and_package_paths(tmp_path):
    apc = FilePrompts("pkg://objm_datasets/apc_descriptions.yaml")
    assert apc.prompts("crayola_24_ct") == ["A picture of a box of crayons",
                                            "A picture of a yellow and green crayon box",
                                            "A picture of a box of 24 Crayola crayons",
                                            "A picture of a small yellow cardboard box of crayons",
                                            "A picture of a box of coloured wax crayons"]
    shipped = create_plugin("prompts", "apc_descriptions", path="pkg://objm_datasets/apc_descriptions.yaml")
    assert shipped.prompts("crayola_24_ct") == apc.prompts("crayola_24_ct")
    # max_descriptions keeps each label's first ones (the shipped config's CLIP+: 1).
    first = FilePrompts("pkg://objm_datasets/apc_descriptions.yaml", max_descriptions=2)
    assert first.prompts("crayola_24_ct") == apc.prompts("crayola_24_ct")[:2]
    plain = FilePrompts(str(_descriptions_file(tmp_path)), templates=["{}"])
    assert plain.prompts("teddy_bear") == ["brown plush bear"]
    with pytest.raises(ConfigError, match="no installed Python package 'no_such_pkg'"):
        FilePrompts("pkg://no_such_pkg/x.yaml")


@pytest.mark.parametrize(("content", "message"), [
    ("labels:\n  mug:\n    descriptions: 3\n", r"labels\.mug\.descriptions must be a non-empty list"),
    ("labels:\n  mug:\n    descriptions: [a mug]\n    templates: ['no slot']\n",
     r"labels\.mug\.templates\[0\]: prompt template 'no slot' must contain exactly one"),
    ("templates: ['{} and {}']\nlabels:\n  mug: [a mug]\n", r"templates\[0\]"),
    ("labels:\n  mug: [a mug]\nlabel: {}\n", "unknown top-level key 'label'"),
    ("labels:\n  mug:\n    descriptions: [a mug]\n    colour: red\n", r"labels\.mug has unknown key 'colour'"),
    ("mug: [a mug]\nbowl: []\n", "bowl must be a non-empty list"),
    ("- mug\n- bowl\n", "must be a mapping"),
    ("labels:\n  mug: [a mug\n", r"is not valid YAML \(line \d+\)"),
])
def test_malformed_prompt_files_give_one_line_naming_file_and_key(tmp_path, content, message):
    path = tmp_path / "bad.yaml"
    path.write_text(content)
    with pytest.raises(DataError, match=message) as info:
        FilePrompts(str(path))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_missing_file_missing_label_and_missing_path(tmp_path):
    with pytest.raises(DataError, match="prompt file .*nope.yaml not found.*objm prompts tune"):
        FilePrompts(str(tmp_path / "nope.yaml"))
    path = _descriptions_file(tmp_path)
    with pytest.raises(DataError, match="has no entry for label 'bowl'.*prompts.missing=label"):
        FilePrompts(str(path)).prompts("bowl")
    assert FilePrompts(str(path), missing="label").prompts("bowl_(dish)") == ["A picture of a bowl"]
    with pytest.raises(ConfigError, match="prompts=file needs the prompt file: set prompts.path=FILE"):
        FilePrompts().prompts("mug")  # composes and constructs without a path, fails when used


# --- LVIS synonyms --------------------------------------------------------------------------------


@pytest.fixture
def lvis_json(tmp_path):
    from lvis_fixture import make_lvis

    made = make_lvis(tmp_path / "lvis", classes=["mug", "teddy_bear", "bow_(weapon)"], n_images=4,
                     write_images=False)
    data = made["data"]
    for cat in data["categories"]:
        if cat["name"] == "mug":
            cat["synonyms"], cat["def"] = ["mug", "coffee_mug"], "a cup with a handle for hot drinks"
        if cat["name"] == "bow_(weapon)":
            cat["synonyms"] = ["bow_(weapon)", "longbow"]
    made["json"].write_text(json.dumps(data))
    return made["json"]


def test_lvis_synonyms_give_name_synonyms_and_definition(lvis_json):
    syn = LvisSynonymPrompts(annotations=str(lvis_json), templates=["{}"])
    assert syn.prompts("mug") == ["mug", "coffee mug", "mug, a cup with a handle for hot drinks"]
    assert syn.prompts("bow_(weapon)") == ["bow", "longbow", "bow, a bow_(weapon)"]
    assert syn.prompts("coffee_mug") == syn.prompts("mug")  # a synonym finds its category
    assert LvisSynonymPrompts(annotations=str(lvis_json), definition=False, max_synonyms=0).prompts("mug") == [
        "A picture of a mug"]
    assert syn.prompts("spork") == ["spork"]  # missing=label
    with pytest.raises(DataError, match="'spork' is not an LVIS category"):
        LvisSynonymPrompts(annotations=str(lvis_json), missing="error").prompts("spork")


def test_lvis_categories_are_cached_and_found_when_not_at_the_end(lvis_json, monkeypatch):
    import objm_plugins.prompts.lvis_synonyms as mod

    first = lvis_categories(lvis_json)
    monkeypatch.setattr(mod, "_tail_categories", lambda path: pytest.fail("read again despite the cache"))
    assert lvis_categories(lvis_json) == first
    monkeypatch.undo()
    # A later '"categories"' key that is not the list: the whole file is streamed instead.
    data = json.loads(lvis_json.read_text())
    data["extra"] = {"categories": 3}
    moved = lvis_json.with_name("moved.json")
    moved.write_text(json.dumps(data))
    streamed = []
    real = mod._streamed_categories
    monkeypatch.setattr(mod, "_streamed_categories", lambda path: streamed.append(path) or real(path))
    assert lvis_categories(moved) == first
    assert streamed == [moved]


def test_lvis_synonyms_read_the_datasets_annotation_file_through_config(lvis_json):
    from objm.config.compose import compose
    from objm_plugins.matchers.clip_semfeat import make_prompt_set

    cfg = compose("run", ["dataset=lvis", f"dataset.root={lvis_json.parent}", "prompts=lvis_synonyms"])
    node = OmegaConf.to_container(cfg.matcher.prompts, resolve=True)
    assert node["root"] == str(lvis_json.parent) and node["split"] == "train"
    assert make_prompt_set(node).prompts("mug")[1] == "A picture of a coffee mug"
    with pytest.raises(ConfigError, match="needs LVIS's annotation file"):
        LvisSynonymPrompts().prompts("mug")


# --- config ---------------------------------------------------------------------------------------


def test_prompt_sets_reach_the_matchers_through_config(tmp_path):
    from objm.config.compose import compose
    from objm_plugins.matchers.clip_semfeat import make_prompt_set

    path = _descriptions_file(tmp_path)
    for matcher in ("clip_semfeat", "clip_discrete"):
        cfg = compose("run", [f"matcher={matcher}", "prompts=file", f"prompts.path={path}", "prompts.templates=['{}']"])
        node = OmegaConf.to_container(cfg.matcher.prompts, resolve=True)
        assert node["_name_"] == "file" and node["path"] == str(path)
        assert make_prompt_set(node).prompts("mug") == ["white coffee mug", "cup with a handle"]
    cfg = compose("run", ["prompts=ensemble"])
    assert list(cfg.matcher.prompts.templates) == list(PAPER_TEMPLATES)
    cfg = compose("run", ["prompts=apc_descriptions"])
    assert make_prompt_set(OmegaConf.to_container(cfg.matcher.prompts, resolve=True)).prompts("jane_eyre_dvd")
