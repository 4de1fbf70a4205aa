"""Labels without an oracle (issue 15): the shipped vocabulary, vocabulary files, ``labels=auto``'s
choice and the open-vocabulary modes of CLIP-SemFeat/-Discrete on a fake CLIP whose embeddings are
chosen here, so every label set and similarity below is computed by hand."""

from __future__ import annotations

import re

import numpy as np
import pytest

from fake_clip_site import fake_clip  # noqa: F401  (the fixture)
from objm.errors import ConfigError, DataError
from objm.method.classification import candidate_truth, rank_predictions, summarise_open, verify_open_prediction
from objm.method.vocabulary import (Vocabulary, VocabularyEntry, auto_label_indices, auto_label_scores,
                                    parse_vocabulary, read_vocabulary, vocabulary_key)
from objm.types import Crop, MatchingProblem

# ---------------------------------------------------------------------------- the shipped vocabulary


def test_the_lvis_file_holds_the_1203_lvis_v1_categories_with_unique_names_and_its_credit():
    from objm_plugins.data import LVIS_V1_VOCABULARY

    from objm.io.strict_yaml import load_yaml

    text = LVIS_V1_VOCABULARY.read_text()
    assert "LVIS v1" in text.split("\n- ")[0] and "CC BY 4.0" in text.split("\n- ")[0]
    rows = load_yaml(LVIS_V1_VOCABULARY)
    assert len(rows) == 1203 and [r["id"] for r in rows] == list(range(1, 1204))
    assert len({vocabulary_key(r["name"]) for r in rows}) == 1203
    assert rows[0] == {"id": 1, "name": "aerosol_can", "synonyms": ["aerosol_can", "spray_can"]}
    assert rows[-1] == {"id": 1203, "name": "zucchini", "synonyms": ["zucchini", "courgette"]}
    vocab = read_vocabulary(LVIS_V1_VOCABULARY, source="lvis_v1")  # the strict loader: no name or synonym twice
    assert len(vocab) == 1203 and vocab.names[vocab.naming("Square Block")] == "cube"


def test_the_shipped_vocabulary_adds_the_sim_and_apc_classes_lvis_does_not_name():
    from objm_datasets.apc.format import APC_OBJECTS
    from objm_plugins.data import shipped_vocabulary
    from objm_robots.world.catalogue import load_catalogue

    vocab = shipped_vocabulary()
    sim = load_catalogue(None).names
    assert len(vocab) == 1203 + 6 + 39 == 1248
    assert vocab.describe()["sources"] == {"lvis_v1": 1203, "sim": 6, "apc": 39}
    assert all(vocab.naming(name) is not None for name in [*sim, *APC_OBJECTS])
    # sim's mug is LVIS's mug (not added again); its domino is new.
    assert vocab.entries[vocab.naming("mug")].source == "lvis_v1"
    assert vocab.entries[vocab.naming("domino")].source == "sim"
    assert vocab.names[:2] == ["aerosol_can", "air_conditioner"] and vocab.names[-1] == "woods_extension_cord"


# ---------------------------------------------------------------------------- vocabulary files


def test_yaml_and_text_files_load_names_and_synonyms(tmp_path):
    yml = tmp_path / "v.yaml"
    yml.write_text("- mug\n- {name: teddy_bear, synonyms: [teddy, plush bear], id: 7}\n")
    txt = tmp_path / "v.txt"
    txt.write_text("# my objects\nmug\n\nteddy_bear, teddy, plush bear  # a toy\n")
    for path in (yml, txt):
        vocab = read_vocabulary(path)
        assert vocab.names == ["mug", "teddy_bear"]
        assert vocab.entries[1].synonyms == ("teddy", "plush bear")
        assert vocab.naming("Plush_Bear") == 1 and vocab.naming("TEDDY BEAR") == 1 and vocab.naming("cup") is None


@pytest.mark.parametrize("name, text, message", [
    ("dup.yaml", "- mug\n- cup\n- Mug\n",
     "vocabulary {path}: entry 3 ('Mug') repeats 'mug' of entry 1 ('mug')"),
    ("dup.txt", "mug\ncup, beaker\n\nbeaker\n",
     "vocabulary {path}: line 4 ('beaker') repeats 'beaker' of line 2 ('cup')"),
    ("syn.yaml", "- {name: mug, synonyms: [cup]}\n- {name: cup}\n",
     "vocabulary {path}: entry 2 ('cup') repeats 'cup' of entry 1 ('mug')"),
    ("empty.yaml", "# nothing\n", "vocabulary {path} holds no entries"),
    ("empty.txt", "\n# only a comment\n", "vocabulary {path} holds no entries"),
    ("map.yaml", "mug: [cup]\n", "vocabulary {path} must be a YAML list of names or {{name, synonyms}} entries, got a dict"),
    ("key.yaml", "- {name: mug, synonym: [cup]}\n", "vocabulary {path}: entry 1 has unknown key(s) synonym"),
    ("blank.yaml", "- '  '\n", "vocabulary {path}: entry 1 has an empty name"),
])
def test_a_bad_vocabulary_file_is_refused_in_one_line(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(DataError, match="^" + re.escape(message.format(path=path))):
        read_vocabulary(path)


def test_a_yaml_duplicate_key_and_a_missing_file_are_refused():
    with pytest.raises(ConfigError, match="vocabulary file /no/such.yaml not found.*matcher.vocabulary="):
        read_vocabulary("/no/such.yaml")
    with pytest.raises(DataError, match="entry 2 needs a name"):
        parse_vocabulary(["mug", {"synonyms": ["x"]}], "inline")


def test_merging_keeps_the_first_entry_that_names_a_label():
    first = Vocabulary([VocabularyEntry("mug", ("cup",), "a")], "a")
    second = Vocabulary([VocabularyEntry("cup", (), "b"), VocabularyEntry("bowl", ("mug", "dish"), "b")], "b")
    merged = Vocabulary.merged([first, second], "a+b")
    assert merged.names == ["mug", "bowl"]  # cup is already mug's synonym
    assert merged.entries[1].synonyms == ("dish",)  # bowl keeps only what nobody named before


# ---------------------------------------------------------------------------- labels=auto


def test_auto_pools_each_crops_top_k_scores_by_its_choosers_and_keeps_the_top_m():
    c = np.array([[0.6, 0.8, 0.0, 0.0],    # crop 0: dog, then cat
                  [0.0, 0.0, 1.0, 0.0],    # crop 1: car, then cat (ties at 0: the lowest index)
                  [0.8, 0.6, 0.0, 0.0],    # crop 2: cat, then dog
                  [0.0, 0.0, 0.6, 0.8]])   # crop 3: cup, then car
    # k=1: pool {dog .8, car 1, cat .8, cup .8}; m=2: car, then the lowest index of the .8s (cat).
    assert auto_label_indices(c, per_crop=1, top=2).tolist() == [2, 0]
    # k=2: the same four, cat's score .8 (crop 2), dog .8, car 1, cup .8: m=3 drops cup (index 3).
    assert auto_label_indices(c, per_crop=2, top=3).tolist() == [2, 0, 1]
    assert auto_label_indices(c, per_crop=1, top=10).tolist() == [2, 0, 1, 3]  # fewer pooled than m
    # A label is scored by the crops that chose it, not by any crop: cup's .9 at crop 1 (where it is
    # no top-1) does not count; crop 3 chose it with .8.
    c2 = np.array([[0.0, 0.0, 1.0, 0.9], [0.0, 0.0, 0.6, 0.8]])
    assert auto_label_scores(c2, 1).tolist() == [-np.inf, -np.inf, 1.0, 0.8]
    # Pools of separate crops merge exactly (objm classify pools chunk by chunk).
    assert np.array_equal(np.maximum(auto_label_scores(c[:2], 2), auto_label_scores(c[2:], 2)),
                          auto_label_scores(c, 2))
    assert auto_label_indices(np.zeros((0, 4)), 1, 2).tolist() == []


# ---------------------------------------------------------------------------- the matchers on the fake CLIP

LABELS = ["cat", "dog", "car", "cup"]
BASIS = {lab: np.eye(4)[i] for i, lab in enumerate(LABELS)}  # text features: one axis per label


def _crop(key: str, label: str) -> Crop:
    return Crop(image=np.zeros((2, 2, 3), np.uint8), mask=np.ones((2, 2), bool), label=label, instance=key, key=key)


def _problem(fake) -> MatchingProblem:
    fake.TEXTS.update(BASIS)
    fake.IMAGES.update({"t0": [3, 4, 0, 0], "t1": [0, 0, 1, 0], "s0": [4, 3, 0, 0], "s1": [0, 0, 0.6, 0.8]})
    return MatchingProblem(id="p", target=[_crop("t0", "cat"), _crop("t1", "car")],
                           source=[_crop("s0", "cat"), _crop("s1", "car")], labels=["cat", "car"])


def _semfeat(fake, name="fake_semfeat", **kw):
    from objm.registry import create_plugin

    return create_plugin("matcher", name, vocabulary=kw.pop("vocabulary", None), **kw)


@pytest.fixture
def vocab_file(tmp_path):
    path = tmp_path / "four.yaml"
    path.write_text("- cat\n- dog\n- car\n- cup\n")
    return str(path)


def test_vocabulary_mode_scores_every_vocabulary_label_by_hand(fake_clip, vocab_file):
    p = _problem(fake_clip)
    m = _semfeat(fake_clip, labels="vocabulary", vocabulary=vocab_file)
    # C_t = [[.6 .8 0 0], [0 0 1 0]], C_s = [[.8 .6 0 0], [0 0 .6 .8]]: S = C_t C_sᵀ.
    want = [[0.6 * 0.8 + 0.8 * 0.6, 0.0], [0.0, 0.6]]
    np.testing.assert_allclose(m.similarity(p.source, p.target, p.labels), want, atol=1e-6)
    m.prepare([*p.source, *p.target])
    np.testing.assert_allclose(m.similarity_many([p])[0], want, atol=1e-6)
    assert m.vocabulary_labels() == LABELS and m.open_vocabulary.names == LABELS
    stats = m.stats()
    assert stats["label_set"] == "vocabulary" and stats["vocabulary"]["size"] == 4
    assert m.extractor.texts_encoded == 4  # the vocabulary's text, once, when the matcher was built


@pytest.mark.parametrize("k, m_, labels, want", [
    (1, 2, ["car", "cat"], [[0.6 * 0.8, 0.0], [0.0, 0.6]]),
    (2, 3, ["car", "cat", "dog"], [[0.6 * 0.8 + 0.8 * 0.6, 0.0], [0.0, 0.6]]),
])
def test_auto_mode_chooses_labels_from_the_crops_alone_and_scores_over_them(fake_clip, vocab_file, k, m_, labels,
                                                                          want):
    p = _problem(fake_clip)
    m = _semfeat(fake_clip, labels="auto", vocabulary=vocab_file, auto_per_crop=k, auto_top=m_)
    assert m.vocabulary_labels([*p.target, *p.source]) == labels
    unlabelled = [Crop(c.image, c.mask, None, None, c.key) for c in (*p.target, *p.source)]
    assert m.vocabulary_labels(unlabelled) == labels  # no ground truth read
    np.testing.assert_allclose(m.similarity(p.source, p.target, p.labels), want, atol=1e-6)
    m.prepare([*p.source, *p.target])
    np.testing.assert_allclose(m.similarity_many([p])[0], want, atol=1e-6)
    stats = m.stats()
    assert stats["label_set"] == f"auto/top{m_}/per_crop{k}" and stats["auto_problems"] == 2
    assert stats["auto_labels_mean"] == len(labels) and stats["auto_label_coverage"] == 1.0  # cat, car named


def test_discrete_in_the_open_modes_classifies_over_the_vocabulary(fake_clip, vocab_file):
    p = _problem(fake_clip)
    m = _semfeat(fake_clip, labels="vocabulary", vocabulary=vocab_file)
    from objm_plugins.matchers.clip_discrete import ClipDiscreteMatcher

    d = ClipDiscreteMatcher.from_extractor(m.extractor, labels="vocabulary", vocabulary=m.open_vocabulary,
                                           prompts={"_name_": "template", "template": "{}"})
    # argmax over the 4 labels: t0 dog, t1 car, s0 cat, s1 cup: no two alike, so nothing matches.
    assert d.predicted_labels([*p.target, *p.source], LABELS) == ["dog", "car", "cat", "cup"]
    assert d.matcher_assignment(d.similarity(p.source, p.target, p.labels)).tolist() == [-1, -1]
    a = ClipDiscreteMatcher.from_extractor(m.extractor, labels="auto", vocabulary=m.open_vocabulary, auto_per_crop=1,
                                           auto_top=2, prompts={"_name_": "template", "template": "{}"})
    # Y = [car, cat]: t0 cat (.6 > 0), t1 car, s0 cat, s1 car (.6 > 0): both targets find their source.
    assert a.matcher_assignment(a.similarity(p.source, p.target, p.labels)).tolist() == [0, 1]
    assert a.stats()["auto_label_coverage"] == 1.0


def test_open_mode_options_are_checked(fake_clip, vocab_file):
    with pytest.raises(ConfigError, match="matcher.vocabulary=.* is read only with matcher.labels=vocabulary or auto"):
        _semfeat(fake_clip, labels="present", vocabulary=vocab_file)
    with pytest.raises(ConfigError, match="auto_top must be a whole number >= 1, got 0"):
        _semfeat(fake_clip, labels="auto", auto_top=0)
    with pytest.raises(ConfigError, match="labels must be 'present' .* 'vocabulary'"):
        _semfeat(fake_clip, labels="open")
    with pytest.raises(ConfigError, match="labels=present takes the dataset's labels: there is no open vocabulary"):
        _semfeat(fake_clip).vocabulary_labels()


# ---------------------------------------------------------------------------- the text-feature cache


def _text_segments(cache_root):
    import json

    for meta in cache_root.glob("embeddings/*/*/meta.json"):
        if json.loads(meta.read_text())["signature"].get("kind") == "label_text_features":
            return sorted(meta.parent.glob("seg-*.npy"))
    return []


def test_vocabulary_text_is_embedded_once_then_read_from_the_cache_and_recomputed_when_damaged(
        fake_clip, tmp_path, caplog):
    names = [f"label{i}" for i in range(300)]  # more than one step of 256 prompts: two encode calls
    path = tmp_path / "many.txt"
    path.write_text("\n".join(names))
    from objm.runs.progress import RecordingSink, sink_override

    with sink_override(RecordingSink()) as sink:
        first = _semfeat(fake_clip, labels="vocabulary", vocabulary=str(path))
    assert (first.extractor.text_calls, first.extractor.texts_encoded) == (2, 300)
    # The progress stage: started at 0/300, 256 then 300 done, finished.
    stage = [(event, done, total) for event, name, done, total, _ in sink.events if name == "vocabulary texts"]
    assert stage[0] == ("started", 0, 300) and stage[-1] == ("finished", 300, 300)
    assert ("updated", 256, 300) in stage
    want = first.label_features(names)
    again = _semfeat(fake_clip, labels="vocabulary", vocabulary=str(path))
    assert again.extractor.texts_encoded == 0 and again.stats()["text_cache_hits"] == 300
    np.testing.assert_array_equal(again.label_features(names), want)
    (segment,) = _text_segments(tmp_path / "cache")
    segment.write_bytes(b"\0" * segment.stat().st_size)  # zeroed by a power loss
    with caplog.at_level("WARNING", logger="objm.cache"):
        healed = _semfeat(fake_clip, labels="vocabulary", vocabulary=str(path))
    assert healed.extractor.texts_encoded == 300 and healed.stats()["text_cache_hits"] == 0
    assert "failed its integrity check" in caplog.text
    np.testing.assert_allclose(healed.label_features(names), want, atol=1e-7)
    other = _semfeat(fake_clip, labels="vocabulary", vocabulary=str(path), cache=False)
    assert other.extractor.texts_encoded == 300  # cache=false: no cache read


# ---------------------------------------------------------------------------- open-vocabulary classification


def test_open_vocabulary_ranks_count_a_synonym_as_the_class_and_an_unnamed_class_as_wrong():
    vocab = Vocabulary([VocabularyEntry("cup", ("mug",)), VocabularyEntry("bowl"), VocabularyEntry("plate")], "v")
    candidates = vocab.names
    truth = candidate_truth(candidates, vocab, ["mug", "bowl", "duck"])
    assert truth.tolist() == [0, 1, -1]
    scores = np.array([[0.9, 0.1, 0.2], [0.9, 0.5, 0.1], [0.3, 0.2, 0.1]])
    top, rank = rank_predictions(scores, truth)
    assert top.tolist() == [[0, 2, 1], [0, 1, 2], [0, 1, 2]] and rank.tolist() == [1, 2, 0]
    records = [{"key": f"k{i}", "label": lab, "rank": int(r) or None,
                "predictions": [{"label": candidates[j], "score": float(scores[i, j])} for j in top[i]]}
               for i, (lab, r) in enumerate(zip(["mug", "bowl", "duck"], rank))]
    m = summarise_open(records, ["mug", "bowl", "duck"], candidates, vocab)
    assert (m["top1"], m["top5"], m["n_candidates"]) == (1 / 3, 2 / 3, 3)
    assert (m["random_top1"], m["random_top5"]) == (1 / 3, 1.0) and m["unnamed_classes"] == ["duck"]
    # rows mug, bowl, duck, (other); every top-1 is "cup", which names mug.
    assert m["confusion"] == {"classes": ["mug", "bowl", "duck", "(other)"],
                              "matrix": [[1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]]}
    classes = ["mug", "bowl", "duck"]
    assert [verify_open_prediction(r, classes, candidates, vocab) for r in records] == [None, None, None]
    assert verify_open_prediction({**records[0], "rank": 2}, classes, candidates, vocab) == \
        "rank does not follow from the predictions"
    assert verify_open_prediction({**records[2], "rank": 1}, classes, candidates, vocab) == "rank out of range"
