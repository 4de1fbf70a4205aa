"""Config composition through the Hydra bridge: every option of every group, entry-point-only
plugins, top-level knobs, experiments, and one-line errors for bad overrides."""

from __future__ import annotations

import inspect

import pytest
import yaml
from omegaconf import OmegaConf

from conftest import REPO, builtin_entry_points
from objm.errors import ConfigError, ObjmError
from objm.config.compose import TOP_LEVEL_KNOBS, compose, group_options, list_groups
from objm.config.plugins import build_plugin
from objm.registry import KINDS


def _run_defaults_groups() -> set[str]:
    """Groups named in conf/run.yaml's defaults list (selectable with ``group=option``)."""
    groups = set()
    for entry in yaml.safe_load((REPO / "conf" / "run.yaml").read_text())["defaults"]:
        key = entry if isinstance(entry, str) else next(iter(entry))
        groups.add(key.split()[-1])
    return groups


DEFAULT_GROUPS = _run_defaults_groups()
# Collected before any fake plugin is installed: the shipped YAMLs plus installed entry points.
GROUP_OPTIONS = [(group, option) for group, options in list_groups().items() for option in options]


def _override(group: str, option: str) -> str:
    # A group outside run.yaml's defaults list is appended with '+' (Hydra's rule); Hydra's
    # own groups (hydra/launcher) are always in its defaults list.
    return f"{group}={option}" if group in DEFAULT_GROUPS or group.startswith("hydra/") else f"+{group}={option}"


def test_groups_cover_every_plugin_kind_and_the_shipped_tree():
    groups = list_groups()
    assert set(KINDS) <= set(groups)
    assert "hydra" not in groups and not any(g.startswith("hydra/job_logging") for g in groups)
    assert "basic" in groups["hydra/launcher"]  # Hydra's launchers are choices objm documents
    for folder in sorted(p for p in (REPO / "conf").iterdir() if p.is_dir() and p.name not in ("hydra", "local")
                         and not p.name.startswith("_")):  # conf/_model_options: shared pieces, no group
        shipped = sorted(f.stem for f in folder.glob("*.yaml"))
        assert set(shipped) <= set(groups[folder.name]), folder.name
    assert groups["experiment"] == sorted(groups["experiment"])
    assert "smoke" in groups["experiment"]


@pytest.mark.parametrize(("group", "option"), GROUP_OPTIONS, ids=[f"{g}={o}" for g, o in GROUP_OPTIONS])
def test_every_option_of_every_group_composes(toy_plugins, group, option):
    overrides = [_override(group, option)]
    if group != "dataset":
        overrides.append("dataset=toy")  # keep the (slow, maybe unwritten) sim dataset out of it
    cfg = compose("run", overrides, with_hydra=group.startswith("hydra/"))
    if group == "hydra/launcher":
        # e.g. submitit_local → hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
        assert option.lower().removeprefix("submitit_") in cfg.hydra.launcher._target_.lower()
        return
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert {"n_way", "n_problems", "seed", "device"} <= set(resolved)
    if group in KINDS:
        assert resolved[group]["_name_"] == option
        if group != "dataset" or option == "toy":  # constructing sim may render; composing is enough
            if "allow_random_weights" in cfg[group]:
                # Tests never download: model-backed plugins are built with random weights.
                cfg[group].allow_random_weights = True
            if (group, option) == ("segmenter", "uois"):  # checkpoints only the user can download
                with pytest.raises(ObjmError, match="needs the UOIS-Net-3D checkpoints"):
                    build_plugin(group, cfg[group])
                return
            build_plugin(group, cfg[group])


def test_run_config_defaults():
    cfg = yaml.safe_load((REPO / "conf" / "run.yaml").read_text())
    assert {"dataset", "matcher", "assigner"} <= DEFAULT_GROUPS, cfg["defaults"]


def test_entry_point_only_plugin_is_selectable_with_constructor_defaults(toy_plugins):
    assert "toy" in group_options("dataset")
    assert not (REPO / "conf" / "dataset" / "toy.yaml").exists()
    from objm_toy_plugins import ToyDataset

    cfg = compose("run", ["dataset=toy", "matcher=random"])
    # Knob-named parameters interpolate the top-level knobs; the rest are the defaults.
    params = inspect.signature(ToyDataset).parameters
    assert OmegaConf.to_container(cfg.dataset) == {
        "_name_": "toy", **{k: f"${{{k}}}" if k in TOP_LEVEL_KNOBS else p.default for k, p in params.items()}}
    resolved = OmegaConf.to_container(cfg.dataset, resolve=True)
    assert (resolved["n_way"], resolved["n_problems"], resolved["delay"], resolved["size"]) == (8, 200, 0.0, 12)
    cfg = compose("run", ["dataset=toy", "dataset.size=5", "dataset.delay=0.5"])
    assert (cfg.dataset.size, cfg.dataset.delay) == (5, 0.5)
    assert build_plugin("dataset", cfg.dataset).size == 5


def test_fake_entry_point_plugin_defaults_become_yaml_safe_config(fake_plugins, toy_plugins):
    fake_plugins("objm-fake-fancy", "0.1", {"objm.matchers": {"fancy": "objm_fake_fancy:Fancy"}},
                 {"objm_fake_fancy.py": (
                     "class Fancy:\n"
                     "    def __init__(self, alpha=0.5, sizes=(1, 2), mode='fast', seed=3, **extra):\n"
                     "        self.alpha, self.sizes, self.mode, self.seed = alpha, sizes, mode, seed\n"
                     "    def similarity(self, source, target, labels):\n"
                     "        raise NotImplementedError\n")})
    assert "fancy" in group_options("matcher")
    cfg = compose("run", ["dataset=toy", "matcher=fancy", "matcher.alpha=0.9", "seed=11"])
    assert OmegaConf.to_container(cfg.matcher, resolve=True) == {
        "_name_": "fancy", "alpha": 0.9, "sizes": [1, 2], "mode": "fast", "seed": 11}
    fancy = build_plugin("matcher", cfg.matcher)
    assert (fancy.alpha, list(fancy.sizes), fancy.seed) == (0.9, [1, 2], 11)


def test_required_constructor_parameter_must_be_set(fake_plugins, toy_plugins):
    """A parameter without a default is '???': unset, the run fails naming it; never None or '???'."""
    fake_plugins("objm-fake-needy", "0.1", {"objm.matchers": {"needy": "objm_fake_needy:Needy"}},
                 {"objm_fake_needy.py": (
                     "class Needy:\n"
                     "    def __init__(self, weights, scale=1.0):\n"
                     "        self.weights, self.scale = weights, scale\n")})
    cfg = compose("run", ["dataset=toy", "matcher=needy"])
    assert OmegaConf.to_container(cfg.matcher) == {"_name_": "needy", "weights": "???", "scale": 1.0}
    with pytest.raises(ConfigError) as err:
        build_plugin("matcher", cfg.matcher)
    assert "matcher.weights is required and has no value" in str(err.value)
    assert "matcher.weights=VALUE" in str(err.value)
    cfg = compose("run", ["dataset=toy", "matcher=needy", "matcher.weights=/models/needy.pt"])
    assert build_plugin("matcher", cfg.matcher).weights == "/models/needy.pt"


def test_top_level_knob_interpolation(toy_plugins):
    cfg = compose("run", ["dataset=toy", "matcher=random", "n_way=3", "seed=9", "n_problems=7"])
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert resolved["dataset"]["n_way"] == 3
    assert resolved["dataset"]["n_problems"] == 7
    assert resolved["matcher"]["seed"] == 9
    assert build_plugin("dataset", cfg.dataset).n_way == 3


def test_experiment_smoke_applies_its_values(toy_plugins):
    preset = yaml.safe_load((REPO / "conf" / "experiment" / "smoke.yaml").read_text())
    cfg = compose("run", ["dataset=toy", "experiment=smoke"])
    assert (cfg.n_way, cfg.n_problems) == (preset["n_way"], preset["n_problems"]) == (4, 10)
    assert OmegaConf.to_container(cfg.dataset, resolve=True)["n_way"] == 4
    for key, value in preset.get("dataset", {}).items():
        assert OmegaConf.to_container(cfg.dataset)[key] == value
    # The command line still wins over the preset.
    assert compose("run", ["dataset=toy", "experiment=smoke", "n_way=6"]).n_way == 6


def test_unknown_option_suggests_the_close_one(toy_plugins):
    with pytest.raises(ConfigError) as err:
        compose("run", ["dataset=toy", "matcher=colour_hsit"])
    message = str(err.value)
    assert "unknown matcher 'colour_hsit'; did you mean 'colour_hist'?" in message
    available = ", ".join(sorted({n for k, n, _ in builtin_entry_points() if k == "matcher"} | {"flaky"}))
    assert f"Available: {available}" in message
    assert "\n" not in message
    with pytest.raises(ConfigError, match="did you mean 'toy'"):
        compose("run", ["dataset=tyo"])
    with pytest.raises(ConfigError, match="unknown experiment option 'smok'; did you mean 'smoke'"):
        compose("run", ["dataset=toy", "experiment=smok"])
    with pytest.raises(ConfigError, match="unknown extractor 'colour_hsit'; did you mean 'colour_hist'"):
        compose("run", ["dataset=toy", "+extractor=colour_hsit"])


def test_sweep_values_are_validated(toy_plugins):
    with pytest.raises(ConfigError) as err:
        compose("run", ["dataset=toy", "matcher=random,colour_hsit"])
    assert "unknown matcher 'colour_hsit'; did you mean 'colour_hist'?" in str(err.value)
    with pytest.raises(ConfigError, match="unknown assigner 'hungrian'"):
        compose("run", ["dataset=toy", "assigner=choice(argmax,hungrian)"])


@pytest.mark.parametrize("override", ["n_way=[", "n_way=${oops", "n_way=1)", "matcher=[a", 'seed="x'])
def test_invalid_override_syntax_is_one_line(toy_plugins, override):
    with pytest.raises(ConfigError) as err:
        compose("run", ["dataset=toy", override])
    message = str(err.value)
    assert "\n" not in message
    assert override in message


@pytest.mark.parametrize(("override", "expected"), [
    ("matcher=null", "matcher takes an option name, not null (to leave the group out use ~matcher)"),
    ("experiment=null", "experiment takes an option name, not null"),
    ("=3", "no key before '='"),
])
def test_group_override_without_an_option_name(toy_plugins, override, expected):
    with pytest.raises(ConfigError) as err:
        compose("run", ["dataset=toy", override])
    message = str(err.value)
    assert f"invalid override {override!r}: {expected}" in message
    assert "\n" not in message


def test_optional_group_can_be_left_out(toy_plugins):
    assert compose("run", ["dataset=toy", "experiment=smoke", "~experiment"]).n_way == 8


def test_empty_group_choice_is_rejected(toy_plugins):
    with pytest.raises(ConfigError, match=r"unknown matcher ''.* Available: .*colour_hist"):
        compose("run", ["dataset=toy", "matcher="])


def test_unknown_key_is_one_line(toy_plugins):
    with pytest.raises(ConfigError) as err:
        compose("run", ["dataset=toy", "matcher.bogus=1"])
    message = str(err.value)
    assert "\n" not in message
    assert "matcher.bogus" in message
