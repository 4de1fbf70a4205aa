"""dataset=lvis: the paper's LVIS rules, the prepare step, bad input, and the CLI run on a fixture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import read_jsonl
from lvis_fixture import expected_kept, make_lvis

from objm.errors import ConfigError, DataError
from objm.types import ProblemFailure
from objm_datasets.lvis import index as lvis_index
from objm_datasets.lvis import LvisDataset, default_classes, read_class_list

CLASSES = default_classes()
# pycocotools 2.0.x calls np.array(copy=False) (its own NumPy 2 migration, not ours to fix).
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy keyword")


def _override(names: list[str]) -> str:
    """A Hydra override value for a class list: names with parentheses must be quoted."""
    return "[" + ",".join(f"'{n}'" for n in names) + "]"


@pytest.fixture(scope="module")
def fixture(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("lvis")
    return {"root": root, **make_lvis(root, classes=CLASSES)}


@pytest.fixture(scope="module")
def ds(fixture: dict) -> LvisDataset:
    return LvisDataset(root=fixture["root"], n_way=8, n_problems=30, show_progress=False)


def _kept(ds: LvisDataset) -> dict[tuple[int, str], int]:
    idx = ds.index
    return {(int(idx.image_id[idx.image_idx[r]]), idx.classes[idx.class_of[r]]): int(idx.ann_id[r])
            for r in range(len(idx))}


def test_shipped_classes_are_40_distinct_names_with_the_rule_beside_them() -> None:
    from objm.paths import config_dir

    assert len(CLASSES) == 40 == len(set(CLASSES))
    text = (config_dir() / "dataset" / "lvis.yaml").read_text()
    assert text.startswith("_name_: lvis") and "Rule:" in text and "image_count" in text
    assert {"bottle", "cup", "mug", "banana", "remote_control", "cellular_telephone", "orange_(fruit)"} <= set(CLASSES)


def test_index_applies_area_and_first_instance_rules(fixture: dict, ds: LvisDataset) -> None:
    kept = _kept(ds)
    assert kept == expected_kept(fixture["data"], CLASSES)
    ids = set(kept.values())
    assert fixture["dropped_small"] not in ids and fixture["kept_after_small"] in ids  # area rule before "first"
    assert fixture["dropped_second"] not in ids and fixture["kept_first"] in ids  # lowest id of the class wins
    assert ds.index.meta["per_class"]["bottle"] == len(ds.index.by_class[CLASSES.index("bottle")])


def test_polygon_and_both_rle_forms_decode_to_the_annotated_area(fixture: dict, ds: LvisDataset) -> None:
    anns = {a["id"]: a for a in fixture["data"]["annotations"]}
    kinds = set()
    for row in range(0, len(ds.index), 7):
        ann = anns[int(ds.index.ann_id[row])]
        seg = ann["segmentation"]
        kinds.add("polygon" if isinstance(seg, list) else type(seg["counts"]).__name__)
        crop = ds.crop(row)
        assert crop.area == int(ann["area"]) and crop.key == f"lvis:ann/{ann['id']}"
    assert kinds == {"polygon", "list", "str"}


def test_problem_rules(ds: LvisDataset) -> None:
    for i in range(ds.n_problems):
        p = ds.problem(i, seed=3)
        assert p.match_by == "label" and p.labels == CLASSES
        src, tgt = [c.label for c in p.source], [c.label for c in p.target]
        assert len(set(tgt)) == 8 and sorted(src) == sorted(tgt)  # n_way labels, one crop each side
        assert not {c.key for c in p.source} & {c.key for c in p.target}  # no crop on both sides
        s_img = dict(zip(src, p.meta["source_images"]))
        t_img = dict(zip(tgt, p.meta["target_images"]))
        assert all(s_img[label] != t_img[label] for label in tgt)  # the two crops come from two images


def _plan_one_draw_at_a_time(ds: LvisDataset, index: int, seed: int):
    """The plan as objm drew it before its draws were batched (an independent formulation):
    every problem a user has run stays the same problem."""
    from objm_datasets.lvis.dataset import PROBLEM_VERSION

    rng = np.random.default_rng([PROBLEM_VERSION, int(seed) & 0xFFFFFFFFFFFFFFFF, int(index), ds.n_way,
                                 ds._fingerprint])
    chosen = rng.choice(ds._usable, size=ds.n_way, replace=False)
    source, target = [], []
    for k in chosen:
        rows = ds.index.by_class[int(k)]
        a = int(rng.integers(len(rows)))
        b = int(rng.integers(len(rows) - 1))
        b += b >= a
        source.append(int(rows[a]))
        target.append(int(rows[b]))
    order = rng.permutation(ds.n_way)
    return [source[int(j)] for j in order], target, [ds.index.classes[int(k)] for k in chosen]


def test_problems_are_the_ones_drawn_one_draw_at_a_time(ds: LvisDataset) -> None:
    for seed in (0, 3):
        for i in range(ds.n_problems):
            plan = ds.plan(i, seed)
            assert (plan.source, plan.target, plan.labels) == _plan_one_draw_at_a_time(ds, i, seed)


def test_problems_depend_only_on_seed_and_index(ds: LvisDataset) -> None:
    keys = lambda p: ([c.key for c in p.source], [c.key for c in p.target])  # noqa: E731
    a = [keys(p) for p in ds.problems(5)]
    assert a == [keys(p) for p in ds.problems(5)]
    assert a != [keys(p) for p in ds.problems(6)]
    assert keys(ds.problem(17, 5)) == a[17]  # random access = sequential
    skipped = {ds.problem_id(i) for i in range(0, 30, 2)}
    rest = list(ds.problems(5, skip=skipped))
    assert [p.id for p in rest] == [ds.problem_id(i) for i in range(1, 30, 2)]
    assert [keys(p) for p in rest] == a[1::2]


def test_skipped_problems_read_no_image(fixture: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    d = LvisDataset(root=fixture["root"], n_problems=30, crop_cache=False, show_progress=False)
    out = list(d.problems(0, skip={d.problem_id(i) for i in range(29)}))
    assert [p.id for p in out] == [d.problem_id(29)]
    assert d.crops_cut == 16 and d.images_read <= 16


def test_crop_cache_gives_the_same_crops(fixture: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    cached = LvisDataset(root=fixture["root"], show_progress=False)
    fresh = LvisDataset(root=fixture["root"], crop_cache=False, show_progress=False)
    for row in (0, 5, 50):
        cut, hit, plain = cached.crop(row), cached.crop(row), fresh.crop(row)
        for a in (cut, hit):
            assert a.key == plain.key and np.array_equal(a.image, plain.image) and np.array_equal(a.mask, plain.mask)
    assert (cached.crops_cut, cached.crop_cache_hits) == (3, 3)


def test_background_fill_and_padding_change_the_key(fixture: dict) -> None:
    d = LvisDataset(root=fixture["root"], background=[0, 0, 0], padding=0.0, show_progress=False)
    crop = d.crop(0)
    assert crop.key.startswith(f"lvis:ann/{int(d.index.ann_id[0])}?") and (crop.image[~crop.mask] == 0).all()


def test_later_runs_load_the_index_without_parsing_json(fixture: dict, ds: LvisDataset,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    assert ds.index_file is not None and ds.index_file.parent == fixture["root"] / ".objm-index"

    def boom(*a, **k):
        raise AssertionError("the annotation JSON was parsed again")

    monkeypatch.setattr(lvis_index, "stream_top_level", boom)
    again = LvisDataset(root=fixture["root"], show_progress=False)
    assert again.index_status == "loaded" and _kept(again) == _kept(ds)
    with pytest.raises(AssertionError, match="parsed again"):  # another rule is another index
        LvisDataset(root=fixture["root"], min_area=2000, show_progress=False)


def test_unwritable_data_folder_keeps_the_index_in_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "ro"
    make_lvis(root, classes=CLASSES[:10], n_images=6)
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))
    (root / ".objm-index").write_text("a file where the index folder would go: writing there fails")
    d = LvisDataset(root=root, classes=CLASSES[:10], n_way=2, show_progress=False)
    assert d.index_status == "built" and d.index_file is not None and (tmp_path / "cache") in d.index_file.parents
    assert LvisDataset(root=root, classes=CLASSES[:10], n_way=2, show_progress=False).index_status == "loaded"


def test_val_split_reads_images_from_the_folder_in_coco_url(tmp_path: Path) -> None:
    make_lvis(tmp_path, classes=CLASSES[:10], split="val", n_images=8)
    d = LvisDataset(root=tmp_path, split="val", classes=CLASSES[:10], n_way=4, n_problems=3, show_progress=False)
    assert {f.split("/")[0] for f in d.index.image_file} == {"train2017", "val2017"}
    assert all(not isinstance(p, ProblemFailure) for p in d.problems(0))


def test_user_class_list_from_a_list_or_a_file(tmp_path: Path) -> None:
    (tmp_path / "mine.txt").write_text("# my classes\nmug\nbottle  # a comment\n\n")
    (tmp_path / "mine.yaml").write_text("classes: [mug, bottle]\n")
    assert read_class_list(tmp_path / "mine.txt") == read_class_list(str(tmp_path / "mine.yaml")) == ["mug", "bottle"]
    assert read_class_list(["cup"]) == ["cup"] and read_class_list(None) == CLASSES
    with pytest.raises(ConfigError, match="non-empty list"):
        read_class_list([])


def test_unknown_class_is_one_line_naming_it(fixture: dict) -> None:
    with pytest.raises(ConfigError) as err:
        LvisDataset(root=fixture["root"], classes=["mug", "bottel"], show_progress=False)
    msg = str(err.value)
    assert "'bottel'" in msg and "'bottle'" in msg and str(fixture["json"]) in msg and "\n" not in msg
    with pytest.raises(ConfigError, match="synonym of 'orange_.fruit.'"):
        lvis_index.resolve_classes(["orange"], [{"id": 1, "name": "orange_(fruit)", "synonyms": ["orange"]}],
                                   Path("x.json"))


def test_missing_root_or_annotations_say_which_fetch_to_run(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"objm data fetch lvis --root .*nowhere"):
        LvisDataset(root=tmp_path / "nowhere")
    with pytest.raises(DataError, match=r"lvis_v1_val.json not found .*objm data fetch lvis --root .* --split val"):
        LvisDataset(root=tmp_path, split="val")
    with pytest.raises(DataError, match="dataset.root is not set"):
        LvisDataset()
    with pytest.raises(ConfigError, match="split='test'"):
        LvisDataset(root=tmp_path, split="test")


@pytest.mark.parametrize("text, needle", [
    ('{"annotations": [{"id": 1, ', "malformed JSON at byte"),
    ('[1, 2]', "not a JSON object"),
    ('{"images": [], "categories": []}', "no 'annotations' list"),
    ('{"annotations": [{"id": 1}], "images": [], "categories": []}', "no 'image_id' field"),
])
def test_malformed_annotation_file_is_one_line_naming_it(tmp_path: Path, text: str, needle: str) -> None:
    (tmp_path / "lvis_v1_train.json").write_text(text)
    with pytest.raises(DataError) as err:
        LvisDataset(root=tmp_path, show_progress=False)
    assert needle in str(err.value) and "lvis_v1_train.json" in str(err.value) and "\n" not in str(err.value)


def test_too_few_classes_for_n_way(fixture: dict) -> None:
    with pytest.raises(ConfigError, match="n_way=9 but only 8"):
        LvisDataset(root=fixture["root"], classes=CLASSES[:8], n_way=9, show_progress=False)


def test_missing_image_is_a_problem_failure_with_its_path(tmp_path: Path) -> None:
    info = make_lvis(tmp_path, classes=CLASSES[:10], n_images=8)
    victim = tmp_path / info["data"]["images"][0]["coco_url"].split("/", 3)[-1]
    victim.unlink()
    (tmp_path / info["data"]["images"][1]["coco_url"].split("/", 3)[-1]).write_bytes(b"not a jpeg")
    d = LvisDataset(root=tmp_path, classes=CLASSES[:10], n_way=10, n_problems=4, crop_cache=False,
                    show_progress=False)
    out = list(d.problems(0))
    failures = [p for p in out if isinstance(p, ProblemFailure)]
    assert failures and all(f.path and f.path.endswith(".jpg") and f.reason for f in failures)
    assert any(f.path == str(victim) and "missing" in f.reason for f in failures)


def test_objm_run_on_the_fixture_shows_the_rules(fixture: dict, tmp_path: Path, cli) -> None:
    run_dir = tmp_path / "run"
    code, out, err = cli("run", "matcher=colour_hist", "dataset=lvis", f"dataset.root={fixture['root']}",
                         "n_way=8", "n_problems=12", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    records = read_jsonl(run_dir / "problems.jsonl")
    assert len(records) == 12
    kept_ids = set(_kept(LvisDataset(root=fixture["root"], show_progress=False)).values())
    for r in records:
        assert len(set(r["target_labels"])) == 8 and sorted(r["source_labels"]) == sorted(r["target_labels"])
        assert not set(r["source"]) & set(r["target"])
        assert all(k.startswith("lvis:ann/") and int(k.split("/")[1]) in kept_ids for k in r["source"] + r["target"])
        src = dict(zip(r["source_labels"], r["meta"]["source_images"]))
        assert all(src[lab] != img for lab, img in zip(r["target_labels"], r["meta"]["target_images"]))
    results = json.loads((run_dir / "results.json").read_text())
    assert results["dataset"] == "lvis" and results["dataset_stats"]["index"] == "loaded"


@pytest.mark.slow
def test_objm_run_records_missing_images_and_goes_on(tmp_path: Path, cli) -> None:
    root = tmp_path / "data"
    info = make_lvis(root, classes=CLASSES[:10], n_images=10)
    victim = root / info["data"]["images"][3]["coco_url"].split("/", 3)[-1]
    victim.unlink()
    run_dir = tmp_path / "run"
    code, out, err = cli("run", "matcher=colour_hist", "dataset=lvis", f"dataset.root={root}",
                         f"dataset.classes={_override(CLASSES[:10])}", "dataset.crop_cache=false",
                         "n_way=4", "n_problems=20", "max_failure_rate=1.0", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    failures = read_jsonl(run_dir / "failures.jsonl")
    results = json.loads((run_dir / "results.json").read_text())
    assert failures and {f["path"] for f in failures} == {str(victim)}
    assert results["failures"] == len(failures) and results["n_problems"] == 20 - len(failures)
    code, out, err = cli("run", "matcher=colour_hist", "dataset=lvis", f"dataset.root={root}",
                         f"dataset.classes={_override(CLASSES[:10])}", "dataset.crop_cache=false",
                         "n_way=4", "n_problems=20", "max_failure_rate=0.01", f"hydra.run.dir={tmp_path / 'run2'}")
    assert code != 0 and "max_failure_rate" in err


# ---------------------------------------------------------------------------------------- objm data fetch lvis
def _publish(tmp_path: Path, classes: list[str]) -> tuple[Path, dict]:
    """The fixture as the servers publish it: the zipped JSON and COCO's image folders."""
    import zipfile

    src = tmp_path / "src"
    info = make_lvis(src, classes=classes, n_images=12)
    www = tmp_path / "www"
    (www / "LVIS").mkdir(parents=True)
    with zipfile.ZipFile(www / "LVIS" / "lvis_v1_train.json.zip", "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(info["json"], "lvis_v1_train.json")
    (src / "train2017").rename(www / "train2017")
    return www, info


def test_fetch_downloads_resumes_and_gives_what_dataset_lvis_reads(tmp_path: Path, cli,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    from http_fixture import LocalServer

    import objm.io.download

    monkeypatch.setattr(objm.io.download, "_CHUNK", 4096)  # small reads, so a cut lands mid-file
    www, info = _publish(tmp_path, CLASSES)
    wanted = CLASSES[:6]  # a subset: only the images holding one of these are needed
    dest = tmp_path / "data"
    with LocalServer(www) as server:
        args = ("data", "fetch", "lvis", "--root", str(dest), f"classes=[{','.join(wanted)}]", "retries=0",
                f"annotations_url={server.url}/LVIS/lvis_v1_{{split}}.json.zip", f"images_url={server.url}",
                "workers=2")
        zip_size = (www / "LVIS" / "lvis_v1_train.json.zip").stat().st_size
        server.state.drop_after["LVIS/lvis_v1_train.json.zip"] = zip_size // 2
        code, out, err = cli(*args)  # 1: the annotation download is cut off halfway
        assert code != 0 and "lvis_v1_train.json.zip" in err and "rerun" in err
        assert (dest / "lvis_v1_train.json.zip.part").stat().st_size == zip_size // 2
        needed = sorted(f for f in expected_files(info["data"], wanted))
        server.state.drop_after[needed[0]] = 1000
        code, out, err = cli(*args)  # 2: resumes the zip; one image is cut off
        assert code != 0 and f"1 of {len(needed)} LVIS images" in err, err
        assert ("LVIS/lvis_v1_train.json.zip", f"bytes={zip_size // 2}-") in server.state.requests
        code, out, err = cli(*args)  # 3: resumes that image; the rest are already there
        assert code == 0, err
        assert "downloaded: 1" in out and f"present: {len(needed) - 1}" in out
        assert (needed[0], "bytes=1000-") in server.state.requests
    got = sorted(str(p.relative_to(dest)) for p in dest.rglob("*.jpg"))
    assert got == needed and len(needed) < len(info["data"]["images"])
    assert all((dest / f).read_bytes() == (www / f).read_bytes() for f in needed)
    assert not list(dest.rglob("*.part")) and not (dest / "lvis_v1_train.json.zip").exists()
    d = LvisDataset(root=dest, classes=wanted, n_way=6, n_problems=5, show_progress=False)
    assert d.index_status == "loaded"  # the fetch prepared it
    assert all(not isinstance(p, ProblemFailure) for p in d.problems(0))


def expected_files(data: dict, classes: list[str]) -> set[str]:
    """Image files (``train2017/<file>``) holding a kept instance of ``classes``."""
    urls = {img["id"]: img["coco_url"] for img in data["images"]}
    return {"/".join(urls[i].split("/")[-2:]) for i, _ in expected_kept(data, classes)}


def test_fetch_of_a_dataset_without_fetch_or_with_a_bad_option(cli, toy_plugins, tmp_path: Path) -> None:
    code, _, err = cli("data", "fetch", "toy", "--root", str(tmp_path))
    assert code != 0 and "nothing to fetch" in err and err.count("\n") == 1
    code, _, err = cli("data", "fetch", "lvis", "--root", str(tmp_path), "colour=red")
    assert code != 0 and "no option 'colour'" in err
    code, _, err = cli("data", "fetch", "lvis", "--root", str(tmp_path), "noequals")
    assert code != 0 and "KEY=VALUE" in err
