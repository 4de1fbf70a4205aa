"""``objm data crops``: a dataset's crops written as the crop folder ``crops=DIR`` reads back, by value."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from folder_fixture import build_folder
from objm.embedding.crop_export import MANIFEST, export_crops
from objm.embedding.crops import CropSource, crop_source, folder_crops
from objm.errors import ConfigError, DataError
from objm.types import Crop


def _crop(label: str, key: str, seed: int, shape=(17, 23)) -> Crop:
    rng = np.random.default_rng(seed)
    mask = rng.random(shape) > 0.4  # an irregular mask, not a box
    return Crop(image=rng.integers(0, 256, (*shape, 3), dtype=np.uint8), mask=mask, label=label,
                instance=f"{label}/{seed}", key=key)


def _source(crops: list[Crop], classes: list[str], fail_after: int | None = None) -> CropSource:
    def gen(skip):
        for i, c in enumerate(crops):
            if fail_after is not None and i == fail_after:
                raise KeyboardInterrupt  # a killed export
            yield c

    return CropSource(classes=classes, crops=gen, name="test")


def _read_back(folder: Path) -> dict[str, Crop]:
    """The folder's crops by their source key (crops.csv maps file → key)."""
    with (folder / MANIFEST).open(encoding="utf-8") as fh:
        rows = {r["file"]: r for r in csv.DictReader(fh)}
    back = folder_crops(folder)
    return {rows[c.key.removeprefix("crops:")]["key"]: c for c in back.crops(set())}


def test_written_crops_read_back_with_the_same_labels_pixels_and_masks(tmp_path):
    crops = [_crop("mug", "ds:0/a", 1), _crop("bowl", "ds:0/b", 2, (9, 31)), _crop("mug", "ds:1/a", 3),
             _crop("teddy_bear", "ds:1/b", 4)]
    result = export_crops(_source(crops, ["mug", "bowl", "teddy_bear"]), tmp_path / "out")
    assert result.per_class == {"mug": 2, "bowl": 1, "teddy_bear": 1} and result.n_crops == 4
    assert sorted(p.name for p in (tmp_path / "out" / "mug").iterdir()) == [
        "0000.mask.png", "0000.png", "0001.mask.png", "0001.png"]
    assert folder_crops(tmp_path / "out").classes == ["bowl", "mug", "teddy_bear"]
    back = _read_back(tmp_path / "out")
    assert set(back) == {c.key for c in crops}
    for c in crops:
        got = back[c.key]
        assert got.label == c.label
        assert got.image.dtype == np.uint8 and np.array_equal(got.image, c.image)
        assert got.mask.dtype == bool and np.array_equal(got.mask, c.mask)
    with (tmp_path / "out" / MANIFEST).open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0] == {"file": "mug/0000.png", "label": "mug", "instance": "mug/1", "key": "ds:0/a"}
    assert not list(tmp_path.glob(".out.part-*"))


def test_per_class_keeps_the_first_crops_of_each_class_and_stops_once_all_are_full(tmp_path):
    crops = [_crop("a", f"k{i}", i) for i in range(3)] + [_crop("b", "k3", 3), _crop("b", "k4", 4)]
    looked = []
    result = export_crops(_source(crops, ["a", "b"]), tmp_path / "out", per_class=2, advance=looked.append)
    assert result.per_class == {"a": 2, "b": 2} and len(looked) == 5
    assert set(_read_back(tmp_path / "out")) == {"k0", "k1", "k3", "k4"}
    more = [_crop("a", "x0", 0), _crop("b", "x1", 1)] + [_crop("a", f"y{i}", i) for i in range(5)]
    looked.clear()
    export_crops(_source(more, ["a", "b"]), tmp_path / "one", per_class=1, advance=looked.append)
    assert len(looked) == 2  # both classes full after two crops: nothing more is built


def test_a_folder_with_content_is_refused_and_left_as_it_was(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="is not empty"):
        export_crops(_source([_crop("a", "k", 0)], ["a"]), out)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    (out / "notes.txt").unlink()  # an empty folder is fine
    assert export_crops(_source([_crop("a", "k", 0)], ["a"]), out).n_crops == 1
    with pytest.raises(ConfigError, match="positive integer"):
        export_crops(_source([], ["a"]), tmp_path / "x", per_class=0)


@pytest.mark.parametrize("label", ["a/b", ".hidden", ""])
def test_a_label_that_cannot_be_a_folder_name_is_refused_and_nothing_is_left(tmp_path, label):
    with pytest.raises(DataError, match="cannot be a folder name"):
        export_crops(_source([_crop("ok", "k0", 0), _crop(label, "k1", 1)], ["ok", label]), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_a_killed_export_leaves_no_folder_that_looks_complete(tmp_path):
    crops = [_crop("a", f"k{i}", i) for i in range(4)]
    with pytest.raises(KeyboardInterrupt):
        export_crops(_source(crops, ["a"], fail_after=2), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(DataError, match="nothing to write"):
        export_crops(_source([], ["a"]), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_the_command_writes_the_crops_classify_would_take_from_the_dataset(cli, tmp_path):
    from objm.config.compose import compose

    root = build_folder(tmp_path / "robot")  # masked objects in real scenes, padded crops
    out = tmp_path / "crops"
    code, stdout, err = cli("data", "crops", "dataset=folder", f"dataset.root={root}", "--out", str(out))
    assert code == 0, err
    # The dataset's own crops, as objm classify reads them from the same overrides.
    cfg = compose("classify", ["dataset=folder", f"dataset.root={root}"])
    expected = {c.key: c for c in crop_source(cfg, 0).crops(set())}
    back = _read_back(out)
    assert set(back) == set(expected) and len(back) == 10
    for key, c in expected.items():
        assert back[key].label == c.label
        assert np.array_equal(back[key].image, c.image) and np.array_equal(back[key].mask, c.mask)
        assert 0 < c.mask.sum() < c.mask.size  # a real mask inside a padded box
    assert "objm data crops: 10 crops of 3 classes from folder" in stdout
    assert f"crop folder: {out}" in stdout and f"objm classify crops={out}" in stdout
    counts = {c.label: 0 for c in expected.values()}
    for c in expected.values():
        counts[c.label] += 1
    for label, n in counts.items():
        assert f"│ {label}" in stdout and len(list((out / label).glob("*.mask.png"))) == n
    code, _, err = cli("data", "crops", "dataset=folder", f"dataset.root={root}", "--out", str(out))
    assert code == 2 and "is not empty" in err and f"rm -r {out}" in err


def test_the_command_keeps_per_class_crops_and_refuses_a_bad_count(cli, toy_plugins, tmp_path):
    out = tmp_path / "toy"
    code, _, err = cli("data", "crops", "dataset=toy", "n_problems=3", "n_way=4", "--per-class", "1",
                       "--out", str(out))
    assert code == 0, err
    back = folder_crops(out)
    crops = list(back.crops(set()))
    assert len(crops) == len(back.classes) and all(c.key.endswith("/0000.png") for c in crops)
    code, _, err = cli("data", "crops", "dataset=toy", "--per-class", "0", "--out", str(tmp_path / "z"))
    assert code == 2 and "--per-class" in err and not (tmp_path / "z").exists()
    code, _, err = cli("data", "crops", "dataset=toy")
    assert code == 2 and err.strip() == ("error: objm data crops needs --out DIR, the crop folder to create — "
                                         "e.g. objm data crops dataset=sim n_problems=10 --out my_crops")
    code, stdout, err = cli("data", "crops", "dataset=toy", "n_way=2", "--cfg", "job", "--package", "dataset",
                            "--resolve")  # the config it would export from, and nothing written
    assert code == 0, err
    assert "_name_: toy" in stdout and any(line.startswith("n_way: 2") for line in stdout.splitlines())


@pytest.mark.slow
def test_sim_crops_round_trip_and_classify_reads_the_folder(cli, tiny_clip, tmp_path):
    from objm.config.compose import compose
    from tiny_models import TINY_CLIP_OVERRIDES

    sim = ["dataset=sim", "n_problems=2", "n_way=4", "dataset.image_size=[160,120]"]
    out = tmp_path / "sim_crops"
    code, _, err = cli("data", "crops", *sim, "--out", str(out))
    assert code == 0, err
    expected = {c.key: c for c in crop_source(compose("classify", sim), 0).crops(set())}
    back = _read_back(out)
    assert set(back) == set(expected) and len(back) == 16
    assert all(back[k].label == c.label and np.array_equal(back[k].image, c.image)
               and np.array_equal(back[k].mask, c.mask) for k, c in expected.items())
    code, _, err = cli("classify", f"crops={out}", *TINY_CLIP_OVERRIDES, f"hydra.run.dir={tmp_path / 'c'}")
    assert code == 0, err
    results = json.loads((tmp_path / "c" / "results.json").read_text())
    assert results["n_crops"] == 16 and set(results["classes"]) == {c.label for c in expected.values()}
