"""Weights as a user expects them: local path → cache → download, offline errors, integrity, pull/list."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from conftest import run_objm
from http_fixture import LocalServer
from objm.errors import DataError
from objm.weights.resolve import (WeightsFile, WeightsMissingError, WeightsSpec, check_integrity, locate, pull, resolve,
                          weights_dir)

OFFLINE_ENVS = ("OBJM_OFFLINE", "HF_HUB_OFFLINE")


@pytest.fixture(autouse=True)
def isolated(isolated_caches, monkeypatch):
    """Own caches (objm, Hugging Face, torch hub) and no download unless a test allows it."""
    for var in ("HF_HUB_OFFLINE", "OBJM_WEIGHTS_MIRROR", "HF_ENDPOINT", "HF_HOME"):
        monkeypatch.delenv(var, raising=False)
    return isolated_caches


def _checkpoint(path: Path, seed: int = 0) -> Path:
    import torch
    from safetensors.torch import save_file

    torch.manual_seed(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".safetensors":
        save_file({"w": torch.randn(4, 4)}, str(path))
    else:
        torch.save({"w": torch.randn(4, 4)}, path)
    return path


def _url_spec(filename: str, prefix: str | None, url: str = "https://example.invalid/m/") -> WeightsSpec:
    wf = WeightsFile(role="checkpoint", filename=filename, url=url + filename, sha256_prefix=prefix)
    return WeightsSpec(identity="torchvision:tiny/TEST", family="torchvision", arch="tiny", files=(wf,))


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _hf_cache_file(root: Path, repo: str, filename: str, data: bytes, *, blob: str | None = None) -> Path:
    """A file laid out as huggingface_hub caches it: snapshots/<commit>/<name> → blobs/<etag>."""
    base = root / f"models--{repo.replace('/', '--')}"
    commit = "c0ffee" + "0" * 34
    etag = blob or hashlib.sha256(data).hexdigest()
    (base / "blobs").mkdir(parents=True, exist_ok=True)
    (base / "blobs" / etag).write_bytes(data)
    (base / "refs").mkdir(exist_ok=True)
    (base / "refs" / "main").write_text(commit)
    snap = base / "snapshots" / commit
    snap.mkdir(parents=True, exist_ok=True)
    link = snap / filename
    if link.exists() or link.is_symlink():
        link.unlink()
    link.symlink_to(os.path.relpath(base / "blobs" / etag, snap))
    return link


def _hf_spec(repo: str = "org/tiny") -> WeightsSpec:
    wf = WeightsFile(role="checkpoint", filename="model.safetensors", hf_repo=repo,
                     hf_filenames=("model.safetensors", "pytorch_model.bin"))
    return WeightsSpec(identity=f"timm:hf-hub:{repo}", family="timm", arch="tiny", files=(wf,))


# --- the missing-weights message ---------------------------------------------------------------


@pytest.mark.parametrize("env", OFFLINE_ENVS)
def test_offline_and_not_cached_is_one_clear_line(monkeypatch, env):
    monkeypatch.delenv("OBJM_OFFLINE")
    monkeypatch.setenv(env, "1")
    with pytest.raises(WeightsMissingError) as info:
        resolve(_url_spec("tiny-00000000.pth", "00000000"))
    err = info.value
    text = str(err)
    assert err.exit_code == 2 and "\n" not in text
    assert "torchvision:tiny/TEST" in text and f"{env}=1" in text
    assert "objm models pull torchvision:tiny/TEST" in text and "matcher.weights=/path/to/file" in text


def _model_matchers() -> list[str]:
    from objm.registry import default_registry

    reg = default_registry()
    return [n for n in reg.names("matcher") if hasattr(reg.load("matcher", n), "weights_identity_for")]


MODEL_MATCHERS = _model_matchers()


def test_every_paper_matcher_is_model_backed():
    assert {"alexnet_s", "resnet50_s", "resnet50_g", "clip_visual", "clip_semfeat", "clip_discrete",
            "visual"} <= set(MODEL_MATCHERS)


@pytest.mark.parametrize("name", MODEL_MATCHERS)
def test_run_without_weights_fails_before_any_work(cli, toy_plugins, tmp_path, name):
    run_dir = tmp_path / "run"
    code, out, err = cli("run", f"matcher={name}", "dataset=toy", "n_problems=2", f"hydra.run.dir={run_dir}")
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("pybullet build")]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: pretrained weights "), err
    assert "Traceback" not in err and "objm models pull " in err and "matcher.weights=/path/to/file" in err
    assert not (run_dir / "results.json").exists() and not (run_dir / "problems.jsonl").exists()


@pytest.mark.slow
def test_default_run_offline_on_sim_exits_2_in_seconds(tmp_path):
    """The issue's done criterion, as a user types it (a subprocess, the real sim dataset)."""
    proc = run_objm("run", "dataset=sim", f"hydra.run.dir={tmp_path / 'run'}",
                    env={"OBJM_OFFLINE": "1", "OBJM_CACHE_DIR": str(tmp_path / "c")}, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "error: pretrained weights open_clip:ViT-B-32/openai are not available" in proc.stderr
    assert "objm models pull open_clip:ViT-B-32/openai" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "run" / "results.json").exists()


# --- resolution order ---------------------------------------------------------------------------


def test_explicit_local_file_wins_and_names_its_content(tmp_path):
    ckpt = _checkpoint(tmp_path / "mine.safetensors")
    resolved = resolve(_url_spec("tiny-00000000.pth", "00000000"), local=ckpt)
    assert resolved.source == "local" and resolved.checkpoint == ckpt
    assert resolved.identity == f"torchvision:tiny/file:mine.safetensors#{_sha(ckpt)[:12]}"
    _checkpoint(ckpt, seed=1)  # new bytes, new identity: the embedding cache cannot serve stale vectors
    assert resolve(_url_spec("x.pth", None), local=ckpt).fingerprint != resolved.fingerprint


def test_explicit_local_folder(tmp_path):
    folder = tmp_path / "ckpts"
    _checkpoint(folder / "any-name.pth")
    assert resolve(_url_spec("tiny.pth", None), local=folder).checkpoint == folder / "any-name.pth"
    _checkpoint(folder / "second.safetensors")
    with pytest.raises(DataError, match="several checkpoints"):
        resolve(_url_spec("tiny.pth", None), local=folder)


def test_explicit_local_path_that_is_absent_or_unsafe(tmp_path):
    with pytest.raises(WeightsMissingError, match="does not exist"):
        resolve(_url_spec("tiny.pth", None), local=tmp_path / "nope.pth", option="matcher.weights")
    (tmp_path / "model.pkl").write_bytes(b"x")
    with pytest.raises(DataError, match="not a checkpoint objm can load safely"):
        resolve(_url_spec("tiny.pth", None), local=tmp_path / "model.pkl")


def test_cached_files_are_found_offline(isolated):
    spec = _url_spec("tiny-abc.pth", None)
    # torch hub's cache (filled by other tools) counts as a local cache.
    hub = _checkpoint(isolated / "torch" / "hub" / "checkpoints" / "tiny-abc.pth")
    assert resolve(spec).checkpoint == hub and resolve(spec).source == "cache"
    ours = _checkpoint(weights_dir("url") / "tiny-abc.pth")  # objm's own cache comes first
    assert locate(spec) == {"checkpoint": ours}


def test_hugging_face_cache_layout_is_found_and_verified(isolated):
    data = b"tensor bytes"
    link = _hf_cache_file(isolated / "hf", "org/tiny", "model.safetensors", data)
    resolved = resolve(_hf_spec())
    assert resolved.checkpoint == link and resolved.fingerprint.endswith("#c0ffee0000000000")
    assert check_integrity(link, _hf_spec().files[0]) is None
    bad = _hf_cache_file(isolated / "hf", "org/bad", "model.safetensors", data, blob="f" * 64)
    assert "differs from its blob name" in check_integrity(bad, _hf_spec("org/bad").files[0])


def test_hf_download_uses_objm_cache_and_retries_a_corrupt_copy(isolated, monkeypatch):
    import huggingface_hub

    monkeypatch.delenv("OBJM_OFFLINE")
    calls = []

    def fake_download(repo, filename, *, cache_dir, force_download, **kwargs):
        calls.append((repo, filename, force_download))
        if filename == "model.safetensors":
            raise type("EntryNotFoundError", (Exception,), {})("no such file")
        corrupt = not force_download
        return str(_hf_cache_file(Path(cache_dir), repo, filename, b"weights",
                                  blob="0" * 64 if corrupt else None))

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", fake_download)
    monkeypatch.setattr("objm.weights.network.probe", lambda url, **kw: None)  # the hub "answers"
    resolved = resolve(_hf_spec(), progress=False)
    assert resolved.source == "download" and resolved.checkpoint.name == "pytorch_model.bin"
    assert str(weights_dir("huggingface")) in str(resolved.checkpoint)
    assert calls == [("org/tiny", "model.safetensors", False), ("org/tiny", "pytorch_model.bin", False),
                     ("org/tiny", "model.safetensors", True), ("org/tiny", "pytorch_model.bin", True)]


def test_hf_download_failure_is_a_missing_weights_error(monkeypatch):
    import huggingface_hub

    monkeypatch.delenv("OBJM_OFFLINE")

    def no_network(*args, **kwargs):
        raise ConnectionError("Name or service not known")

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", no_network)
    monkeypatch.setattr("objm.weights.network.probe", lambda url, **kw: None)  # the probe passes, the download fails
    with pytest.raises(WeightsMissingError, match="download from Hugging Face repo org/tiny failed"):
        resolve(_hf_spec(), progress=False)


# --- downloads from a (local) server --------------------------------------------------------------


def test_download_through_a_mirror_checks_the_file_name_hash(tmp_path, monkeypatch):
    served = tmp_path / "served"
    good = _checkpoint(served / "tmp.pth")
    name = f"tiny-{_sha(good)[:8]}.pth"
    good.rename(served / name)
    bad_name = "tiny-00000000.pth"
    _checkpoint(served / bad_name)
    monkeypatch.delenv("OBJM_OFFLINE")
    with LocalServer(served) as server:
        monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", server.url)
        resolved = resolve(_url_spec(name, _sha(served / name)[:8]), progress=False)
        assert resolved.source == "download" and resolved.checkpoint == weights_dir("url") / name
        assert resolve(_url_spec(name, None)).source == "cache"  # the second time: no request
        assert len(server.state.requests) == 1
        with pytest.raises(DataError, match="integrity check failed"):
            resolve(_url_spec(bad_name, "00000000"), progress=False)
        assert not (weights_dir("url") / bad_name).exists()


def test_pull_verifies_and_replaces_a_corrupt_cached_copy(tmp_path, monkeypatch):
    served = tmp_path / "served"
    good = _checkpoint(served / "tmp.pth")
    name = f"tiny-{_sha(good)[:8]}.pth"
    good.rename(served / name)
    spec = _url_spec(name, _sha(served / name)[:8])
    (weights_dir("url") / name).write_bytes(b"corrupt")  # looks cached, is not
    with pytest.raises(WeightsMissingError, match="cached copy is corrupt"):
        pull(spec, progress=False)  # offline
    monkeypatch.delenv("OBJM_OFFLINE")
    with LocalServer(served) as server:
        monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", server.url)
        assert pull(spec, progress=False).source == "download"
        assert pull(spec, progress=False).source == "cache"
    assert _sha(weights_dir("url") / name) == _sha(served / name)


# --- the CLI ------------------------------------------------------------------------------------


@pytest.fixture
def wide_console():
    """Tables wide enough that cells are not wrapped (the in-process console is 80 columns)."""
    from objm.console import out

    saved = out._width
    out.width = 250
    yield
    out._width = saved


def test_models_list_shows_every_model_backed_plugin(cli, wide_console):
    code, out, err = cli("models", "list")
    assert code == 0, err
    for name in MODEL_MATCHERS + ["clip", "alexnet_conv3", "resnet50_spatial", "resnet50_global", "timm"]:
        assert f"│ {name} " in out
    for identity in ("open_clip:ViT-B-32/openai", "torchvision:alexnet/IMAGENET1K_V1",
                     "torchvision:resnet50/IMAGENET1K_V1", "timm:vit_small_patch14_dinov2.lvd142m"):
        assert identity in out
    assert "colour_hist" not in out and "│ no " in out


@pytest.mark.slow
def test_models_pull_and_list_through_the_cli(cli, tmp_path, monkeypatch, wide_console):
    import objm.weights.sources as sources

    served = tmp_path / "served"
    ckpt = _checkpoint(served / "tmp.pth")
    name = f"alexnet-tiny-{_sha(ckpt)[:8]}.pth"
    ckpt.rename(served / name)
    real = sources.torchvision_spec
    monkeypatch.setattr(sources, "torchvision_spec", lambda arch, tag: WeightsSpec(
        f"torchvision:{arch}/{tag}", "torchvision", arch, (WeightsFile(
            "checkpoint", name, url=f"https://example.invalid/{name}", sha256_prefix=_sha(served / name)[:8]),))
        if arch == "alexnet" else real(arch, tag))
    code, _, err = cli("models", "pull", "alexnet_s")
    assert code == 2 and "OBJM_OFFLINE=1 is set" in err and "objm models pull" not in err  # offline
    monkeypatch.delenv("OBJM_OFFLINE")
    with LocalServer(served) as server:
        monkeypatch.setenv("OBJM_WEIGHTS_MIRROR", server.url)
        code, out, err = cli("models", "pull", "alexnet_s", "torchvision:alexnet/IMAGENET1K_V1")
    assert code == 0, err
    rows = [line for line in out.splitlines() if "torchvision:alexnet/IMAGENET1K_V1" in line]
    assert len(rows) == 2 and all("│ ok " in row for row in rows)
    assert len(server.state.requests) == 1  # one download serves both names
    code, out, _ = cli("models", "list")
    row = next(line for line in out.splitlines() if "│ alexnet_s " in line)
    assert "│ yes " in row and str(weights_dir("url")) in out.replace("\n", "")


@pytest.mark.slow
def test_models_pull_unknown_name(cli):
    code, _, err = cli("models", "pull", "clip_semfaet")
    assert code == 2 and "neither a model-backed matcher/extractor nor a weights identity" in err
    code, _, err = cli("models", "pull", "open_clip:ViT-B-32/nosuchtag")
    assert code == 2 and "open_clip has no pretrained weights 'nosuchtag'" in err


def test_identities_round_trip():
    from objm.weights.sources import spec_from_identity

    for identity in ("open_clip:ViT-B-32/openai", "torchvision:resnet50/IMAGENET1K_V1",
                     "timm:vit_small_patch14_dinov2.lvd142m", "open_clip:hf-hub:laion/CLIP-ViT-B-32-laion2B-s34B-b79K"):
        assert spec_from_identity(identity).identity == identity
    assert spec_from_identity("timm:resnet50").identity.startswith("timm:resnet50.")  # timm's default tag
    spec = spec_from_identity("torchvision:alexnet/IMAGENET1K_V1")
    assert spec.files[0].sha256_prefix == "7be5be79"
    assert spec_from_identity("open_clip:ViT-B-32/openai").files[0].hf_filenames[0].endswith(".safetensors")
