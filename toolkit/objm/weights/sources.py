"""Where each model library publishes its weights: open_clip, torchvision, timm → :class:`WeightsSpec`.

Each builder reads the library's own registry of pretrained weights (so any
model/pretrained pair the installed library knows works), and says which files to fetch
and how to check them. The libraries are imported inside the builders: importing this
module costs nothing. Answers are remembered on disk per library version
(:mod:`objm.weights.spec_memo`), so asking again — ``objm models list``, a run's weights
check — imports no model library.
"""

from __future__ import annotations

import difflib
import os
import re

from objm.errors import ConfigError
from objm.weights.resolve import WeightsFile, WeightsSpec
from objm.weights.spec_memo import remembered

__all__ = ["open_clip_spec", "torchvision_spec", "timm_spec", "spec_from_identity", "FAMILIES"]

#: Weight families and an example identity of each (for error messages).
FAMILIES = {
    "open_clip": "open_clip:ViT-B-32/openai",
    "torchvision": "torchvision:alexnet/IMAGENET1K_V1",
    "timm": "timm:vit_small_patch14_dinov2.lvd142m",
}

_HF_SCHEMA = "hf-hub:"
_OPEN_CLIP_CONFIG = "open_clip_config.json"
_OPEN_CLIP_CHECKPOINTS = ("open_clip_model.safetensors", "open_clip_pytorch_model.bin")
_TIMM_CHECKPOINTS = ("model.safetensors", "pytorch_model.bin")
_HEX = re.compile(r"^[0-9a-f]{8,64}$")


def _suggest(value: str, options: list[str]) -> str:
    close = difflib.get_close_matches(value, options, n=3, cutoff=0.5)
    return f"did you mean {' or '.join(close)}?" if close else f"e.g. {', '.join(options[:6])}"


def _safe_first(filename: str) -> tuple[str, ...]:
    """A published pickle's safetensors twin first (open_clip's own preference), then the file."""
    if filename == "open_clip_pytorch_model.bin":
        return _OPEN_CLIP_CHECKPOINTS
    if filename.endswith((".bin", ".pth")):
        return (filename[:-4] + ".safetensors", filename)
    return (filename,)


def _url_file(url: str, role: str = "checkpoint") -> WeightsFile:
    """A URL-hosted checkpoint, with the hash its URL or name embeds (open_clip, torchvision)."""
    filename = os.path.basename(url)
    sha256 = prefix = None
    parent = url.rstrip("/").split("/")[-2] if url.count("/") > 3 else ""
    if "openaipublic" in url and _HEX.match(parent) and len(parent) == 64:
        sha256 = parent  # OpenAI's URLs hold the full sha256 as the folder name
    else:
        tail = os.path.splitext(filename)[0].rsplit("-", 1)[-1]
        if "-" in filename and _HEX.match(tail):
            prefix = tail  # torchvision/open_clip file names end in a sha256 prefix: resnet50-0676ba61.pth
    return WeightsFile(role=role, filename=filename, url=url, sha256=sha256, sha256_prefix=prefix)


def _hf_files(repo: str, config: str | None, checkpoints: tuple[str, ...]) -> tuple[WeightsFile, ...]:
    files = []
    if config:
        files.append(WeightsFile(role="config", filename=config, hf_repo=repo, hf_filenames=(config,)))
    files.append(WeightsFile(role="checkpoint", filename=checkpoints[0], hf_repo=repo, hf_filenames=checkpoints))
    return tuple(files)


def open_clip_spec(model: str, pretrained: str | None) -> WeightsSpec:
    """The weights of an open_clip model (remembered per open_clip version).

    Args:
        model: an architecture open_clip knows (``ViT-B-32``) or ``hf-hub:org/repo``.
        pretrained: the pretrained tag (``openai``, ``laion2b_s34b_b79k``); ignored for ``hf-hub:``.

    Returns:
        The spec: Hugging Face files where open_clip lists them (safetensors preferred), else its URL.

    Raises:
        ConfigError: an unknown architecture, or a tag open_clip has no weights for.
    """
    if model.startswith(_HF_SCHEMA):
        repo = model[len(_HF_SCHEMA):].strip("/")
        return WeightsSpec(identity=f"open_clip:{_HF_SCHEMA}{repo}", family="open_clip", arch=model,
                           files=_hf_files(repo, _OPEN_CLIP_CONFIG, _OPEN_CLIP_CHECKPOINTS))
    return remembered(("open_clip_spec", model, str(pretrained)), "open_clip_torch",
                      lambda: _open_clip_spec(model, pretrained))


def _open_clip_spec(model: str, pretrained: str | None) -> WeightsSpec:
    import open_clip

    models = open_clip.list_models()
    if model not in models:
        raise ConfigError(f"open_clip has no model {model!r}", hint=_suggest(model, models))
    if not pretrained:
        raise ConfigError(f"no pretrained tag given for open_clip model {model!r}",
                          hint=f"tags: {', '.join(open_clip.list_pretrained_tags_by_model(model)) or '(none)'}; "
                               "or use allow_random_weights=true for tests")
    cfg = open_clip.get_pretrained_cfg(model, pretrained)
    if not cfg:
        tags = open_clip.list_pretrained_tags_by_model(model)
        raise ConfigError(f"open_clip has no pretrained weights {pretrained!r} for {model!r}",
                          hint=f"its tags: {', '.join(tags)}" if tags else "it has no published weights")
    tag = pretrained.lower().replace("-", "_")  # open_clip's own tag normalisation
    identity = f"open_clip:{model}/{tag}"
    if cfg.get("hf_hub"):
        repo, filename = os.path.split(cfg["hf_hub"])
        files = _hf_files(repo, None, _safe_first(filename) if filename else _OPEN_CLIP_CHECKPOINTS)
    elif cfg.get("url"):
        files = (_url_file(cfg["url"]),)
    else:
        raise ConfigError(f"open_clip lists no download location for {model}/{pretrained}")
    return WeightsSpec(identity=identity, family="open_clip", arch=model, files=files)


def torchvision_spec(arch: str, tag: str) -> WeightsSpec:
    """The weights of a torchvision classification model (remembered per torchvision version).

    Args:
        arch: torchvision model name (``alexnet``, ``resnet50``).
        tag: weights enum member (``IMAGENET1K_V1``).

    Returns:
        The spec; the file name's sha256 prefix is checked after download.

    Raises:
        ConfigError: an unknown model or tag.
    """
    return remembered(("torchvision_spec", arch, tag), "torchvision", lambda: _torchvision_spec(arch, tag))


def _torchvision_spec(arch: str, tag: str) -> WeightsSpec:
    from torchvision.models import get_model_weights, list_models

    names = list_models()
    if arch not in names:
        raise ConfigError(f"torchvision has no model {arch!r}", hint=_suggest(arch, names))
    enum = get_model_weights(arch)
    tags = [w.name for w in enum]
    if tag not in tags:
        raise ConfigError(f"torchvision has no weights {tag!r} for {arch}", hint=f"its weights: {', '.join(tags)}")
    weights = enum[tag]
    size = weights.meta.get("_file_size")
    return WeightsSpec(identity=f"torchvision:{arch}/{tag}", family="torchvision", arch=arch,
                       files=(_url_file(weights.url),), approx_size_mb=float(size) if size else None)


def timm_full_name(model: str) -> str:
    """A timm model name with its pretrained tag (``resnet50`` → ``resnet50.a1_in1k``; remembered per timm version).

    Raises:
        ConfigError: an unknown model, or one without published weights.
    """
    if model.startswith(_HF_SCHEMA):
        return model
    return remembered(("timm_full_name", model), "timm", lambda: _timm_full_name(model))


def _timm_full_name(model: str) -> str:
    import timm

    arch = model.split(".", 1)[0]
    if not timm.is_model(arch):
        raise ConfigError(f"timm has no model {arch!r}", hint=_suggest(arch, timm.list_models()))
    cfg = timm.models.get_pretrained_cfg(model, allow_unregistered=False)
    if cfg is None:
        tags = timm.list_pretrained(f"{arch}.*")
        raise ConfigError(f"timm has no pretrained weights {model!r}",
                          hint=f"published: {', '.join(tags)}" if tags else "it has no published weights")
    return f"{cfg.architecture}.{cfg.tag}" if cfg.tag else str(cfg.architecture)


def timm_spec(model: str) -> WeightsSpec:
    """The weights of a timm model.

    Args:
        model: ``arch.tag`` (``vit_small_patch14_dinov2.lvd142m``; no tag = timm's default)
            or ``hf-hub:org/repo``.

    Returns:
        The spec (Hugging Face files where timm lists them, else its URL).

    Raises:
        ConfigError: an unknown model, or one without published weights.
    """
    if model.startswith(_HF_SCHEMA):
        repo = model[len(_HF_SCHEMA):].strip("/")
        return WeightsSpec(identity=f"timm:{_HF_SCHEMA}{repo}", family="timm", arch=model,
                           files=_hf_files(repo, "config.json", _TIMM_CHECKPOINTS))
    return remembered(("timm_spec", model), "timm", lambda: _timm_spec(model))


def _timm_spec(model: str) -> WeightsSpec:
    import timm

    full = timm_full_name(model)
    cfg = timm.models.get_pretrained_cfg(full)
    if cfg.hf_hub_id:
        repo, _, _revision = cfg.hf_hub_id.partition("@")
        names = (cfg.hf_hub_filename,) if cfg.hf_hub_filename else _TIMM_CHECKPOINTS
        files = _hf_files(repo, None, names)
    elif cfg.url:
        files = (_url_file(cfg.url),)
    else:
        raise ConfigError(f"timm lists no download location for {full}")
    return WeightsSpec(identity=f"timm:{full}", family="timm", arch=full, files=files)


def spec_from_identity(identity: str) -> WeightsSpec:
    """The spec an identity string names (what ``objm models pull`` takes).

    Args:
        identity: e.g. ``open_clip:ViT-B-32/openai``, ``torchvision:resnet50/IMAGENET1K_V1``,
            ``timm:vit_small_patch14_dinov2.lvd142m``.

    Raises:
        ConfigError: not an identity of a known family, or a local file's identity.
    """
    family, sep, rest = identity.partition(":")
    if not sep or family not in FAMILIES or not rest:
        raise ConfigError(f"{identity!r} is not a weights identity",
                          hint=f"e.g. {', '.join(FAMILIES.values())}, or a matcher/extractor name")
    if "/file:" in rest:
        raise ConfigError(f"{identity!r} names a local file: there is nothing to download")
    if family == "open_clip":
        if rest.startswith(_HF_SCHEMA):
            return open_clip_spec(rest, None)
        model, _, tag = rest.rpartition("/")
        return open_clip_spec(model or rest, tag if model else None)
    if family == "torchvision":
        arch, _, tag = rest.partition("/")
        if not tag:
            raise ConfigError(f"{identity!r} names no weights tag", hint="e.g. torchvision:resnet50/IMAGENET1K_V1")
        return torchvision_spec(arch, tag)
    return timm_spec(rest)
