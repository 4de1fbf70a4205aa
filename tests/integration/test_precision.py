"""Precision (issue 17 §3–4): the CPU bf16 path, float32 pinned by the paper's presets, the cache
keyed on the precision, float16 storage leaving every built-in matcher's assignments unchanged on
sim, and a warm run that imports no model library."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from omegaconf import OmegaConf

from conftest import read_jsonl
from objm.config.compose import compose
from tiny_models import TINY_CLIP, TINY_TIMM, make_crop, make_crops

LABELS = ["red", "green", "blue", "yellow"]


def _tiny_clip(**options):
    from objm_plugins.extractors.clip import ClipExtractor

    return ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, device="cpu", **options)


# --- compute precision ----------------------------------------------------------------------------

def test_bf16_on_the_cpu_agrees_with_fp32_and_is_cached_apart(tiny_clip, tmp_path):
    from objm.embedding.matcher import EmbeddingMatcher

    crops = make_crops(LABELS)
    fp32, bf16 = _tiny_clip(precision="fp32"), _tiny_clip(precision="bf16")
    assert (fp32.dtype_name, bf16.dtype_name) == ("float32", "bfloat16")
    assert str(bf16.model.visual.conv1.weight.dtype) == "torch.bfloat16"  # the network itself runs in bf16
    a, b = fp32.encode_images(crops), bf16.encode_images(crops)
    assert b.dtype == np.float32 and np.allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-5)
    cosine = np.sum(a * b, axis=1)
    assert cosine.min() > 0.99 and not np.array_equal(a, b)  # close, and really another computation
    # The precision is part of the cache key: bf16 features are never served to an fp32 run.
    assert fp32.signature["dtype"] == "float32" and bf16.signature["dtype"] == "bfloat16"
    m32, m16 = EmbeddingMatcher(fp32), EmbeddingMatcher(bf16)
    assert m32._images.cache.namespace != m16._images.cache.namespace
    m16.prepare(crops)
    m32.prepare(crops)
    assert m32.stats()["crops_embedded"] == len(crops)  # nothing from the bf16 namespace


X86_AVX2 = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse sse2 avx avx2 fma\n"
X86_AMX = "processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"
ARM_BF16 = "processor\t: 0\nFeatures\t: fp asimd sve bf16 i8mm\n"


@pytest.mark.parametrize("cpuinfo, native", [(X86_AVX2, False), (X86_AMX, True), (ARM_BF16, True),
                                             ("processor\t: 0\n", None), ("", None)])
def test_native_bf16_is_read_from_the_cpus_flags(cpuinfo, native):
    from objm.embedding.devices import native_bf16

    assert native_bf16(cpuinfo) is native


@pytest.mark.parametrize("native, warned", [(False, True), (True, False), (None, False)])
def test_bf16_on_a_cpu_that_emulates_it_is_warned_about_when_the_model_is_built(tiny_clip, monkeypatch, caplog,
                                                                                  native, warned):
    from objm_plugins.extractors import _torch_base

    monkeypatch.setattr(_torch_base, "native_bf16", lambda: native)
    extractor = _tiny_clip(precision="bf16")
    caplog.clear()
    with caplog.at_level("WARNING", logger="objm.weights"):
        extractor.model
    said = [r.getMessage() for r in caplog.records if "bfloat16" in r.getMessage()]
    assert bool(said) is warned
    if warned:
        assert "precision=fp32" in said[0] and "slower" in said[0]
    caplog.clear()
    with caplog.at_level("WARNING", logger="objm.weights"):
        _tiny_clip(precision="fp32").model  # fp32 is never warned about
    assert not [r for r in caplog.records if "bfloat16" in r.getMessage()]


def test_precision_is_auto_by_default_and_fp32_in_the_papers_presets():
    def precision(command, overrides):
        return OmegaConf.to_container(compose(command, overrides).matcher, resolve=True)["precision"]

    assert precision("run", ["matcher=clip_semfeat"]) == "auto"
    for command, preset in (("run", "table1_lvis"), ("run", "table1_apc"), ("rearrange", "table3_sim"),
                            ("classify", "table2_prompts")):
        for matcher in ("clip_semfeat", "alexnet_s"):
            assert precision(command, [f"experiment={preset}", f"matcher={matcher}"]) == "fp32", (preset, matcher)
    # One knob for a whole sweep (weight-free matchers have no precision key), one key for one run.
    assert precision("run", ["experiment=table1_lvis", "matcher=clip_visual", "fidelity.precision=bf16"]) == "bf16"
    assert precision("run", ["experiment=table1_lvis", "matcher=clip_visual", "matcher.precision=bf16"]) == "bf16"
    fused = OmegaConf.to_container(compose("run", ["experiment=table1_lvis", "matcher=fused"]).matcher, resolve=True)
    assert fused["precision"] == "fp32" and {p["precision"] for p in fused["part_args"].values()} == {"fp32"}


def test_half_precision_on_the_cpu_is_refused_in_one_line():
    from objm.errors import ConfigError

    with pytest.raises(ConfigError, match="precision=fp16 is not supported on the CPU") as info:
        _tiny_clip(precision="fp16")
    assert "bf16" in info.value.hint


# --- start-up -------------------------------------------------------------------------------------

def test_a_warm_matcher_needs_neither_torch_nor_open_clip(monkeypatch):
    from objm_plugins.matchers.clip_semfeat import ClipSemFeatMatcher

    crops = make_crops(LABELS, prefix="warm")
    rng = np.random.default_rng(0)
    # Fill the caches with a fake CLIP (no model build), as an earlier run would have.
    first = ClipSemFeatMatcher(allow_random_weights=True, device="cpu")
    first._images.encode = lambda items: rng.normal(size=(len(items), 512)).astype(np.float32)
    first.extractor.encode_texts = lambda texts: rng.normal(size=(len(texts), 512)).astype(np.float32)
    first.prepare(crops)
    # The next run: the model libraries cannot even be imported, and everything still works.
    for module in ("torch", "open_clip", "torchvision"):
        monkeypatch.setitem(sys.modules, module, None)
    again = ClipSemFeatMatcher(allow_random_weights=True, device="cpu")
    again.prepare(crops)
    problem = _problem(crops)
    s = again.similarity_many([problem])[0]
    assert s.shape == (4, 4) and again.stats()["crops_embedded"] == 0 and again.stats()["text_cache_hits"] == 4
    np.testing.assert_allclose(s, first.similarity_many([problem])[0], rtol=1e-6)


def test_an_unknown_architecture_is_still_refused_with_suggestions():
    from objm.errors import ConfigError
    from objm_plugins.extractors.clip import ClipExtractor, shipped_architectures

    assert "ViT-B-32" in shipped_architectures() and "ViT-B-33" not in shipped_architectures()
    with pytest.raises(ConfigError, match="open_clip has no model 'ViT-B-33'.*ViT-B-32"):
        ClipExtractor(model="ViT-B-33", allow_random_weights=True)


def _problem(crops):
    from objm.types import MatchingProblem

    return MatchingProblem(id="p", source=list(reversed(crops)), target=list(crops), labels=LABELS)


# --- storage precision ----------------------------------------------------------------------------

MODEL_MATCHERS = ["alexnet_s", "resnet50_s", "resnet50_g", "clip_visual", "clip_semfeat", "clip_discrete", "visual",
                  "fused"]
# The CLIP matchers run the model runs use (ViT-B-32, random weights): the tiny CLIP's random features
# are nearly all alike (cosines >= 0.95, S within 0.0005-0.06), so that its assignments are ties that
# any rounding breaks differently; timm's tiny test ViT stands in for DINOv2.
TINY = {"visual": [f"matcher.extractor.model={TINY_TIMM}"]}


@pytest.mark.slow
@pytest.mark.parametrize("name", MODEL_MATCHERS)
def test_float16_cache_gives_every_matcher_the_float32_assignments_on_sim(cli, tmp_path, monkeypatch, name):
    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path / "cache"))  # cold: no other test's features
    runs = {}
    for dtype in ("float32", "float16"):
        args = ["run", f"matcher={name}", "matcher.allow_random_weights=true", "dataset=sim", "n_way=4",
                "n_problems=4", "device=cpu", "plots=false", f"matcher.cache_dtype={dtype}", *TINY.get(name, [])]
        for attempt in ("cold", "warm"):  # the second run computes from the features read back
            code, out, err = cli(*args, f"hydra.run.dir={tmp_path / dtype / attempt}")
            assert code == 0, err
            runs[dtype, attempt] = [r["assignment"] for r in read_jsonl(tmp_path / dtype / attempt / "problems.jsonl")]
    assert runs["float16", "cold"] == runs["float16", "warm"] == runs["float32", "warm"] == runs["float32", "cold"]
    assert len(runs["float32", "cold"]) == 4
    halves = list((tmp_path / "cache" / "embeddings").glob("*/*/seg-*.keys"))
    assert any(f.read_text().split("\n", 1)[0].endswith(" dtype=float16") for f in halves)


def test_float16_cache_segments_say_so_and_the_rerun_reads_them(tiny_clip, tmp_path, monkeypatch):
    from objm.embedding.matcher import EmbeddingMatcher

    monkeypatch.setenv("OBJM_CACHE_DIR", str(tmp_path))
    crops = [make_crop(lab, f"s/{i}", size=32, seed=i) for i, lab in enumerate(LABELS)]
    first = EmbeddingMatcher(_tiny_clip(), cache_dtype="float16")
    first.prepare(crops)
    headers = [f.read_text().splitlines()[0] for f in first._images.cache.path.glob("seg-*.keys")]
    assert len(headers) == 1 and headers[0].endswith(" dtype=float16")
    again = EmbeddingMatcher(_tiny_clip(), cache_dtype="float16")
    again.prepare(crops)
    assert again.stats()["cache_hits"] == len(crops) and again.stats()["crops_embedded"] == 0
    np.testing.assert_array_equal(again.features(crops), first.features(crops))
    with pytest.raises(Exception, match="cache_dtype must be one of float32, float16"):
        EmbeddingMatcher(_tiny_clip(), cache=False, cache_dtype="int8")
