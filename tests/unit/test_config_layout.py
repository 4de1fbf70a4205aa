"""The config tree's shared pieces (issue 13): the model options kept once in conf/_model_options/,
the ``paths`` group, and the machine-local override conf/local/default.yaml."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from conftest import REPO
from objm.config import compose as compose_module
from objm.config.compose import compose, list_groups, option_config
from objm.config.paths import check_paths, fill_in_paths
from objm.errors import ConfigError

SNAPSHOT = yaml.safe_load((Path(__file__).parent / "data" / "composed_options.yaml").read_text())
SHARED = REPO / "conf" / "_model_options"
MODEL_BACKED = {
    "matcher": ["alexnet_s", "clip_discrete", "clip_semfeat", "clip_visual", "resnet50_g", "resnet50_s", "visual"],
    "extractor": ["alexnet_conv3", "clip", "resnet50_global", "resnet50_spatial", "timm"],
}
SHARED_KEYS = ["weights", "allow_random_weights", "device", "batch_size", "num_workers", "precision", "background"]


def _composed(entry: str) -> str:
    group, option = entry.split("/")
    if group == "segmenter":  # a group of rearrange.yaml's defaults list
        return OmegaConf.to_yaml(compose("rearrange", [f"segmenter={option}"]).segmenter)
    override = f"matcher={option}" if group == "matcher" else f"+extractor={option}"
    return OmegaConf.to_yaml(compose("run", [override])[group])


@pytest.mark.parametrize("entry", sorted(SNAPSHOT))
def test_composed_option_is_byte_identical_to_before_the_shared_file(entry):
    assert _composed(entry) == SNAPSHOT[entry]


def test_snapshot_covers_every_shipped_option():
    shipped = {f"{g}/{p.stem}" for g in ("matcher", "extractor", "segmenter") for p in (REPO / "conf" / g).glob("*.yaml")}
    assert shipped == set(SNAPSHOT)


@pytest.mark.parametrize("group, option", [(g, o) for g, opts in MODEL_BACKED.items() for o in opts])
def test_model_backed_option_pulls_the_shared_file_and_repeats_none_of_it(group, option):
    raw = yaml.safe_load((REPO / "conf" / group / f"{option}.yaml").read_text())
    assert raw["defaults"] == ["_self_", f"/_model_options/{group}@_here_"]
    assert not set(raw) & {*SHARED_KEYS, "cache", "cache_dtype"}, "the shared file would silently win over these lines"
    node = option_config(group, option)
    keys = list(node)
    # The option's own keys first (_name_ leading), then the shared ones in the shared file's order.
    cache_keys = ["cache", "cache_dtype"] if group == "matcher" else []
    assert keys[0] == "_name_" and keys[-len(SHARED_KEYS) - len(cache_keys):] == SHARED_KEYS + cache_keys
    data = OmegaConf.to_container(node, resolve=False)
    assert data["device"] == "${device}" and data["allow_random_weights"] is False and data["batch_size"] == 64


def test_exactly_twelve_options_carry_the_model_options():
    users = sorted(str(p.relative_to(REPO / "conf")) for p in (REPO / "conf").glob("*/*.yaml")
                   if "/_model_options/" in p.read_text())
    assert users == sorted(f"{g}/{o}.yaml" for g, opts in MODEL_BACKED.items() for o in opts)
    assert len(users) == 12


def test_shared_pieces_are_no_selectable_group():
    groups = list_groups()
    assert not any(g.startswith("_") for g in groups)
    assert groups["paths"] == ["default"]


def test_every_line_of_the_shared_files_is_commented():
    for path in sorted(SHARED.glob("*.yaml")):
        for line in path.read_text().splitlines():
            if line and not line.startswith(("#", "defaults:", "  - ")):
                assert " # " in line, f"{path.name}: no comment on {line!r}"


def test_nested_extractor_of_a_matcher_still_overrides():
    cfg = compose("run", ["matcher=visual", "matcher.extractor=clip", "matcher.batch_size=8"])
    assert cfg.matcher.extractor == "clip" and cfg.matcher.batch_size == 8 and cfg.matcher.cache is True
    cfg = compose("run", ["matcher=visual", "matcher.extractor.model=vit_tiny"])
    assert dict(cfg.matcher.extractor) == {"_name_": "timm", "model": "vit_tiny"}


# --------------------------------------------------------------------------- paths


def test_paths_defaults_leave_every_place_as_it_was(monkeypatch):
    monkeypatch.delenv("OBJM_CACHE_DIR", raising=False)
    for command in ("run", "classify", "prompts_tune", "rearrange"):
        cfg = compose(command, [], job_name=command, with_hydra=True)
        assert OmegaConf.to_container(cfg.paths, resolve=True) == \
            {"output_dir": "outputs", "cache_dir": None, "data_dir": None}
        assert cfg.hydra.run.dir.startswith(f"outputs/{command}/")
        assert cfg.hydra.sweep.dir.startswith(f"outputs/{command}-multirun/")
    monkeypatch.setenv("OBJM_CACHE_DIR", "/tmp/objm-cache-x")
    assert compose("run", []).paths.cache_dir == "/tmp/objm-cache-x"


def test_paths_output_dir_moves_the_run_directory():
    cfg = compose("run", ["paths.output_dir=/scratch/me"], job_name="run", with_hydra=True)
    assert cfg.hydra.run.dir.startswith("/scratch/me/run/")
    assert cfg.hydra.sweep.dir.startswith("/scratch/me/run-multirun/")
    cfg = compose("run", ["~paths"], job_name="run", with_hydra=True)  # no paths node: the old default
    assert "paths" not in cfg and cfg.hydra.run.dir.startswith("outputs/run/")


def test_fill_in_paths_keeps_what_refers_to_them_and_drops_the_node():
    cfg = compose("run", ["paths.data_dir=/data", "+dataset.root=${paths.data_dir}/apc",
                          "+dataset.extra=[${paths.data_dir}/a,plain]"])
    out = fill_in_paths(cfg)
    assert "paths" not in out
    assert out.dataset.root == "/data/apc" and list(out.dataset.extra) == ["/data/a", "plain"]
    assert out.matcher.device == "auto" and OmegaConf.is_interpolation(out.matcher, "device")  # others untouched


def test_paths_cache_dir_other_than_the_environment_is_refused(monkeypatch):
    monkeypatch.setenv("OBJM_CACHE_DIR", "/tmp/objm-cache-y")
    check_paths(compose("run", []))  # the mirror: fine
    with pytest.raises(ConfigError, match=r"paths.cache_dir=/elsewhere .*OBJM_CACHE_DIR=/tmp/objm-cache-y"):
        check_paths(compose("run", ["paths.cache_dir=/elsewhere"]))


# --------------------------------------------------------------------------- conf/local


@pytest.fixture
def conf_copy(tmp_path, monkeypatch):
    """A copy of the shipped config tree that compose() reads instead of conf/."""
    root = tmp_path / "conf"
    shutil.copytree(REPO / "conf", root, ignore=shutil.ignore_patterns("local", "__pycache__"))
    monkeypatch.setattr(compose_module, "config_dir", lambda: root)
    return root


def test_local_override_is_picked_up_when_present(conf_copy):
    assert compose("run", []).n_problems == 200  # no conf/local/: nothing changes
    (conf_copy / "local").mkdir()
    (conf_copy / "local" / "default.yaml").write_text(
        "# @package _global_\nn_problems: 7\npaths:\n  output_dir: /scratch/objm\n  data_dir: /data\n")
    for command in ("run", "classify", "prompts_tune", "rearrange"):
        cfg = compose(command, [], job_name=command, with_hydra=True)
        assert cfg.n_problems == 7 and cfg.paths.data_dir == "/data"
        assert cfg.hydra.run.dir.startswith(f"/scratch/objm/{command}/")
    assert compose("run", ["n_problems=3"]).n_problems == 3  # the command line still wins
    assert compose("run", ["experiment=smoke"]).n_problems == 7  # local comes last in the defaults list
