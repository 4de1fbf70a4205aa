"""Extractors: every registered one with tiny/random models; the paper's taps; weights that really load."""

from __future__ import annotations

import numpy as np
import pytest

from objm.errors import ConfigError, DataError
from objm.registry import default_registry
from tiny_models import TINY_CLIP, TINY_TIMM, make_crop, make_crops, tiny_clip_dir


# Every test here gets its own weight caches (conftest's isolated_caches), offline.
pytestmark = pytest.mark.usefixtures("isolated_caches")



def _model_extractors() -> list[str]:
    reg = default_registry()
    return [n for n in reg.names("extractor") if hasattr(reg.load("extractor", n), "weights_identity_for")]


#: Settings that make each built-in extractor tiny (the torchvision ones are the real, small-enough archs).
TINY = {"clip": {"model": TINY_CLIP, "pretrained": None}, "timm": {"model": TINY_TIMM}}


@pytest.mark.slow
@pytest.mark.parametrize("name", _model_extractors())
def test_every_model_extractor_embeds_normalised_features(name, tiny_clip):
    extractor = default_registry().create("extractor", name, allow_random_weights=True, device="cpu",
                                          **TINY.get(name, {}))
    assert extractor.weights_identity == "random"
    crops = make_crops(["red", "green"])
    v = extractor.encode_images(crops)
    assert v.dtype == np.float32 and v.shape[0] == 2
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-5)
    # Seeded random initialisation: another instance is the same model (cached embeddings stay valid).
    again = default_registry().create("extractor", name, allow_random_weights=True, device="cpu",
                                      **TINY.get(name, {}))
    np.testing.assert_allclose(again.encode_images(crops), v, atol=1e-6)
    assert extractor.signature == again.signature and extractor.signature["weights"].startswith("random")


@pytest.mark.parametrize(("name", "dim"), [("alexnet_conv3", 256 * 13 * 13), ("resnet50_spatial", 2048 * 7 * 7),
                                           ("resnet50_global", 2048)])
def test_paper_taps_have_the_paper_shapes(name, dim):
    ext = default_registry().create("extractor", name, allow_random_weights=True, device="cpu")
    assert ext.encode_images([make_crop("red", "a", size=40)]).shape == (1, dim)


def test_alexnet_conv3_is_features_up_to_the_fourth_conv_before_its_relu():
    import torch
    from torchvision.models import AlexNet_Weights, alexnet

    from objm_plugins.extractors._torch_base import crop_to_pil
    from objm_plugins.extractors.torchvision_backbones import AlexNetConv3Extractor

    ext = AlexNetConv3Extractor(allow_random_weights=True, device="cpu")
    crop = make_crop("blue", "a", size=30)
    torch.manual_seed(0)  # the extractor's random init seed
    net = alexnet(weights=None).eval()
    x = AlexNet_Weights.IMAGENET1K_V1.transforms()(crop_to_pil(crop))[None]
    with torch.inference_mode():
        ref = net.features[:9](x)
    assert tuple(ref.shape) == (1, 256, 13, 13) and isinstance(net.features[8], torch.nn.Conv2d)
    ref = torch.nn.functional.normalize(ref.flatten(1), dim=-1).numpy()
    np.testing.assert_allclose(ext.encode_images([crop]), ref, atol=1e-5)
    assert (ref < 0).any()  # before the ReLU


def test_clip_weights_really_load_from_a_local_dir(tmp_path, tiny_clip):
    import open_clip
    import torch

    from objm_plugins.extractors.clip import ClipExtractor

    folder, reference = tiny_clip_dir(tmp_path / "tiny")
    crops = make_crops(["red", "yellow"])
    for ext in (ClipExtractor(model=f"local-dir:{folder}", device="cpu"),
                ClipExtractor(model=TINY_CLIP, pretrained=None, weights=str(folder), device="cpu")):
        assert ext.weights_identity.split("/file:")[1].startswith("open_clip_model.safetensors#")
        # The reference: the saved model run by bare open_clip.
        preprocess = open_clip.image_transform(32, is_train=False)
        from objm_plugins.extractors._torch_base import crop_to_pil

        with torch.inference_mode():
            ref = reference.encode_image(torch.stack([preprocess(crop_to_pil(c)) for c in crops]))
            tok = open_clip.get_tokenizer(f"local-dir:{folder}")
            ref_t = reference.encode_text(tok(["A picture of a red", "a dog"]))
        np.testing.assert_allclose(ext.encode_images(crops), torch.nn.functional.normalize(ref, dim=-1).numpy(),
                                   atol=1e-5)
        np.testing.assert_allclose(ext.encode_texts(["A picture of a red", "a dog"]),
                                   torch.nn.functional.normalize(ref_t, dim=-1).numpy(), atol=1e-5)


def test_a_checkpoint_that_does_not_fit_is_an_error(tmp_path, tiny_clip):
    from safetensors.torch import load_file, save_file

    from objm_plugins.extractors.clip import ClipExtractor

    folder, _ = tiny_clip_dir(tmp_path / "tiny")
    state = load_file(str(folder / "open_clip_model.safetensors"))
    state.pop("logit_scale")
    save_file(state, str(folder / "open_clip_model.safetensors"))
    ext = ClipExtractor(model=f"local-dir:{folder}", device="cpu")
    with pytest.raises(DataError, match="cannot load .* into open_clip"):
        ext.encode_images(make_crops(["red"]))


def test_timm_weights_load_from_a_file(tmp_path):
    import timm
    import torch
    from safetensors.torch import save_file

    from objm_plugins.extractors.timm_backbone import TimmExtractor

    torch.manual_seed(5)
    ref = timm.create_model("test_resnet.r160_in1k", pretrained=False).eval()
    save_file(ref.state_dict(), str(tmp_path / "model.safetensors"))
    ext = TimmExtractor(model="test_resnet.r160_in1k", weights=str(tmp_path / "model.safetensors"), device="cpu")
    assert ext.weights_identity.startswith("timm:test_resnet.r160_in1k/file:model.safetensors#")
    crops = make_crops(["red", "cyan"])
    ref.reset_classifier(0)
    from timm.data import create_transform, resolve_data_config

    from objm_plugins.extractors._torch_base import crop_to_pil

    tf = create_transform(**resolve_data_config({}, model=ref), is_training=False)
    with torch.inference_mode():
        want = torch.nn.functional.normalize(ref(torch.stack([tf(crop_to_pil(c)) for c in crops])), dim=-1)
    np.testing.assert_allclose(ext.encode_images(crops), want.numpy(), atol=1e-5)


def test_torchvision_checkpoint_loads_strictly_and_safely(tmp_path):
    import torch

    from objm_plugins.extractors._torch_base import load_state_dict
    from objm_plugins.extractors.torchvision_backbones import AlexNetConv3Extractor

    class Small(AlexNetConv3Extractor):
        """The torchvision machinery on a 5 MB architecture (AlexNet's file is 233 MB)."""

        arch = "squeezenet1_0"

        def _cut(self, net):
            return net.features

    torch.manual_seed(3)
    from torchvision.models import squeezenet1_0

    net = squeezenet1_0(weights=None)
    torch.save(net.state_dict(), tmp_path / "sq.pth")
    ext = Small(weights=str(tmp_path / "sq.pth"), device="cpu")
    out = ext.encode_images(make_crops(["red"]))
    assert out.shape == (1, 512 * 13 * 13)
    broken = dict(net.state_dict())
    broken.pop("features.0.bias")
    torch.save(broken, tmp_path / "broken.pth")
    with pytest.raises(DataError, match="does not fit"):
        Small(weights=str(tmp_path / "broken.pth"), device="cpu").encode_images(make_crops(["red"]))

    class Evil:  # a pickle that would run code: weights_only refuses it
        def __reduce__(self):
            return (print, ("pwned",))

    torch.save({"w": Evil()}, tmp_path / "evil.pth")
    with pytest.raises(DataError, match="cannot load checkpoint .* safely"):
        load_state_dict(tmp_path / "evil.pth")


def test_background_mask_uses_only_the_object_pixels(tiny_clip):
    from objm_plugins.extractors.clip import ClipExtractor

    half = make_crop("red", "half", size=32, mask_fraction=0.5)
    full = make_crop("red", "half", size=32, mask_fraction=1.0)
    keep = ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, device="cpu")
    mask = ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, device="cpu",
                         background="mask")
    np.testing.assert_allclose(keep.encode_images([half]), keep.encode_images([full]), atol=1e-6)  # mask ignored
    assert not np.allclose(mask.encode_images([half]), mask.encode_images([full]), atol=1e-4)
    assert keep.signature != mask.signature


def test_worker_preprocessing_gives_the_same_embeddings(tiny_clip):
    from objm_plugins.extractors.clip import ClipExtractor

    crops = [make_crop("green", f"g/{i}", seed=i) for i in range(6)]
    inline = ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, device="cpu",
                           batch_size=2, num_workers=0)
    workers = ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, device="cpu",
                            batch_size=2, num_workers=1)
    assert workers._workers(len(crops)) == 1
    np.testing.assert_allclose(workers.encode_images(crops), inline.encode_images(crops), atol=1e-6)


def test_in_line_batches_are_full_and_reported_one_by_one(tiny_clip):
    import torch

    from objm_plugins.extractors._torch_base import _CropDataset
    from objm_plugins.extractors.clip import ClipExtractor

    crops = [make_crop("green", f"g/{i}", size=20 + 7 * i, seed=i) for i in range(7)]  # sizes 20..62 px
    ext = ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, device="cpu", batch_size=3)
    assert [b.shape[0] for b in ext.batches(crops)] == [3, 3, 1]  # full batches, the last one the rest
    data = _CropDataset(crops, ext._transform, "keep", ext._fill)
    assert torch.equal(data.batch(0, 7), torch.stack([data[i] for i in range(7)]))  # what workers would collate
    reported: list[int] = []
    ext.encode_images(crops, on_batch=reported.append)
    assert reported == [3, 3, 1]


def test_bad_options_are_config_errors(tiny_clip):
    from objm_plugins.extractors.clip import ClipExtractor
    from objm_plugins.extractors.timm_backbone import TimmExtractor
    from objm_plugins.extractors.torchvision_backbones import ResNet50GlobalExtractor

    with pytest.raises(ConfigError, match="open_clip has no model 'ViT-B-33'.*ViT-B-32"):
        ClipExtractor(model="ViT-B-33")
    with pytest.raises(ConfigError, match="no pretrained weights 'nope'"):
        ClipExtractor(pretrained="nope")
    with pytest.raises(ConfigError, match="torchvision has no weights 'V9'"):
        ResNet50GlobalExtractor(pretrained="V9")
    with pytest.raises(ConfigError, match="timm has no model"):
        TimmExtractor(model="vit_smol")
    for bad in ({"batch_size": 0}, {"background": "blur"}, {"precision": "fp8"}, {"device": "tpu"},
                {"device": "cuda:0"} if not _has_cuda() else {"batch_size": -1}):
        with pytest.raises(ConfigError):
            ClipExtractor(model=TINY_CLIP, pretrained=None, allow_random_weights=True, **bad)


def _has_cuda() -> bool:
    import torch

    return torch.cuda.is_available()


def test_devices_and_precision():
    import torch

    from objm.embedding.devices import resolve_device, resolve_dtype

    auto = resolve_device("auto")
    assert auto.type == ("cuda" if torch.cuda.is_available() else auto.type)
    cpu = resolve_device("cpu")
    assert resolve_dtype(cpu, "auto") == torch.float32 and resolve_dtype(cpu, "bf16") == torch.bfloat16
    with pytest.raises(ConfigError, match="fp16 is not supported on the CPU"):
        resolve_dtype(cpu, "fp16")
    if torch.cuda.is_available():
        assert resolve_dtype(resolve_device("cuda"), "auto") == torch.float16
    else:
        with pytest.raises(ConfigError, match="no CUDA GPU"):
            resolve_device("cuda")


@pytest.mark.slow
def test_the_clip_extractor_checks_a_shipped_name_without_importing_open_clip():
    import subprocess
    import sys

    code = ("import sys\n"
            "from objm_plugins.extractors.clip import ClipExtractor\n"
            "ClipExtractor(model='ViT-B-32', pretrained='openai', allow_random_weights=True, device='cpu')\n"
            "print('after a shipped name:', 'open_clip' in sys.modules)\n"
            "try:\n"
            "    ClipExtractor(model='ViT-B-33', pretrained=None, allow_random_weights=True, device='cpu')\n"
            "except Exception as exc:\n"
            "    print('unknown:', str(exc).splitlines()[0])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "after a shipped name: False"  # validated from open_clip's shipped model_configs
    assert lines[1].startswith("unknown:") and "ViT-B-32" in lines[1]  # an unknown one: asked of open_clip, with suggestions


def test_text_features_are_computed_up_to_the_last_end_of_text_token_with_the_same_values(tiny_clip):
    import open_clip
    import torch

    from objm_plugins.extractors.clip import encode_text_trimmed

    model = open_clip.create_model(TINY_CLIP, None).eval()
    tok = open_clip.get_tokenizer(TINY_CLIP)
    tokens = tok(["a mug", "A picture of a rubber duck, a yellow toy", "{}", ""])
    lengths: list[int] = []
    hook = model.transformer.register_forward_pre_hook(lambda _m, args, kwargs: lengths.append(args[0].shape[1]),
                                                       with_kwargs=True)
    with torch.inference_mode():
        full = model.encode_text(tokens)
        trimmed = encode_text_trimmed(model, tokens)
    hook.remove()
    last_eot = int(tokens.argmax(dim=-1).max()) + 1  # "A picture of a rubber duck, a yellow toy": 12 tokens
    assert lengths == [tokens.shape[1], last_eot] and last_eot < tokens.shape[1]
    torch.testing.assert_close(trimmed, full, rtol=0, atol=1e-6)
    model.text_pool_type = "last"  # a tower pooled elsewhere: open_clip's own path, every position computed
    lengths.clear()
    model.transformer.register_forward_pre_hook(lambda _m, args, kwargs: lengths.append(args[0].shape[1]),
                                                with_kwargs=True)
    with torch.inference_mode():
        torch.testing.assert_close(encode_text_trimmed(model, tokens), model.encode_text(tokens), rtol=0, atol=0)
    assert lengths == [tokens.shape[1]] * 2
