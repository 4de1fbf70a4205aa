"""The two networks of UOIS-Net-3D (Xie, Xiang, Mousavian, Fox, T-RO 2021), laid out so the
authors' released checkpoints load into them unchanged.

- The **Depth Seeding Network** (DSN) reads an organised point cloud (3×H×W, camera frame)
  with a U-Net whose deeper stages are ESP modules (ESPNetv2's dilated pyramids, with
  GroupNorm and ReLU), and predicts per pixel background/table/object logits (3) and a 3D
  offset from the pixel's point to its object's centre (3).
- The **Region Refinement Network** (RRN) reads a 224×224 RGB crop plus the initial mask
  of one object (4 channels) with a plain U-Net and predicts that object's refined mask
  (one logit per pixel).

Every convolution block is conv (no bias) → GroupNorm → ReLU; decoders upsample ×2
bilinearly after halving the channels, concatenate the encoder's skip and convolve. The
module and parameter names (``encoder.layer3b.dilated4.weight``, ``decoder.fuse_layer…``,
``fg_module``, ``cd_module``) are the checkpoint's, which is what lets
:func:`load_uois_checkpoint` read ``DepthSeedingNetwork_3D_TOD_checkpoint.pth`` and
``RRN_OID_checkpoint.pth`` / ``RRN_TOD_checkpoint.pth`` as published (a dict
``{"model": state_dict}`` saved from ``nn.DataParallel``, so every key starts ``module.``).

torch is imported inside the builders: importing this module costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from objm.errors import DataError, ObjmError

__all__ = ["build_dsn", "build_rrn", "load_uois_checkpoint", "CheckpointsMissingError", "FEATURE_DIM"]

#: The released models' feature width (the authors' notebook: ``feature_dim = 64``).
FEATURE_DIM = 64


class CheckpointsMissingError(ObjmError):
    """UOIS checkpoints are not given or not where they were said to be (the user downloads
    them: objm cannot, they are a Google Drive archive)."""

    exit_code = 2


def _modules() -> dict[str, Any]:
    """The building blocks, defined on first use (so torch is imported only then)."""
    import torch
    import torch.nn as nn

    class ConvGNReLU(nn.Module):
        """conv (odd kernel, 'same' padding, no bias) → GroupNorm → ReLU."""

        def __init__(self, cin: int, cout: int, groups: int, ksize: int = 3) -> None:
            super().__init__()
            self.conv1 = nn.Conv2d(cin, cout, ksize, stride=1, padding=ksize // 2, bias=False)
            self.gn1 = nn.GroupNorm(groups, cout)

        def forward(self, x: Any) -> Any:
            return torch.relu(self.gn1(self.conv1(x)))

    class ConvGNReLUx2(nn.Module):
        """Two :class:`ConvGNReLU` in a row."""

        def __init__(self, cin: int, cout: int, groups: int) -> None:
            super().__init__()
            self.layer1 = ConvGNReLU(cin, cout, groups)
            self.layer2 = ConvGNReLU(cout, cout, groups)

        def forward(self, x: Any) -> Any:
            return self.layer2(self.layer1(x))

    class ESP(nn.Module):
        """ESP module: reduce to n channels, five parallel dilated 3×3 convolutions (rates
        1, 2, 4, 8, 16), hierarchical sums of the dilated branches (de-gridding), concat,
        an identity residual, GroupNorm, ReLU."""

        def __init__(self, cin: int, cout: int, groups: int, ksize: int = 1) -> None:
            super().__init__()
            n = cout // 5
            n1 = cout - 4 * n
            self.conv1 = nn.Conv2d(cin, n, ksize, stride=1, padding=ksize // 2, bias=False)
            self.dilated1 = nn.Conv2d(n, n1, 3, padding=1, dilation=1, bias=False)
            for rate in (2, 4, 8, 16):
                setattr(self, f"dilated{rate}", nn.Conv2d(n, n, 3, padding=rate, dilation=rate, bias=False))
            self.gn = nn.GroupNorm(groups, cout)

        def forward(self, x: Any) -> Any:
            r = self.conv1(x)
            acc = self.dilated2(r)
            parts = [self.dilated1(r), acc]
            for rate in (4, 8, 16):
                acc = acc + getattr(self, f"dilated{rate}")(r)
                parts.append(acc)
            return torch.relu(self.gn(x + torch.cat(parts, 1)))

    class Up(nn.Module):
        """Halve the channels, upsample ×2 (bilinear), concat the skip(s), convolve."""

        def __init__(self, cin: int, cout: int, groups: int, encoders: int = 1) -> None:
            super().__init__()
            self.channel_reduction_layer = ConvGNReLU(cin, cin // 2, groups)
            self.upsample = nn.Upsample(scale_factor=2, mode="bilinear")
            self.conv_gn_relu = ConvGNReLU(cin // 2 * (encoders + 1), cout, groups)

        def forward(self, x: Any, skips: list[Any]) -> Any:
            x = self.upsample(self.channel_reduction_layer(x))
            return self.conv_gn_relu(torch.cat([x, *skips], 1))

    pool = nn.functional.max_pool2d

    class Encoder(nn.Module):
        """U-Net encoder (``esp=True``: stages 3 and 4 end in an ESP module, as in the DSN)."""

        def __init__(self, cin: int, fd: int, esp: bool) -> None:
            super().__init__()
            self.esp = esp
            self.layer1 = ConvGNReLUx2(cin, fd, fd)
            self.layer2 = ConvGNReLUx2(fd, fd * 2, fd)
            if esp:
                self.layer3a, self.layer3b = ConvGNReLU(fd * 2, fd * 4, fd), ESP(fd * 4, fd * 4, fd, ksize=3)
                self.layer4a, self.layer4b = ConvGNReLU(fd * 4, fd * 8, fd), ESP(fd * 8, fd * 8, fd, ksize=3)
            else:
                self.layer3 = ConvGNReLUx2(fd * 2, fd * 4, fd)
                self.layer4 = ConvGNReLUx2(fd * 4, fd * 8, fd)
            self.last_layer = ConvGNReLU(fd * 8, fd * 16, fd)

        def forward(self, x: Any) -> tuple[Any, list[Any]]:
            x1 = self.layer1(x)
            x2 = self.layer2(pool(x1, 2, 2))
            if self.esp:
                x3 = self.layer3b(self.layer3a(pool(x2, 2, 2)))
                x4 = self.layer4b(self.layer4a(pool(x3, 2, 2)))
            else:
                x3 = self.layer3(pool(x2, 2, 2))
                x4 = self.layer4(pool(x3, 2, 2))
            return self.last_layer(pool(x4, 2, 2)), [x1, x2, x3, x4]

    class Decoder(nn.Module):
        """U-Net decoder: a fusion layer (ESP for the DSN, a 1×1 block for the RRN), four
        upsampling stages, a 3×3 block and a final 3×3 convolution with bias."""

        def __init__(self, fd: int, esp: bool) -> None:
            super().__init__()
            self.fuse_layer = ESP(fd * 16, fd * 16, fd, ksize=1) if esp else ConvGNReLU(fd * 16, fd * 16, fd, ksize=1)
            self.layer1 = Up(fd * 16, fd * 8, fd)
            self.layer2 = Up(fd * 8, fd * 4, fd)
            self.layer3 = Up(fd * 4, fd * 2, fd)
            self.layer4 = Up(fd * 2, fd, fd)
            self.layer5 = ConvGNReLU(fd, fd, fd)
            self.last_conv = nn.Conv2d(fd, fd, 3, stride=1, padding=1, bias=True)

        def forward(self, encoded: tuple[Any, list[Any]]) -> Any:
            x, skips = encoded
            x = self.fuse_layer(x)
            for layer, skip in zip((self.layer1, self.layer2, self.layer3, self.layer4), reversed(skips)):
                x = layer(x, [skip])
            return self.last_conv(self.layer5(x))

    class DepthSeedingNetwork(nn.Module):
        """xyz (N×3×H×W) → (fg logits N×3×H×W: background, table, object; centre offsets N×3×H×W)."""

        def __init__(self, fd: int) -> None:
            super().__init__()
            self.encoder, self.decoder = Encoder(3, fd, esp=True), Decoder(fd, esp=True)
            self.fg_module = nn.Conv2d(fd, 3, 1, bias=False)
            self.cd_module = nn.Conv2d(fd, 3, 1, bias=False)

        def forward(self, xyz: Any) -> tuple[Any, Any]:
            features = self.decoder(self.encoder(xyz))
            return self.fg_module(features), self.cd_module(features)

    class RegionRefinementNetwork(nn.Module):
        """(standardised RGB N×3×224×224, initial masks N×224×224) → mask logits N×224×224."""

        def __init__(self, fd: int) -> None:
            super().__init__()
            self.encoder, self.decoder = Encoder(4, fd, esp=False), Decoder(fd, esp=False)
            self.fg_module = nn.Conv2d(fd, 1, 1, bias=False)

        def forward(self, rgb: Any, masks: Any) -> Any:
            x = torch.cat([rgb, masks.unsqueeze(1)], 1)
            return self.fg_module(self.decoder(self.encoder(x)))[:, 0]

    return {"dsn": DepthSeedingNetwork, "rrn": RegionRefinementNetwork}


def build_dsn(feature_dim: int = FEATURE_DIM) -> Any:
    """An untrained Depth Seeding Network (``torch.nn.Module``) with the checkpoint's layout."""
    return _modules()["dsn"](int(feature_dim))


def build_rrn(feature_dim: int = FEATURE_DIM) -> Any:
    """An untrained Region Refinement Network (``torch.nn.Module``) with the checkpoint's layout."""
    return _modules()["rrn"](int(feature_dim))


def load_uois_checkpoint(kind: str, path: str | Path, key: str, how: str) -> Any:
    """Build the network a UOIS checkpoint holds and load it, refusing anything but tensors.

    Accepts the authors' format (``{"model": state_dict}`` with ``module.`` prefixes from
    ``nn.DataParallel``), a bare state dict with or without the prefixes, and
    ``.safetensors``. The feature width is read from the checkpoint (the released models
    use 64; a model of one's own training may use another).

    Args:
        kind: ``dsn`` or ``rrn``.
        path: the checkpoint file.
        key: the config key it came from (named in errors, e.g. ``segmenter.dsn_weights``).
        how: the hint telling the user where the published checkpoints are.

    Returns:
        The network (``torch.nn.Module``) with the weights loaded, in eval mode.

    Raises:
        CheckpointsMissingError: there is no file at ``path`` (exit code 2).
        DataError: the file is unreadable, or not a checkpoint of this network.
    """
    from objm.weights.checkpoints import UnreadableCheckpointError, load_into, load_state_dict

    p = Path(path).expanduser()
    if not p.is_file():
        raise CheckpointsMissingError(f"{key}: no file at {p}", hint=how)
    try:
        state = load_state_dict(p)  # unwraps {"model": …} and DataParallel's "module." prefixes
    except UnreadableCheckpointError as exc:  # truncated downloads, pickled whole models, HTML error pages
        raise DataError(f"{key}: {p} is not a readable checkpoint ({exc.reason})", hint=how) from None
    first = state.get("encoder.layer1.layer1.conv1.weight")
    channels = {"dsn": 3, "rrn": 4}[kind]
    what = {"dsn": "Depth Seeding Network", "rrn": "Region Refinement Network"}[kind]
    if first is None or getattr(first, "ndim", 0) != 4 or first.shape[1] != channels:
        raise DataError(f"{key}: {p} is not a UOIS {what} checkpoint (its first layer "
                        f"{'is missing' if first is None else 'takes ' + str(first.shape[1]) + ' channels'}, "
                        f"the {kind.upper()}'s takes {channels})", hint=how)
    net = (build_dsn if kind == "dsn" else build_rrn)(int(first.shape[0]))
    # Names and shapes checked before loading: a wrong tensor is named with both shapes.
    return load_into(net, state, context=f"{key}: {p} is not a UOIS {what} checkpoint", hint=how).eval()
