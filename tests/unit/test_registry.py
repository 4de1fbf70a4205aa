"""The plugin registry: metadata-only discovery, lazy loading, clear errors, built-ins.

Fake plugins come two ways, as flake8/pluggy test theirs: explicit ``PluginInfo``
records handed to ``Registry``, and fake installed distributions (a ``*.dist-info``
folder on ``sys.path``) found through real entry-point metadata.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from conftest import REPO, builtin_entry_points
from objm.errors import (ConfigError, DuplicatePluginError, ObjmError, PluginError, PluginLoadError,
                         UnknownPluginError)
from objm.registry import KINDS, PluginInfo, Registry, default_registry, list_plugins, plugin_defaults

WIDGET_SOURCE = '''
class Widget:
    """A fake matcher with every kind of constructor parameter."""
    instances = 0

    def __init__(self, alpha=1, beta="x", *, gamma=None, required):
        Widget.instances += 1
        self.alpha, self.beta, self.gamma, self.required = alpha, beta, gamma, required


class Open:
    def __init__(self, size=3, **extra):
        self.size, self.extra = size, extra


class Variadic:
    def __init__(self, *args, scale=2.0, **kwargs):
        self.scale = scale
'''


def record(kind: str, name: str, value: str = "mod:Cls", distribution: str = "dist", version: str = "1.0"):
    return PluginInfo(kind=kind, name=name, value=value, distribution=distribution, version=version)


# --- discovery -------------------------------------------------------------------------------


def test_records_are_sorted_by_kind_name_and_distribution():
    reg = Registry([record("matcher", "zeta"), record("assigner", "b"), record("matcher", "alpha", distribution="z"),
                    record("matcher", "alpha", distribution="a")])
    assert [(p.kind, p.name, p.distribution) for p in reg.plugins] == [
        ("assigner", "b", "dist"), ("matcher", "alpha", "a"), ("matcher", "alpha", "z"), ("matcher", "zeta", "dist")]
    assert reg.names("matcher") == ["alpha", "zeta"]
    assert reg.names("dataset") == []
    assert [p.name for p in reg.infos("assigner")] == ["b"]
    assert len(reg.infos()) == 4


def test_plugin_info_properties():
    info = record("matcher", "m", value="pkg.mod : Cls", distribution="objm-extra", version="2.1")
    assert info.group == "objm.matchers"
    assert info.module == "pkg.mod"
    assert info.origin == "objm-extra==2.1"


def test_unknown_kind_lists_the_kinds():
    with pytest.raises(UnknownPluginError, match="unknown plugin kind 'matchers'") as err:
        Registry([]).names("matchers")
    assert "kinds are: " + ", ".join(KINDS) in str(err.value)


def test_discovery_reads_metadata_only(fake_plugins):
    """A plugin whose module raises on import is listed, and its module is never imported."""
    fake_plugins("objm-fake-bomb", "0.2", {"objm.matchers": {"bomb": "objm_fake_bomb:Bomb"}},
                 {"objm_fake_bomb.py": "raise RuntimeError('imported at discovery')\n"})
    fake_plugins("objm-fake-zz", "1.0", {"objm.datasets": {"aaa": "objm_fake_zz:A"},
                                          "objm.matchers": {"aaa": "objm_fake_zz:A"}},
                 {"objm_fake_zz.py": "raise RuntimeError('imported at discovery')\n"})
    reg = default_registry()
    names = reg.names("matcher")
    assert "bomb" in names and "aaa" in names
    assert names == sorted(names)
    bomb = reg.info("matcher", "bomb")
    assert (bomb.distribution, bomb.version, bomb.value) == ("objm-fake-bomb", "0.2", "objm_fake_bomb:Bomb")
    assert list_plugins("dataset") == sorted(list_plugins("dataset"))
    assert "aaa" in list_plugins()["dataset"]
    assert [(p.kind, p.name, p.distribution) for p in reg.plugins] == sorted(
        (p.kind, p.name, p.distribution) for p in reg.plugins)
    assert "objm_fake_bomb" not in sys.modules
    assert "objm_fake_zz" not in sys.modules


@pytest.mark.slow
def test_import_objm_and_list_plugins_imports_no_heavy_module(fake_plugins):
    """``import objm; objm.list_plugins()`` imports neither torch, Hydra, nor any plugin module."""
    site = fake_plugins("objm-fake-bomb", "0.2", {"objm.matchers": {"bomb": "objm_fake_bomb:Bomb"}},
                        {"objm_fake_bomb.py": "raise RuntimeError('imported at discovery')\n"})
    code = (
        "import json, sys, objm\n"
        "plugins = objm.list_plugins()\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('torch', 'hydra', 'omegaconf', 'objm_plugins', 'objm_datasets', 'objm_robots', 'objm_fake_bomb'))\n"
        "print(json.dumps({'plugins': plugins, 'heavy': heavy}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=site, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["heavy"] == []
    assert "bomb" in out["plugins"]["matcher"]
    assert set(out["plugins"]) == set(KINDS)


# --- loading ---------------------------------------------------------------------------------


def test_load_is_lazy_and_cached(fake_plugins):
    fake_plugins("objm-fake-widgets", "3.1", {"objm.matchers": {"widget": "objm_fake_widgets:Widget"}},
                 {"objm_fake_widgets.py": WIDGET_SOURCE})
    reg = default_registry()
    assert "widget" in reg.names("matcher")
    assert "objm_fake_widgets" not in sys.modules
    cls = reg.load("matcher", "widget")
    assert "objm_fake_widgets" in sys.modules
    assert cls.__name__ == "Widget" and cls.__module__ == "objm_fake_widgets"
    assert reg.load("matcher", "widget") is cls


def test_load_dotted_attribute():
    reg = Registry([record("matcher", "join", value="os.path:join.__name__", distribution="stdlib")])
    assert reg.load("matcher", "join") == "join"


BROKEN = {
    "missing-module": ({"objm_fake_nothere.py": None}, "objm_fake_nothere:Thing",
                       ["ModuleNotFoundError", "objm_fake_nothere"]),
    "raises-at-import": ({"objm_fake_raises.py": "import math\nraise ValueError('the plugin is broken: 42')\n"},
                         "objm_fake_raises:Thing", ["ValueError", "the plugin is broken: 42"]),
    "missing-attribute": ({"objm_fake_noattr.py": "class Other:\n    pass\n"}, "objm_fake_noattr:Thing",
                          ["AttributeError", "Thing"]),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_plugin_fails_on_load_naming_distribution_and_cause(fake_plugins, case):
    modules, value, causes = BROKEN[case]
    fake_plugins(f"objm-fake-{case}", "0.9", {"objm.matchers": {"broken": value}},
                 {k: v for k, v in modules.items() if v is not None})
    reg = default_registry()
    assert "broken" in reg.names("matcher")  # listed: discovery does not import it
    with pytest.raises(PluginLoadError) as err:
        reg.load("matcher", "broken")
    message = str(err.value)
    assert f"objm-fake-{case}==0.9" in message
    assert value in message
    for cause in causes:
        assert cause in message
    assert "\n" not in message
    assert err.value.__cause__ is not None
    assert isinstance(err.value, ImportError)  # callers may treat it as an import failure


def test_check_reports_each_plugin_separately(fake_plugins):
    fake_plugins("objm-fake-mixed", "1.0",
                 {"objm.matchers": {"good": "objm_fake_mixed:Widget", "bad": "objm_fake_mixed:Nope"}},
                 {"objm_fake_mixed.py": WIDGET_SOURCE})
    results = {(p.name, p.distribution): error for p, error in default_registry().check("matcher")}
    assert results[("good", "objm-fake-mixed")] is None
    assert "objm-fake-mixed==1.0" in results[("bad", "objm-fake-mixed")]
    assert "AttributeError" in results[("bad", "objm-fake-mixed")]
    assert results[("colour_hist", "objm")] is None


def test_duplicate_name_from_two_distributions(fake_plugins):
    fake_plugins("objm-fake-one", "1.0", {"objm.matchers": {"twin": "objm_fake_one:Twin"}},
                 {"objm_fake_one.py": "class Twin:\n    pass\n"})
    fake_plugins("objm-fake-two", "2.0", {"objm.matchers": {"twin": "objm_fake_two:Twin"}},
                 {"objm_fake_two.py": "class Twin:\n    pass\n"})
    reg = default_registry()
    assert reg.names("matcher").count("twin") == 1
    for call in (reg.info, reg.load):
        with pytest.raises(DuplicatePluginError) as err:
            call("matcher", "twin")
        message = str(err.value)
        assert "objm-fake-one==1.0" in message and "objm-fake-two==2.0" in message
        assert "objm_fake_one:Twin" in message and "objm_fake_two:Twin" in message
    assert "objm_fake_one" not in sys.modules and "objm_fake_two" not in sys.modules
    errors = {p.distribution: e for p, e in reg.check("matcher") if p.name == "twin"}
    assert set(errors) == {"objm-fake-one", "objm-fake-two"}
    assert all("more than one distribution" in e for e in errors.values())


def test_unknown_name_suggests_close_names_and_lists_all():
    reg = Registry([record("matcher", n) for n in ("colour_hist", "ground_truth", "random")])
    with pytest.raises(UnknownPluginError) as err:
        reg.info("matcher", "colour_hsit")
    message = str(err.value)
    assert "unknown matcher 'colour_hsit'" in message
    assert "did you mean 'colour_hist'?" in message
    assert "Available: colour_hist, ground_truth, random" in message
    with pytest.raises(UnknownPluginError) as err:
        reg.load("matcher", "zzzzzz")
    assert "did you mean" not in str(err.value)
    assert "Available: colour_hist, ground_truth, random" in str(err.value)
    with pytest.raises(UnknownPluginError, match=r"\(none installed\)"):
        reg.info("robot", "panda")


# --- construction ----------------------------------------------------------------------------


@pytest.fixture
def widgets(fake_plugins) -> Registry:
    fake_plugins("objm-fake-widgets", "3.1",
                 {"objm.matchers": {"widget": "objm_fake_widgets:Widget", "open": "objm_fake_widgets:Open",
                                    "variadic": "objm_fake_widgets:Variadic"}},
                 {"objm_fake_widgets.py": WIDGET_SOURCE})
    return default_registry()


def test_create_passes_config_as_keywords(widgets):
    obj = widgets.create("matcher", "widget", _name_="widget", alpha=5, gamma=[1, 2], required="r")
    assert (obj.alpha, obj.beta, obj.gamma, obj.required) == (5, "x", [1, 2], "r")
    assert widgets.create("matcher", "open", size=4, anything="goes").extra == {"anything": "goes"}


def test_create_rejects_unknown_keywords_listing_the_parameters(widgets):
    with pytest.raises(ConfigError) as err:
        widgets.create("matcher", "widget", required=1, alhpa=2, zeta=3)
    message = str(err.value)
    assert "matcher 'widget' has no parameter(s) alhpa, zeta" in message
    assert "its parameters are: alpha, beta, gamma, required" in message
    assert sys.modules["objm_fake_widgets"].Widget.instances == 0  # rejected before construction


def test_defaults_are_constructor_keyword_defaults(widgets):
    assert widgets.defaults("matcher", "widget") == {"alpha": 1, "beta": "x", "gamma": None, "required": None}
    assert widgets.defaults("matcher", "open") == {"size": 3}
    assert widgets.defaults("matcher", "variadic") == {"scale": 2.0}
    assert plugin_defaults("matcher", "open") == {"size": 3}


# --- built-ins -------------------------------------------------------------------------------

BUILTINS = builtin_entry_points()


def test_pyproject_declares_builtins():
    kinds = {kind for kind, _, _ in BUILTINS}
    assert {"dataset", "extractor", "prompts", "matcher", "assigner"} <= kinds
    assert ("matcher", "colour_hist", "objm_plugins.matchers.colour_hist:ColourHistMatcher") in BUILTINS


@pytest.mark.parametrize(("kind", "name", "value"), BUILTINS, ids=[f"{k}/{n}" for k, n, _ in BUILTINS])
def test_builtin_is_registered_by_objm(kind, name, value):
    from importlib.metadata import version

    reg = default_registry()
    assert name in reg.names(kind), (
        f"pyproject.toml declares the {kind} {name!r} but the installed metadata does not: "
        f"reinstall objm (pip install -e .) to refresh its entry points")
    info = reg.info(kind, name)
    assert (info.distribution, info.version, info.value) == ("objm", version("objm"), value)
    assert name in list_plugins(kind)


@pytest.mark.parametrize(("kind", "name", "value"), BUILTINS, ids=[f"{k}/{n}" for k, n, _ in BUILTINS])
def test_builtin_loads_and_constructs_with_its_shipped_yaml(kind, name, value, monkeypatch):
    """conf/<kind>/<name>.yaml exists, names the plugin, and constructs it.

    A plugin whose data or weights are absent here (an empty test cache, offline) may
    refuse to construct, but only with objm's own one-line data/weights error: its YAML
    was still accepted, which is what this test checks.
    """
    monkeypatch.setenv("OBJM_OFFLINE", "1")  # never download weights from a test
    path = REPO / "conf" / kind / f"{name}.yaml"
    assert path.is_file(), f"built-in {kind} {name!r} ships no {path.relative_to(REPO)}"
    from objm.config.compose import option_config

    node = option_config(kind, name)  # composed: conf/_model_options/ comes through its defaults list
    assert node.get("_name_") == name == path.stem
    # Resolve ${seed} and friends against the shipped top-level knobs.
    base = OmegaConf.load(REPO / "conf" / "base.yaml")
    root = OmegaConf.create({k: v for k, v in base.items() if k != "hydra"})
    root[kind] = node
    config = OmegaConf.to_container(root, resolve=True)[kind]
    reg = default_registry()
    cls = reg.load(kind, name)
    assert f"{cls.__module__}:{cls.__qualname__}" == value
    try:
        obj = reg.create(kind, name, **config)
    except ObjmError as exc:
        if isinstance(exc, (ConfigError, PluginError)):
            raise
        assert str(exc) and "\n" not in str(exc)  # e.g. "APC data root … does not exist — run: objm data fetch apc"
    else:
        assert isinstance(obj, cls)
    # The YAML sets only parameters the constructor has.
    assert set(config) - {"_name_"} <= set(reg.defaults(kind, name))


def test_every_shipped_plugin_yaml_is_a_registered_plugin():
    """The reverse direction: no conf/<kind>/*.yaml without an entry point of that name."""
    registered = {(kind, name) for kind, name, _ in BUILTINS}
    for kind in KINDS:
        for path in sorted((REPO / "conf" / kind).glob("*.yaml")):
            assert (kind, path.stem) in registered, f"{path.relative_to(REPO)} has no objm.{kind} entry point"
            assert OmegaConf.load(path).get("_name_") == path.stem
