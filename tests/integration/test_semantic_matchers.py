"""Model-backed matchers: SemFeat's formula, -N vs -K, CLIP-Discrete, vectorised matching, the cache in runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from conftest import REPO, read_jsonl
from objm.errors import ConfigError, DataError
from objm.registry import default_registry
from objm.types import MatchingProblem
from tiny_models import TINY_CLIP, TINY_TIMM, make_crop

LABELS = ["red", "green", "blue", "yellow", "cyan", "magenta"]


# Every test here gets its own weight caches (conftest's isolated_caches), offline.
pytestmark = pytest.mark.usefixtures("isolated_caches")



def _semfeat(name: str = "clip_semfeat", **kw):
    return default_registry().create("matcher", name, model=TINY_CLIP, pretrained=None, allow_random_weights=True,
                                     device="cpu", **kw)


def _problem(i: int, labels=("red", "green", "blue"), all_labels=LABELS) -> MatchingProblem:
    source = [make_crop(lab, f"p{i}/s{j}", seed=100 * i + j) for j, lab in enumerate(reversed(labels))]
    target = [make_crop(lab, f"p{i}/t{j}", seed=100 * i + 50 + j) for j, lab in enumerate(labels)]
    return MatchingProblem(id=f"p{i}", source=source, target=target, labels=list(all_labels))


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_semfeat_equals_the_formula_recomputed_here(tiny_clip):
    m = _semfeat(labels="all", prompts={"_name_": "template", "template": "a photo of a {}"})
    p = _problem(0)
    # The paper's formula from the raw embeddings, by hand: v, s = F(.); C = v sᵀ; S = C_t C_sᵀ.
    v_s = _unit(m.extractor.encode_images(p.source).astype(np.float64))
    v_t = _unit(m.extractor.encode_images(p.target).astype(np.float64))
    s = _unit(m.extractor.encode_texts([f"a photo of a {lab}" for lab in LABELS]).astype(np.float64))
    want = (v_t @ s.T) @ (v_s @ s.T).T
    np.testing.assert_allclose(m.similarity(p.source, p.target, p.labels), want, rtol=1e-5, atol=1e-6)


def test_semfeat_n_uses_the_targets_labels_and_k_all_of_them(tiny_clip):
    seen = []
    n, k = _semfeat(labels="present"), _semfeat(labels="all")
    for m in (n, k):
        real = m.label_features
        m.label_features = lambda labels, real=real: (seen.append(list(labels)), real(labels))[1]
    p = _problem(1, labels=("blue", "red", "blue"))
    s_n = n.similarity(p.source, p.target, p.labels)
    s_k = k.similarity(p.source, p.target, p.labels)
    assert seen == [["blue", "red"], LABELS]  # -N: the targets' labels, each once; -K: the dataset's
    assert not np.allclose(s_n, s_k)


def test_semfeat_n_unlabelled_targets_take_part_and_an_empty_label_set_falls_back_to_k(tiny_clip):
    from objm.types import Crop

    m, k = _semfeat(), _semfeat(labels="all")
    p = _problem(2)
    unlabelled = Crop(image=p.target[0].image, mask=p.target[0].mask, label=None, instance=None, key="u")
    # No target label known: Y = the K labels, so -N gives -K's matrix (and counts the fallback).
    np.testing.assert_allclose(m.similarity(p.source, [unlabelled], p.labels),
                               k.similarity(p.source, [unlabelled], p.labels), rtol=1e-6)
    assert m.stats()["label_set_fallbacks"] == 1 and m.stats()["label_set"] == "present/both"
    # One unlabelled target among labelled ones: Y = the labelled targets' labels; it takes part.
    seen = []
    real = m.label_features
    m.label_features = lambda labels: (seen.append(list(labels)), real(labels))[1]
    s = m.similarity(p.source, [unlabelled, *p.target[1:]], p.labels)
    assert s.shape == (3, 3) and np.isfinite(s).all() and seen == [["green", "blue"]]
    with pytest.raises(ConfigError, match="labels must be 'present'"):
        _semfeat(labels="some")
    with pytest.raises(ConfigError, match="present must be 'both'.*matcher.present=target"):
        _semfeat(present="source")


def test_text_features_are_computed_once_per_model_and_prompt_set(tiny_clip):
    m = _semfeat(labels="all")
    problems = [_problem(i) for i in range(5)]
    for p in problems:
        m.similarity(p.source, p.target, p.labels)
    assert m.extractor.texts_encoded == len(LABELS)
    again = _semfeat(labels="all")  # another run: label features from the disk cache
    again.similarity(problems[0].source, problems[0].target, LABELS)
    assert again.extractor.texts_encoded == 0 and again.stats()["text_cache_hits"] == len(LABELS)
    other = _semfeat(labels="all", prompts={"_name_": "template", "template": "{}, a product"})
    other.similarity(problems[0].source, problems[0].target, LABELS)
    assert other.extractor.texts_encoded == len(LABELS)  # other prompts, other features


def test_discrete_same_label_is_a_match_and_ties_use_the_scores():
    from objm.method.assignment import hungarian_assignment
    from objm_plugins.matchers.clip_discrete import discrete_similarity

    c_t = np.array([[0.9, 0.1, 0.0], [0.2, 0.8, 0.1]])
    c_s = np.array([[0.1, 0.7, 0.2], [0.8, 0.3, 0.1], [0.6, 0.2, 0.1]])
    s = discrete_similarity(c_s, c_t)
    assert s.shape == (2, 3)
    np.testing.assert_array_equal(s >= 1, [[False, True, True], [True, False, False]])
    assert s.max() < 1.5 and (s[s < 1] >= 0).all() and (s[s < 1] <= 1 / 3).all()
    assert s[0, 1] > s[0, 2]  # both say label 0; source 1 is more confidently so
    assert list(hungarian_assignment(s)) == [1, 0]


def test_discrete_matcher_classifies_each_crop(tiny_clip):
    m = _semfeat("clip_discrete", labels="all")
    p = _problem(3)
    s = m.similarity(p.source, p.target, p.labels)
    pred_s, pred_t = m.predicted_labels(p.source, LABELS), m.predicted_labels(p.target, LABELS)
    np.testing.assert_array_equal(s >= 1, np.array(pred_t)[:, None] == np.array(pred_s)[None, :])


@pytest.mark.parametrize("setting", [("clip_semfeat", "present"), ("clip_semfeat", "all"),
                                     ("clip_discrete", "present"), ("clip_visual", None)])
def test_vectorised_matching_equals_per_problem(tiny_clip, setting):
    name, labels = setting
    m = _semfeat(name, **({"labels": labels} if labels else {}))
    problems = [_problem(i, labels=tuple(np.random.default_rng(i).choice(LABELS, 3 + i % 2, replace=False)))
                for i in range(6)]
    crops = list({c.key: c for p in problems for c in (*p.source, *p.target)}.values())
    m.prepare(crops)
    many = m.similarity_many(problems)
    for p, s in zip(problems, many):
        np.testing.assert_allclose(s, m.similarity(p.source, p.target, p.labels), rtol=1e-5, atol=1e-6)
    assert m.stats()["crops_embedded"] == len(crops)  # similarity() only looked prepared features up


# --- configs and end-to-end runs ------------------------------------------------------------------

MODEL_MATCHERS = ["alexnet_s", "resnet50_s", "resnet50_g", "clip_visual", "clip_semfeat", "clip_discrete", "visual"]
TINY_OVERRIDES = {"clip_visual": [f"matcher.model={TINY_CLIP}", "matcher.pretrained=null"],
                  "clip_semfeat": [f"matcher.model={TINY_CLIP}", "matcher.pretrained=null"],
                  "clip_discrete": [f"matcher.model={TINY_CLIP}", "matcher.pretrained=null", "matcher.labels=all"],
                  "visual": [f"matcher.extractor.model={TINY_TIMM}"]}


def fidelity_default(value):
    """A matcher key read from base.yaml's fidelity block: its fallback, checked equal to base.yaml's value."""
    import re

    m = re.fullmatch(r"\$\{oc\.select:fidelity\.(\w+),(\w+)\}", str(value))
    if m is None:
        return value
    base = yaml.safe_load((REPO / "conf" / "base.yaml").read_text())
    assert base["fidelity"][m.group(1)] == m.group(2), f"base.yaml fidelity.{m.group(1)} differs from the fallback"
    return m.group(2)


@pytest.mark.parametrize("name", MODEL_MATCHERS)
def test_config_file_lists_every_constructor_keyword(name):
    import inspect

    from omegaconf import OmegaConf

    from objm.config.compose import option_config

    # The composed option (its own file plus conf/_model_options/ through its defaults list).
    data = OmegaConf.to_container(option_config("matcher", name), resolve=False)
    assert list(data)[0] == "_name_" and data["_name_"] == name
    params = inspect.signature(default_registry().load("matcher", name)).parameters
    assert set(data) - {"_name_"} == set(params)
    files = [REPO / "conf" / "matcher" / f"{name}.yaml", *sorted((REPO / "conf" / "_model_options").glob("*.yaml"))]
    commented = {line.split(":")[0].strip() for f in files for line in f.read_text().splitlines()
                 if " # " in line and not line.lstrip().startswith(("#", "- "))}
    assert set(data) - {"_name_"} <= commented, "every constructor keyword has a commented config line"
    assert data["device"] == "${device}" and data["allow_random_weights"] is False and data["cache"] is True
    for key, value in data.items():
        if key not in ("_name_", "device", "prompts", "extractor"):
            value = fidelity_default(value)
            assert value == params[key].default, f"{name}.yaml: {key} differs from the constructor default"


def test_clip_semfeat_is_the_default_matcher_with_the_template_prompts():
    from objm.config.compose import compose

    cfg = compose("run", ["dataset=sim"])
    assert cfg.matcher._name_ == "clip_semfeat"
    assert dict(cfg.matcher.prompts) == {"_name_": "template", "template": "A picture of a {}", "clean_labels": True}
    cfg = compose("run", ["dataset=sim", "prompts.template='a photo of a {}'"])
    assert cfg.matcher.prompts.template == "a photo of a {}"


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_MATCHERS)
def test_random_weights_run_then_a_second_run_embeds_nothing(cli, toy_plugins, tiny_clip, tmp_path, name):
    args = ["run", f"matcher={name}", "matcher.allow_random_weights=true", "dataset=toy", "n_way=3",
            "n_problems=3", "device=cpu", *TINY_OVERRIDES.get(name, [])]
    code, out, err = cli(*args, f"hydra.run.dir={tmp_path / 'a'}")
    assert code == 0, err
    assert (out + err).count("random weights") >= 2  # the log's warning and the table's
    first = json.loads((tmp_path / "a" / "results.json").read_text())
    assert first["weights"] == "random" and first["crops_embedded"] == 3 * 6 and first["cache_hits"] == 0
    if name in ("clip_semfeat", "clip_discrete"):  # the -N/-K label set is recorded (issue 12)
        assert first["matcher_stats"]["label_set"] == ("present/both" if name == "clip_semfeat" else "all")
    code, _, err = cli(*args, f"hydra.run.dir={tmp_path / 'b'}")
    assert code == 0, err
    second = json.loads((tmp_path / "b" / "results.json").read_text())
    assert second["crops_embedded"] == 0 and second["cache_hits"] == 3 * 6
    assert second["metrics"] == first["metrics"]
    assignments = [[r["assignment"] for r in read_jsonl(tmp_path / d / "problems.jsonl")] for d in "ab"]
    assert assignments[0] == assignments[1]
