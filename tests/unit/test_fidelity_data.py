"""Paper fidelity of the data side (issue 12, points 5-7 and the presets).

- CLIP++ (Table II): the paper's four formats × the shipped ~5 descriptions per APC object,
  exact strings; the CLIP row's product names as written; CLIP+ one description per object.
- APC predicted masks: each object's own threshold, read as the APC toolbox does
  (``runEval.m``: ``double(mask)./65535 > dlmread('masks/<object>.thresh.txt')``).
- Crop geometry: square padding keeps an elongated object whole through a resize +
  centre crop; the plain box loses most of it (pixel counts by hand).
- Presets: Table I/II/III compose to the paper's choices (a changed default fails here).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf

from objm.method.cropping import check_crop_options, crop_from_mask, square_window
from objm.errors import ConfigError
from objm.registry import create_plugin
from objm_datasets.apc import DESCRIPTIONS_FILE, ApcDataset
from objm_datasets.apc.format import APC_OBJECTS, THRESHOLD_PATTERN, find_scenes, object_masks, read_threshold
from objm_plugins.prompts.ensemble import PAPER_TEMPLATES
from objm_plugins.prompts.template import TemplatePrompts

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"


def _conf(group: str, name: str) -> dict:
    return yaml.safe_load((CONF / group / f"{name}.yaml").read_text())


def _plugin(group: str, name: str, **extra):
    cfg = {k: v for k, v in _conf(group, name).items() if not k.startswith("_")}
    cfg.update(extra)
    return create_plugin("prompts", name, **cfg)


# ------------------------------------------------------------------ point 5: CLIP / CLIP+ / CLIP++ prompts
def test_the_descriptions_file_has_five_short_descriptions_of_each_of_the_39_objects():
    data = yaml.safe_load(DESCRIPTIONS_FILE.read_text())
    assert list(data) == list(APC_OBJECTS)
    for label, descriptions in data.items():
        assert len(descriptions) == 5 == len(set(descriptions)), label
        for d in descriptions:
            # Each brings its own article, agreeing with the next word, so no template doubles one.
            article, word = re.match(r"^(a|an) (\S+)", d).groups()
            assert article == ("an" if word[0].lower() in "aeiou" else "a"), d
            assert "_" not in d and len(d.split()) <= 10, d


def test_the_ensemble_is_exactly_four_formats_times_five_descriptions_with_exact_strings():
    assert PAPER_TEMPLATES == ("A picture of a {}", "A picture of a {}, a product", "A {}, a product", "{}")
    assert tuple(_conf("prompts", "apc_ensemble")["templates"]) == PAPER_TEMPLATES
    assert tuple(_conf("prompts", "ensemble")["templates"]) == PAPER_TEMPLATES
    ens = _plugin("prompts", "apc_ensemble")
    assert ens.prompts("crayola_24_ct") == [
        "A picture of a box of crayons", "A picture of a box of crayons, a product",
        "A box of crayons, a product", "a box of crayons",
        "A picture of a yellow and green crayon box", "A picture of a yellow and green crayon box, a product",
        "A yellow and green crayon box, a product", "a yellow and green crayon box",
        "A picture of a box of 24 Crayola crayons", "A picture of a box of 24 Crayola crayons, a product",
        "A box of 24 Crayola crayons, a product", "a box of 24 Crayola crayons",
        "A picture of a small yellow cardboard box of crayons",
        "A picture of a small yellow cardboard box of crayons, a product",
        "A small yellow cardboard box of crayons, a product", "a small yellow cardboard box of crayons",
        "A picture of a box of coloured wax crayons", "A picture of a box of coloured wax crayons, a product",
        "A box of coloured wax crayons, a product", "a box of coloured wax crayons",
    ]
    # "an" descriptions keep theirs: "A {}" + "an Elmer's ..." -> "An Elmer's ...".
    assert "An Elmer's school glue bottle, a product" in ens.prompts("elmers_washable_no_run_school_glue")
    data = yaml.safe_load(DESCRIPTIONS_FILE.read_text())
    for label in APC_OBJECTS:
        prompts = ens.prompts(label)
        assert len(prompts) == 4 * len(data[label]) == 20, label
        assert not any("_" in p for p in prompts)  # the product code never enters (include_label=false)
    # With the product name added it is the 6th description, as written (clean_labels=false).
    with_name = _plugin("prompts", "apc_ensemble", include_label=True)
    assert with_name.prompts("crayola_24_ct")[:4] == [t.format("crayola_24_ct") for t in PAPER_TEMPLATES]
    assert len(with_name.prompts("crayola_24_ct")) == 24


def test_clip_uses_the_product_name_as_written_and_clip_plus_one_description():
    assert TemplatePrompts(clean_labels=False).prompts("crayola_24_ct") == ["A picture of a crayola_24_ct"]
    assert TemplatePrompts().prompts("crayola_24_ct") == ["A picture of a crayola 24 ct"]  # the default cleans
    clip_plus = _plugin("prompts", "apc_descriptions")
    assert clip_plus.prompts("crayola_24_ct") == ["A picture of a box of crayons"]
    assert clip_plus.prompts("elmers_washable_no_run_school_glue") == ["A picture of a bottle of white school glue"]
    assert len(_plugin("prompts", "apc_descriptions", max_descriptions=None).prompts("crayola_24_ct")) == 5
    with pytest.raises(ConfigError, match="max_descriptions=0 must be an integer >= 1"):
        _plugin("prompts", "apc_descriptions", max_descriptions=0)


# ------------------------------------------------------------------ point 6: per-object APC thresholds
def _scene(root: Path, objects: list[str]) -> Path:
    folder = root / "office" / "test" / "shelf" / "scene-0001"
    (folder / "masks").mkdir(parents=True)
    pose = "".join("\t".join(f"{v:15.8e}" for v in row) + "\n" for row in np.eye(4))
    text = "# Environment: shelf\n# Bin ID: A\n# Objects: [" + ",".join(f'"{o}"' for o in objects) + "]\n"
    for f in range(2):
        text += f"\n# Camera-to-world extrinsic matrix (camera pose) for frame-{f:06d}\n{pose}"
    (folder / "cam.info.txt").write_text(text)
    return folder


def test_each_object_uses_its_own_threshold_file_as_the_toolbox_reads_it(tmp_path):
    a, b = "crayola_24_ct", "kleenex_tissue_box"
    folder = _scene(tmp_path, [a, b])
    # 16-bit confidence maps: a 2×4 strip of values, the same for both objects.
    conf = np.array([[0.1, 0.25, 0.5, 0.75], [0.9, 0.35, 0.65, 1.0]])
    stored = np.round(conf * 65535).astype(np.uint16)
    for f in range(2):
        for o in (a, b):
            cv2.imwrite(str(folder / "masks" / f"frame-{f:06d}.{o}.mask.png"), stored)
    (folder / "masks" / f"{a}.thresh.txt").write_text("0.3\n")  # as dlmread reads it: one number
    (folder / "masks" / f"{b}.thresh.txt").write_text("7.0000000e-01\n")
    assert read_threshold(folder / "masks" / f"{a}.thresh.txt") == 0.3
    scene = find_scenes(tmp_path)[0]
    pattern = "masks/frame-{frame:06d}.{object}.mask.png"
    masks = object_masks(scene, 0, pattern, threshold_pattern=THRESHOLD_PATTERN)
    # By hand: value/65535 > 0.3, and > 0.7.
    assert masks[a].tolist() == [[False, False, True, True], [True, True, True, True]]
    assert masks[b].tolist() == [[False, False, False, True], [True, False, False, True]]
    # One global raw threshold (the old way) gives both objects the same mask.
    one = object_masks(scene, 0, pattern, threshold=int(0.3 * 65535))
    assert (one[a] == one[b]).all()


def test_the_dataset_reads_per_object_thresholds_and_names_a_missing_file(tmp_path):
    a, b = "crayola_24_ct", "kleenex_tissue_box"
    folder = _scene(tmp_path, [a, b])
    h, w = 40, 60
    for f in range(2):
        cv2.imwrite(str(folder / f"frame-{f:06d}.color.png"), np.full((h, w, 3), 90, np.uint8))
        for o, x in ((a, 0), (b, 30)):
            m = np.zeros((h, w), np.uint16)
            m[5:25, x:x + 20] = 40000  # 0.61 of full confidence: above 0.5, below 0.7
            m[25:35, x:x + 20] = 60000  # 0.92: above both
            cv2.imwrite(str(folder / "masks" / f"frame-{f:06d}.{o}.mask.png"), m)
    (folder / "masks" / f"{a}.thresh.txt").write_text("0.5")
    (folder / "masks" / f"{b}.thresh.txt").write_text("0.7")
    opts = dict(mask_pattern="masks/frame-{frame:06d}.{object}.mask.png", threshold_pattern=THRESHOLD_PATTERN,
                min_area=100, padding=0.0, cache=False)
    crops = {c.label: c for c in ApcDataset(root=tmp_path, **opts).labelled_crops(0)}
    assert crops[a].area == 30 * 20 and crops[b].area == 10 * 20  # b's 0.61 rows are below its 0.7
    assert re.fullmatch(rf"apc:office/test/shelf/scene-0001/frame-00000[01]/{a}\|pad=0,bg=keep\|masks=[0-9a-f]{{8}}",
                        crops[a].key)  # other masks are other crops: another embedding-cache key
    with pytest.raises(ConfigError, match="threshold_pattern=.*per-object masks"):
        ApcDataset(root=tmp_path, threshold_pattern=THRESHOLD_PATTERN, cache=False)
    (folder / "masks" / f"{b}.thresh.txt").unlink()
    failures = [c for c in ApcDataset(root=tmp_path, **opts).labelled_crops(0) if not hasattr(c, "area")]
    assert failures and all(Path(f.path).name == f"{b}.thresh.txt" for f in failures)


# ------------------------------------------------------------------ point 7: crop geometry
def _centre_square_area(mask: np.ndarray) -> int:
    """Object pixels a shorter-side resize + centre crop keeps, in crop pixels: the middle square."""
    h, w = mask.shape
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    return int(mask[y0:y0 + s, x0:x0 + s].sum())


def test_square_padding_keeps_an_elongated_object_whole_through_the_centre_crop():
    image = np.zeros((300, 400, 3), np.uint8)
    mask = np.zeros((300, 400), bool)
    mask[145:155, 100:300] = True  # a 10×200 "fork": 2,000 pixels
    image[mask] = 255
    box = crop_from_mask(image, mask, key="k", padding=0.1)
    sq = crop_from_mask(image, mask, key="k", padding=0.1, square=True)
    # pad = 10 % of 200 = 20 on every side: the box is 50×240; the square 240×240.
    assert box.image.shape[:2] == (50, 240) and sq.image.shape[:2] == (240, 240)
    assert box.area == sq.area == 2000
    # The centre crop of the box keeps its middle 50 columns of 200: 10 × 50 = 500 pixels.
    assert _centre_square_area(box.mask) == 500
    assert _centre_square_area(sq.mask) == 2000
    # Through a real resize (shorter side 224, nearest) + 224 centre crop the same holds.
    for crop, kept in ((box, 0.25), (sq, 1.0)):
        h, w = crop.mask.shape
        s = 224 / min(h, w)
        resized = cv2.resize(crop.mask.astype(np.uint8), (round(w * s), round(h * s)), interpolation=cv2.INTER_NEAREST)
        assert _centre_square_area(resized.astype(bool)) / resized.sum() == pytest.approx(kept, abs=0.01)
    # The square's pixels are the image's (none beyond it here): the object sits centred.
    assert (sq.image[sq.mask] == 255).all() and sq.mask[115:125, 20:220].all()


def test_square_padding_shifts_inside_the_image_and_fills_only_beyond_it():
    image = np.full((60, 80, 3), 7, np.uint8)
    mask = np.zeros((60, 80), bool)
    mask[2:6, 0:30] = True  # at the top-left corner: the square shifts down, not out
    sq = crop_from_mask(image, mask, key="k", padding=0.0, square=True)
    assert sq.image.shape[:2] == (30, 30) and (sq.image == 7).all() and sq.mask[2:6, 0:30].all()
    assert square_window(2, 6, 30, 60) == (0, 30) and square_window(40, 58, 30, 60) == (30, 60)
    wide = np.zeros((60, 80), bool)
    wide[20:30, 0:80] = True  # longer than the image is tall: 80×80, 10 rows of fill above and below
    sq = crop_from_mask(image, wide, key="k", padding=0.0, square=True, background=[1, 2, 3])
    assert sq.image.shape[:2] == (80, 80) and sq.area == 800
    assert (sq.image[:10] == [1, 2, 3]).all() and (sq.image[70:] == [1, 2, 3]).all()
    assert (crop_from_mask(image, wide, key="k", padding=0.0, square=True).image[:10] == 0).all()
    with pytest.raises(ConfigError, match="square='yes' must be true or false"):
        check_crop_options(padding=0.1, background="keep", square="yes")


def test_every_dataset_config_documents_the_square_option_default_false():
    for name in ("sim", "lvis", "apc", "folder"):
        assert _conf("dataset", name)["square"] is False, name


# ------------------------------------------------------------------ presets
def _compose(command: str, overrides: list[str]):
    from objm.config.compose import compose

    return compose(command, overrides)


@pytest.mark.parametrize("name", ["table1_apc", "table2_prompts"])
def test_table_presets_select_the_papers_choices(name):
    cfg = _compose("classify" if name == "table2_prompts" else "run", [f"experiment={name}"])
    d = cfg.dataset
    assert (d._name_, d.mask_pattern, d.threshold_pattern, d.min_area) == (
        "apc", "segm/frame-{frame:06d}.segm.png", None, 200)
    assert (d.padding, d.background, d.square) == (0.1, "keep", False)
    assert (cfg.prompts._name_, cfg.prompts.template, cfg.prompts.clean_labels) == ("template", "A picture of a {}",
                                                                                   False)
    if name == "table1_apc":
        assert cfg.assigner._name_ == "hungarian"


def test_table2_rows_compose_to_the_papers_prompts():
    rows = {}
    for prompts in ("template", "apc_descriptions", "apc_ensemble"):
        cfg = _compose("classify", ["experiment=table2_prompts", f"prompts={prompts}"])
        node = {k: v for k, v in OmegaConf.to_container(cfg.prompts).items() if not k.startswith("_")}
        rows[prompts] = create_plugin("prompts", prompts, **node).prompts("crayola_24_ct")
    assert rows["template"] == ["A picture of a crayola_24_ct"]
    assert rows["apc_descriptions"] == ["A picture of a box of crayons"]
    assert len(rows["apc_ensemble"]) == 20 and rows["apc_ensemble"][:2] == [
        "A picture of a box of crayons", "A picture of a box of crayons, a product"]


def test_table1_lvis_and_table3_presets_pin_their_crop_and_prompt_choices():
    lvis = _compose("run", ["experiment=table1_lvis"])
    assert (lvis.dataset.min_area, lvis.dataset.padding, lvis.dataset.square) == (1024, 0.1, False)
    assert (lvis.prompts.template, lvis.prompts.clean_labels, lvis.assigner._name_) == (
        "A picture of a {}", True, "hungarian")
    sim = _compose("rearrange", ["experiment=table3_sim"])
    assert (sim.segmenter.padding, sim.segmenter.background, sim.assigner._name_) == (0.1, "keep", "hungarian")
    # A matcher chosen on the command line composes with every preset (presets set no matcher keys).
    for matcher in ("colour_hist", "clip_discrete", "clip_semfeat", "random"):
        assert _compose("run", ["experiment=table1_apc", f"matcher={matcher}"]).matcher._name_ == matcher


def test_a_sweep_over_square_gives_two_report_rows_named_by_the_option(tmp_path):
    from rich.console import Console

    from objm.reports.collect import MergedRun, RunEntry
    from objm.reports.table import build_table, to_markdown, to_rich

    runs = []
    for square, correct in ((False, 6), (True, 8)):
        results = {"command": "run", "choices": {"matcher": "colour_hist", "dataset": "sim"}, "setting": "same_instance/easy",
                   "n_way": 4, "metrics": {"accuracy": correct / 10, "correct": correct, "valid": 10}}
        config = {"matcher": {"_name_": "colour_hist"}, "dataset": {"_name_": "sim", "square": square}}
        runs.append(MergedRun(runs=[RunEntry(tmp_path / str(square), results, config, None)],
                              metrics=results["metrics"], n_problems=10))
    table = build_table(runs)
    assert table.rows == ["colour_hist [dataset.square=False]", "colour_hist [dataset.square=True]"]
    assert "| colour_hist [dataset.square=True] | 80.0" in to_markdown(table)
    console = Console(width=120, record=True)
    console.print(to_rich(table))
    assert "colour_hist [dataset.square=False]" in console.export_text()  # not eaten as rich markup


PAPER_FIDELITY = {"clip_discrete_rule": "paper", "semfeat_present": "both", "colour_hist_pixels": "crop",
                  "precision": "fp32"}


@pytest.mark.parametrize("command,name", [("run", "table1_apc"), ("run", "table1_lvis"), ("rearrange", "table3_sim")])
def test_presets_pin_the_matchers_own_paper_choices_for_every_matcher(command, name):
    from omegaconf import OmegaConf

    from objm.io.strict_yaml import load_yaml

    # The preset file itself names the choices (not only base.yaml's defaults) ...
    raw = load_yaml(Path(__file__).resolve().parents[2] / "conf" / "experiment" / f"{name}.yaml")
    assert raw["fidelity"] == PAPER_FIDELITY
    # ... and every matcher of a sweep reads them.
    expected = {"clip_discrete": {"rule": "paper", "present": "both"}, "clip_semfeat": {"present": "both"},
                "colour_hist": {"pixels": "crop"}}
    for matcher, keys in expected.items():
        cfg = _compose(command, [f"experiment={name}", f"matcher={matcher}"])
        resolved = OmegaConf.to_container(cfg.matcher, resolve=True)
        assert {k: resolved[k] for k in keys} == keys
    # A deviation is explicit: through the block, or one matcher's own key.
    cfg = _compose(command, [f"experiment={name}", "matcher=clip_discrete", "fidelity.clip_discrete_rule=hungarian"])
    assert OmegaConf.to_container(cfg.matcher, resolve=True)["rule"] == "hungarian"
    cfg = _compose(command, [f"experiment={name}", "matcher=colour_hist", "matcher.pixels=mask"])
    assert cfg.matcher.pixels == "mask"
