"""Every built-in plugin satisfies its kind's Protocol and exactly the capabilities it has today.

Plugins are loaded through :class:`objm.registry.Registry` from pyproject.toml's entry points.
The cheap ones are constructed with their defaults and checked with ``isinstance`` (what the
callers will do); the rest (data on disk, pretrained weights: constructing them would need
fixture data or importing torch) are checked structurally on the class by :func:`declares`,
which the cheap ones cross-check against ``isinstance``.
"""

from __future__ import annotations

import dis
import inspect
import sys
from pathlib import Path
from typing import Any, Protocol

import pytest

from conftest import REPO, builtin_entry_points
from objm import protocols as P
from objm.method.assignment import SelfAssigningMatcher, SourceAssigner
from objm.registry import KINDS, PluginInfo, Registry

#: Every contract a plugin may satisfy (kinds and capabilities).
ALL = [getattr(P, name) for name in P.__all__ if isinstance(getattr(P, name), type)] \
    + [SelfAssigningMatcher, SourceAssigner]

_VISUAL = {P.Matcher, P.PreparingMatcher, P.BatchingMatcher, P.ReportsStats, P.ModelBacked, P.ModelBackedClass}
_SEMANTIC = _VISUAL | {P.SemanticMatcher, P.PromptedMatcher, P.VocabularyMatcher}
_TORCH_EXTRACTOR = {P.Extractor, P.ModelBacked, P.ModelBackedClass, P.SignedExtractor, P.NamedModel,
                    P.TimedModelLoad}
_DESCRIBED = {P.PromptSet, P.DescribedPromptSet}
_MASKS = {P.Segmenter, P.MaskSegmenter, P.MaskCroppingSegmenter}
_NUMBERED = {P.Dataset, P.SizedDataset, P.IndexedDataset}

#: (kind, name) → (the contracts it satisfies, whether it is cheap to construct with its defaults).
EXPECTED: dict[tuple[str, str], tuple[set[type], bool]] = {
    ("dataset", "sim"): (_NUMBERED, True),
    ("dataset", "lvis"): (_NUMBERED | {P.ReportsStats, P.FetchableDataset}, False),
    ("dataset", "apc"): (_NUMBERED | {P.ReportsStats, P.FetchableDataset, P.LabelledCropsDataset}, False),
    ("dataset", "folder"): (_NUMBERED, False),
    ("extractor", "colour_hist"): ({P.Extractor}, True),
    ("extractor", "clip"): (_TORCH_EXTRACTOR | {P.SemanticExtractor}, False),
    ("extractor", "alexnet_conv3"): (_TORCH_EXTRACTOR, False),
    ("extractor", "resnet50_spatial"): (_TORCH_EXTRACTOR, False),
    ("extractor", "resnet50_global"): (_TORCH_EXTRACTOR, False),
    ("extractor", "timm"): (_TORCH_EXTRACTOR, False),
    ("prompts", "template"): ({P.PromptSet}, True),
    ("prompts", "ensemble"): (_DESCRIBED, True),
    ("prompts", "file"): (_DESCRIBED, True),
    ("prompts", "apc_descriptions"): (_DESCRIBED, True),
    ("prompts", "apc_ensemble"): (_DESCRIBED, True),
    ("prompts", "lvis_synonyms"): (_DESCRIBED, True),
    ("matcher", "random"): ({P.Matcher}, True),
    ("matcher", "colour_hist"): ({P.Matcher, P.ReportsStats}, True),
    ("matcher", "ground_truth"): ({P.Matcher}, True),
    ("matcher", "visual"): (_VISUAL, False),
    ("matcher", "alexnet_s"): (_VISUAL, False),
    ("matcher", "resnet50_s"): (_VISUAL, False),
    ("matcher", "resnet50_g"): (_VISUAL, False),
    ("matcher", "clip_visual"): (_VISUAL, False),
    ("matcher", "clip_semfeat"): (_SEMANTIC, False),
    ("matcher", "clip_discrete"): (_SEMANTIC | {SelfAssigningMatcher}, False),
    ("matcher", "fused"): ({P.Matcher, P.PreparingMatcher, P.BatchingMatcher, P.ReportsStats, P.ModelBacked}, False),
    ("assigner", "argmax"): ({P.Assigner, SourceAssigner}, True),
    ("assigner", "hungarian"): ({P.Assigner}, True),
    ("segmenter", "sim_ground_truth"): (_MASKS, True),
    ("segmenter", "depth_tabletop"): (_MASKS, True),
    ("segmenter", "uois"): (_MASKS, False),
    ("robot", "pybullet_panda"): ({P.RobotBackend}, True),
}

#: Datasets whose ``problems`` takes ``skip=`` (ids not to build).
TAKES_SKIP = {"sim", "lvis", "apc", "folder"}

BUILTINS = builtin_entry_points()
REGISTRY = Registry([PluginInfo(kind, name, value, "objm", "0") for kind, name, value in BUILTINS])


# ---------------------------------------------------------------------------- structural check on a class
def members(proto: type) -> dict[str, bool]:
    """A protocol's members → whether each is a method (vs a property or plain attribute)."""
    out: dict[str, bool] = {}
    for base in reversed(proto.__mro__):
        if base in (Protocol, object) or not getattr(base, "_is_protocol", False):
            continue
        out.update({name: False for name in vars(base).get("__annotations__", {})})
        for name, value in vars(base).items():
            if not name.startswith("_"):
                out[name] = isinstance(value, (classmethod, staticmethod)) or inspect.isfunction(value)
    return out


def _stored_attributes(cls: type) -> set[str]:
    """Attribute names that some function defined on ``cls`` (or a base) assigns (``self.x = …``)."""
    names: set[str] = set()
    for klass in cls.__mro__[:-1]:
        for value in vars(klass).values():
            fn = value.__func__ if isinstance(value, (classmethod, staticmethod)) else value
            if inspect.isfunction(fn):
                names |= {i.argval for i in dis.get_instructions(fn) if i.opname == "STORE_ATTR"}
    return names


def declares(cls: type, proto: type) -> bool:
    """Whether instances of ``cls`` will satisfy ``proto``, judged from the class alone.

    A method member must be a callable on the class; a property member may be a property or
    attribute on the class, or an attribute that a function of the class assigns.
    """
    stored = None
    for name, is_method in members(proto).items():
        value = inspect.getattr_static(cls, name, None)
        if is_method:
            if value is None or not callable(getattr(cls, name)):
                return False
        elif value is None:
            stored = _stored_attributes(cls) if stored is None else stored
            if name not in stored:
                return False
    return True


# ---------------------------------------------------------------------------- tests
def test_every_builtin_entry_point_has_expectations():
    assert {(kind, name) for kind, name, _ in BUILTINS} == set(EXPECTED)


def test_every_kind_has_a_protocol():
    assert set(P.KIND_PROTOCOLS) == set(KINDS)


@pytest.mark.parametrize("kind,name", sorted(EXPECTED), ids=lambda v: str(v))
def test_builtin_satisfies_its_kind_and_exactly_its_capabilities(kind, name):
    want, cheap = EXPECTED[(kind, name)]
    assert P.KIND_PROTOCOLS[kind] in want
    cls = REGISTRY.load(kind, name)
    got = {proto for proto in ALL if declares(cls, proto)}
    assert {p.__name__ for p in got} == {p.__name__ for p in want}
    if cheap:  # the real check the callers make, on an instance built with the defaults
        obj = cls()
        assert {p.__name__ for p in ALL if isinstance(obj, p)} == {p.__name__ for p in want}


def test_method_only_protocols_check_classes_with_issubclass():
    assert issubclass(REGISTRY.load("matcher", "clip_semfeat"), P.BatchingMatcher)
    assert issubclass(REGISTRY.load("segmenter", "uois"), P.MaskSegmenter)
    assert not issubclass(REGISTRY.load("matcher", "random"), P.PreparingMatcher)


@pytest.mark.parametrize("kind,name,proto,want", [
    ("dataset", "lvis", P.FetchableDataset, True),
    ("dataset", "apc", P.FetchableDataset, True),
    ("dataset", "sim", P.FetchableDataset, False),
    ("matcher", "clip_semfeat", P.ModelBackedClass, True),
    ("extractor", "timm", P.ModelBackedClass, True),
    ("matcher", "colour_hist", P.ModelBackedClass, False),
])
def test_class_level_capabilities_are_seen_with_isinstance_on_the_class(kind, name, proto, want):
    # objm data fetch / objm models list check the loaded class object, never an instance.
    assert isinstance(REGISTRY.load(kind, name), proto) is want


@pytest.mark.parametrize("name", sorted(n for k, n in EXPECTED if k == "dataset"))
def test_datasets_that_take_skip(name):
    cls = REGISTRY.load("dataset", name)
    assert P.accepts_keyword(cls.problems, "skip") is (name in TAKES_SKIP)


def test_accepts_keyword():
    def plain(seed): ...
    def keyword(seed, *, skip=None): ...
    def positional_only(skip, /): ...
    def var(seed, **kw): ...

    assert P.accepts_keyword(keyword, "skip") and not P.accepts_keyword(plain, "skip")
    assert not P.accepts_keyword(positional_only, "skip")
    assert not P.accepts_keyword(var, "skip") and P.accepts_keyword(var, "skip", var_keyword=True)
    assert not P.accepts_keyword(len, "skip")  # builtin without an inspectable keyword
    assert P.accepts_keyword(REGISTRY.load("segmenter", "sim_ground_truth")().masks, "seg", var_keyword=True)


def test_a_missing_method_or_attribute_fails_the_check():
    class NoBatch:
        def similarity(self, source, target, labels): ...
        def prepare(self, crops): ...

    class NoCount:
        def __init__(self):
            self.classes = ["a"]

        def problems(self, seed): ...
        def problem_id(self, index): ...

    assert declares(NoBatch, P.PreparingMatcher) and not declares(NoBatch, P.BatchingMatcher)
    assert not isinstance(NoBatch(), P.BatchingMatcher)
    assert declares(NoCount, P.Dataset) and not declares(NoCount, P.IndexedDataset)
    assert isinstance(NoCount(), P.Dataset) and not isinstance(NoCount(), P.IndexedDataset)
    NoCount.similarity_many = None  # a method set to None is "absent" for isinstance, as for declares
    assert not declares(NoCount, P.BatchingMatcher) and not isinstance(NoCount(), P.BatchingMatcher)


def test_the_third_party_example_plugin_is_a_matcher(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "tests" / "plugin_example"))
    monkeypatch.delitem(sys.modules, "objm_example_plugin", raising=False)
    reg = Registry([PluginInfo("matcher", "mask_area", "objm_example_plugin:MaskAreaMatcher",
                               "objm-example-plugin", "0.1.0")])
    cls = reg.load("matcher", "mask_area")
    matcher: Any = cls()
    assert isinstance(matcher, P.Matcher) and issubclass(cls, P.Matcher)
    assert [p.__name__ for p in ALL if isinstance(matcher, p)] == ["Matcher"]
    assert Path(inspect.getfile(cls)).is_relative_to(REPO / "tests" / "plugin_example")
