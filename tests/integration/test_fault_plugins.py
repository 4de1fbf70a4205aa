"""Fault injection for plugins and model files: wrong-shape checkpoints, config values of the
wrong type, an unknown report metric, and prompt tuning with a single class.

Each case is one line naming what is wrong (file, tensor and both shapes; plugin, parameter,
expected type and value), with a non-zero exit code where the CLI is involved.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import pytest
import torch

from conftest import make_fake_distribution
from objm.errors import ConfigError, DataError, PluginError


def _one_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("pybullet build time")]
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


# --------------------------------------------------------------------------- checkpoints
def test_state_dict_mismatch_names_the_tensor_and_both_shapes():
    from objm.weights.checkpoints import state_dict_mismatch

    expected = {"a.weight": torch.zeros(2, 3), "a.bias": torch.zeros(2), "b.weight": torch.zeros(4, 4)}
    assert state_dict_mismatch(expected, dict(expected)) is None
    found = {"a.weight": torch.zeros(3, 2), "a.bias": torch.zeros(2), "b.weight": torch.zeros(4), "c": torch.zeros(1)}
    assert state_dict_mismatch(expected, found) == (
        "tensor a.weight: expected shape (2, 3), found (3, 2) (+1 more of other shapes); 1 unexpected: c")
    assert state_dict_mismatch(expected, {"a.weight": torch.zeros(2, 3), "x": 5}) == (
        "missing 2 tensor(s): a.bias, b.weight; 1 unexpected: x")
    assert state_dict_mismatch({"t": torch.zeros(2)}, {"t": 3}) == "tensor t: expected shape (2,), found int"


def test_load_into_refuses_a_wrong_shape_safetensors_and_leaves_the_module_untouched(tmp_path):
    from safetensors.torch import save_file

    from objm.weights.checkpoints import CheckpointMismatchError, load_into

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 2))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    path = tmp_path / "wrong.safetensors"
    save_file({"0.weight": torch.ones(2, 5), "0.bias": torch.ones(2)}, str(path))
    with pytest.raises(CheckpointMismatchError) as err:
        load_into(net, path, context=f"{path} does not fit the net")
    assert str(err.value) == f"{path} does not fit the net: tensor 0.weight: expected shape (2, 3), found (2, 5)"
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())
    good = tmp_path / "good.safetensors"
    save_file({"0.weight": torch.full((2, 3), 0.5), "0.bias": torch.zeros(2)}, str(good))
    assert torch.equal(load_into(net, good, context="x")[0].weight, torch.full((2, 3), 0.5))


def test_wrong_shape_ggcnn_weights_name_file_tensor_and_shapes(tmp_path):
    from safetensors.torch import save_file

    from objm_robots.grasping.ggcnn import build_ggcnn
    from objm_robots.panda.env import PandaEnv

    state = {k: v.clone() for k, v in build_ggcnn().state_dict().items()}
    state["conv1.weight"] = torch.zeros(16, 1, 9, 9)
    path = tmp_path / "ggcnn_bad.safetensors"
    save_file(state, str(path))
    with pytest.raises(ConfigError) as err:
        PandaEnv(grasp="ggcnn", ggcnn_weights=str(path), device="cpu")
    msg = str(err.value)
    assert msg.startswith(f"robot.ggcnn_weights: {path} is not a GG-CNN state dict: tensor conv1.weight: "
                          "expected shape (32, 1, 9, 9), found (16, 1, 9, 9) — ")
    assert "\n" not in msg and err.value.exit_code == 2


def test_wrong_shape_alexnet_weights_name_file_tensor_and_shapes(tmp_path):
    from safetensors.torch import save_file

    from objm.registry import create_plugin
    from objm.types import Crop

    path = tmp_path / "alexnet.safetensors"
    save_file({"features.0.weight": torch.zeros(32, 3, 11, 11)}, str(path))
    ext = create_plugin("extractor", "alexnet_conv3", weights=str(path), device="cpu")
    crop = Crop(image=np.zeros((8, 8, 3), np.uint8), mask=np.ones((8, 8), bool), label="a", instance=None, key="k")
    with pytest.raises(DataError) as err:
        ext.encode_images([crop])
    msg = str(err.value)
    assert msg.startswith(f"checkpoint {path} does not fit alexnet")
    assert "tensor features.0.weight: expected shape (64, 3, 11, 11), found (32, 3, 11, 11)" in msg
    assert "missing 15 tensor(s): features.0.bias" in msg and "\n" not in msg


def test_wrong_shape_uois_checkpoint_names_the_tensor(tmp_path):
    from objm.registry import create_plugin
    from objm_plugins.segmenters.uois_networks import build_dsn, build_rrn

    torch.manual_seed(0)
    dsn = {k: v.clone() for k, v in build_dsn(8).state_dict().items()}
    key = next(k for k in dsn if k.endswith(".weight") and k != "encoder.layer1.layer1.conv1.weight"
               and dsn[k].ndim == 4)
    good_shape = tuple(dsn[key].shape)
    dsn[key] = torch.zeros(good_shape[0] + 1, *good_shape[1:])
    torch.save(dsn, tmp_path / "dsn.pth")
    torch.save(build_rrn(8).state_dict(), tmp_path / "rrn.pth")
    with pytest.raises(DataError) as err:
        create_plugin("segmenter", "uois", device="cpu", dsn_weights=str(tmp_path / "dsn.pth"),
                      rrn_weights=str(tmp_path / "rrn.pth"))
    msg = str(err.value)
    wrong = (good_shape[0] + 1, *good_shape[1:])
    assert f"segmenter.dsn_weights: {tmp_path / 'dsn.pth'} is not a UOIS Depth Seeding Network checkpoint: " \
           f"tensor {key}: expected shape {good_shape}, found {wrong}" in msg
    assert "\n" not in msg


# --------------------------------------------------------------------------- plugin config types
class _Typed:
    def __init__(self, count: int = 3, scale: float = 1.0, flag: bool = False, name: str = "x",
                 limit: Optional[int] = None, sizes: list[int] = (1, 2), mode: Literal["a", "b"] = "a",
                 loose=0.5, anything=None) -> None:
        pass


@pytest.mark.parametrize("key, value, ok", [
    ("count", 4, True), ("count", 4.0, False), ("count", True, False), ("count", "4", False),
    ("scale", 2, True), ("scale", 2.5, True), ("scale", "abc", False),
    ("flag", True, True), ("flag", 1, False),
    ("name", "y", True), ("name", 5, False),
    ("limit", None, True), ("limit", 7, True), ("limit", "many", False),
    ("sizes", [3, 4], True), ("sizes", [3, "x"], False), ("sizes", 3, False),
    ("mode", "b", True), ("mode", "c", False),
    ("loose", 2, True), ("loose", "abc", False),  # unannotated: the default's type (float)
    ("anything", "whatever", True),  # no annotation and a None default: not checked
])
def test_config_values_are_checked_against_the_constructor(key, value, ok):
    from objm.plugin_args import check_arguments

    if ok:
        check_arguments("matcher", "typed", _Typed, {key: value})
    else:
        with pytest.raises(ConfigError, match=rf"^matcher 'typed': parameter {key} expects .+, got {re.escape(repr(value))}"):
            check_arguments("matcher", "typed", _Typed, {key: value})


FAULT_PLUGIN_SOURCE = '''
import numpy as np


class PoweredMatcher:
    """Like the README's third-party example: it converts its option itself."""

    def __init__(self, power: float = 1.0):
        self.power = float(power)

    def similarity(self, source, target, labels):
        return np.zeros((len(target), len(source)))


class PickyMatcher:
    """No annotations: its own check raises a plain TypeError."""

    def __init__(self, mode=None):
        if mode is not None and mode not in ("fast", "slow"):
            raise TypeError(f"mode must be fast or slow, not {mode!r}")

    def similarity(self, source, target, labels):
        return np.zeros((len(target), len(source)))
'''


@pytest.fixture
def fault_plugins(toy_plugins, monkeypatch):
    from objm.registry import default_registry

    make_fake_distribution(toy_plugins, "objm-fault-plugins", "1.0",
                           {"objm.matchers": {"powered": "objm_fault_plugins:PoweredMatcher",
                                              "picky": "objm_fault_plugins:PickyMatcher"}},
                           modules={"objm_fault_plugins.py": FAULT_PLUGIN_SOURCE})
    default_registry.cache_clear()
    yield toy_plugins
    default_registry.cache_clear()
    sys.modules.pop("objm_fault_plugins", None)


def test_wrong_type_for_a_third_party_parameter_is_one_line(cli, fault_plugins, tmp_path):
    code, out, err = cli("run", "matcher=powered", "matcher.power=abc", "dataset=toy", "n_problems=2",
                         f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 2
    assert _one_line(out + err) == ("error: matcher 'powered': parameter power expects float, got 'abc' "
                                    "(default matcher.power=1.0)")
    code, out, err = cli("run", "matcher=powered", "matcher.power=2", "dataset=toy", "n_problems=2",
                         f"hydra.run.dir={tmp_path / 'ok'}")
    assert code == 0, err  # an int where a float is expected is fine


def test_constructor_type_error_is_one_line_naming_the_parameter(cli, fault_plugins, tmp_path):
    code, out, err = cli("run", "matcher=picky", "matcher.mode=medium", "dataset=toy", "n_problems=2",
                         f"hydra.run.dir={tmp_path / 'r'}")
    assert code == PluginError.exit_code == 2
    line = _one_line(out + err)
    assert line.startswith("error: matcher 'picky' cannot be built from its config (matcher.mode='medium'): "
                           "TypeError: mode must be fast or slow, not 'medium'")


def test_wrong_type_for_a_builtin_parameter(cli, tmp_path):
    code, out, err = cli("run", "matcher=colour_hist", "assigner.threshold=abc", "n_problems=2",
                         f"hydra.run.dir={tmp_path / 'r'}")
    assert code == 2
    assert _one_line(out + err) == "error: assigner 'hungarian': parameter threshold expects float | None, got 'abc'"


# --------------------------------------------------------------------------- report metrics
def test_report_with_an_unknown_metric_lists_the_valid_ones(cli, tmp_path):
    from run_fixture import fake_run

    run = fake_run(tmp_path, "r1", correct=3, valid=10)
    code, out, err = cli("report", str(run), "--metric", "nosuch", "--out", str(tmp_path / "rep"))
    assert code == 2
    assert _one_line(out + err) == ("error: --metric nosuch: no run here records it; "
                                    "valid metrics: accuracy, correct, valid")
    assert not (tmp_path / "rep").exists()
    code, out, err = cli("report", str(run), "--metric", "correct", "--out", str(tmp_path / "rep"))
    assert code == 0, err
    cells = json.loads((tmp_path / "rep" / "report.json").read_text())["cells"]
    assert [c["value"] for c in cells] == [3]


# --------------------------------------------------------------------------- prompt tuning
def test_tuning_one_class_warns_that_it_cannot_be_tuned(cli, tiny_clip, tmp_path):
    import cv2

    from tiny_models import TINY_CLIP_OVERRIDES as TINY

    folder = tmp_path / "crops" / "red"
    folder.mkdir(parents=True)
    for i in range(3):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((20, 20, 3), (0, 0, 220), np.uint8) + i)
    cands = tmp_path / "cands.yaml"
    cands.write_text("labels:\n  red:\n    descriptions: [a red square, a tomato]\n")
    out = tmp_path / "tuned.yaml"
    code, stdout, err = cli("prompts", "tune", *TINY, "--crops", str(tmp_path / "crops"), "--candidates", str(cands),
                            "--shots", "2", "--keep", "1", "--out", str(out))
    assert code == 0, err
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["classes"] == ["red"] and report["held_out"]["after"]["top1"] == 1.0
    (warning,) = report["warnings"]
    assert warning.startswith("only one class (red): classification over one label is always right")
    assert sum(line == f"warning: {warning}" for line in (stdout + err).splitlines()) == 1


def test_tuning_two_classes_has_no_warning():
    from objm.prompts.tuning import Candidate, Embedded, tune_prompts
    from objm_plugins.prompts.template import TemplatePrompts

    class Enc:
        def encode_texts(self, texts):
            return np.stack([np.eye(4)[len(t) % 4] for t in texts]).astype(np.float32)

    feats = np.eye(4)[[0, 0, 0, 1, 1, 1]].astype(np.float32)
    embedded = Embedded([f"k{i}" for i in range(6)], ["a"] * 3 + ["b"] * 3, feats)
    cands = {"a": [Candidate("aaaa", ("{}",), "t")], "b": [Candidate("b", ("{}",), "t")]}
    result = tune_prompts(Enc(), embedded, ["a", "b"], cands, TemplatePrompts("{}"), shots=2, keep=1,
                          templates=("{}",))
    assert "warnings" not in result.report
