"""GG-CNN grasps (Morrison, Corke, Leitner, RSS 2018) from user-supplied weights.

The network is the GG-CNN of the authors' PyTorch port (github.com/dougsm/ggcnn,
``models/ggcnn.py``): three strided convolutions and three transposed ones over a
300×300 depth crop, then four 2×2 heads giving, at every pixel, a grasp quality, the
cosine and sine of twice the grasp angle, and the grasp width (in units of 150 pixels).
Its weights are not shipped: pass the state dict the authors released
(``ggcnn_epoch_23_cornell_statedict.pt`` in their ``ggcnn_weights_cornell.zip``), or one
of your own, as ``robot.ggcnn_weights=PATH`` (``.pt``/``.pth`` through
``torch.load(weights_only=True)``, or ``.safetensors``).

:class:`GGCNNGrasper` keeps the object's mask from the segmenter: the best-quality pixel
*on the object* becomes the grasp centre, and the height comes from depth as for the
antipodal grasp (GG-CNN predicts none). Only pixels where all four maps are finite
are candidates: a network that outputs NaN or infinity (a damaged checkpoint) gives no
grasp, which the episode records as a failed grasp, never a non-finite arm target.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from objm.weights.checkpoints import CheckpointMismatchError, UnreadableCheckpointError, load_into
from objm.weights.checkpoints import load_state_dict as read_state_dict
from objm.errors import ConfigError
from objm_robots.grasping.base import FINGER_TIP_BELOW, Grasp, mask_points, principal_axes

__all__ = ["GGCNNGrasper", "build_ggcnn", "load_state_dict"]

CROP = 300  # the network's input size (pixels), as it was trained
_HOW = ("download ggcnn_weights_cornell.zip from the GG-CNN repository (github.com/dougsm/ggcnn) and pass "
        "robot.ggcnn_weights=/path/to/ggcnn_epoch_23_cornell_statedict.pt, or use robot.grasp=antipodal")


def build_ggcnn() -> Any:
    """An untrained GG-CNN (``torch.nn.Module``) with the authors' layer names and shapes."""
    import torch.nn as nn
    import torch.nn.functional as F

    filters, kernels, strides = (32, 16, 8, 8, 16, 32), (9, 5, 3, 3, 5, 9), (3, 2, 2, 2, 2, 3)

    class GGCNN(nn.Module):
        """GG-CNN: depth (1×300×300) → quality, cos 2θ, sin 2θ, width maps (each 1×300×300)."""

        def __init__(self) -> None:
            super().__init__()
            self.conv1 = nn.Conv2d(1, filters[0], kernels[0], stride=strides[0], padding=3)
            self.conv2 = nn.Conv2d(filters[0], filters[1], kernels[1], stride=strides[1], padding=2)
            self.conv3 = nn.Conv2d(filters[1], filters[2], kernels[2], stride=strides[2], padding=1)
            self.convt1 = nn.ConvTranspose2d(filters[2], filters[3], kernels[3], stride=strides[3], padding=1,
                                             output_padding=1)
            self.convt2 = nn.ConvTranspose2d(filters[3], filters[4], kernels[4], stride=strides[4], padding=2,
                                             output_padding=1)
            self.convt3 = nn.ConvTranspose2d(filters[4], filters[5], kernels[5], stride=strides[5], padding=3,
                                             output_padding=1)
            self.pos_output = nn.Conv2d(filters[5], 1, kernel_size=2)
            self.cos_output = nn.Conv2d(filters[5], 1, kernel_size=2)
            self.sin_output = nn.Conv2d(filters[5], 1, kernel_size=2)
            self.width_output = nn.Conv2d(filters[5], 1, kernel_size=2)

        def forward(self, x: Any) -> tuple[Any, Any, Any, Any]:
            for layer in (self.conv1, self.conv2, self.conv3, self.convt1, self.convt2, self.convt3):
                x = F.relu(layer(x))
            return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)

    return GGCNN()


def load_state_dict(path: str | Path) -> dict[str, Any]:
    """Read GG-CNN weights from a local file, refusing anything but tensors.

    Raises:
        ConfigError: the file is missing, not a state dict, or unreadable (exit code 2).
    """
    p = Path(path).expanduser()
    if not p.is_file():
        raise ConfigError(f"robot.ggcnn_weights: no file at {p}", hint=_HOW)
    try:
        return read_state_dict(p)
    except UnreadableCheckpointError as exc:  # pickled whole models and corrupt files end up here
        raise ConfigError(f"robot.ggcnn_weights: {p} is not a readable state dict ({exc.reason})",
                          hint="pass the *_statedict.pt file, not the pickled model") from None


class GGCNNGrasper:
    """Grasps from GG-CNN's per-pixel predictions, restricted to the object's mask.

    Args:
        weights: path of the state dict.
        max_width: the gripper's widest opening (metres; the backend's, e.g. the Panda's
            :data:`~objm_robots.panda.gripper.MAX_WIDTH`): no grasp opens wider.
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        margin: opening beyond the predicted width on each side (metres).
        pad_depth: how far below the object's top the pads' centre may go (metres).
        clearance: least gap between the finger tips and the table (metres).

    Attributes:
        failure: why the last call gave no grasp (None after one that gave a grasp).

    Raises:
        ConfigError: the weights are missing or do not fit the network (exit code 2; a
            tensor of another shape is named with both shapes).
    """

    def __init__(self, weights: str | Path, device: str = "cpu", margin: float = 0.01, pad_depth: float = 0.035,
                 clearance: float = 0.004, *, max_width: float) -> None:
        import torch

        from objm.embedding.devices import resolve_device

        state = load_state_dict(weights)
        try:
            net = load_into(build_ggcnn(), state, context=f"robot.ggcnn_weights: {Path(weights).expanduser()} "
                                                          "is not a GG-CNN state dict")
        except CheckpointMismatchError as exc:
            raise ConfigError(exc.message, hint=_HOW) from None
        self.failure: str | None = None
        self.device = resolve_device(device)
        self.net = net.to(self.device).eval()
        self.margin, self.pad_depth, self.clearance = float(margin), float(pad_depth), float(clearance)
        self.max_width = float(max_width)
        self._torch = torch

    def predict(self, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Quality, angle (radians, image frame) and width (pixels) maps of a CROP×CROP depth crop."""
        from scipy.ndimage import gaussian_filter

        x = np.clip(depth - depth.mean(), -1.0, 1.0).astype(np.float32)  # the network's normalisation
        with self._torch.no_grad():
            t = self._torch.from_numpy(x)[None, None].to(self.device)
            q, cos, sin, width = (o.squeeze().float().cpu().numpy() for o in self.net(t))
        angle = np.arctan2(sin, cos) / 2.0
        # The authors' post-processing: Gaussian smoothing of each map.
        return gaussian_filter(q, 2.0), gaussian_filter(angle, 2.0), gaussian_filter(width * 150.0, 1.0)

    def __call__(self, depth: np.ndarray, mask: np.ndarray, camera: Any, table_z: float) -> Grasp | None:
        """The grasp on the object under ``mask`` (called as :func:`~objm_robots.grasping.antipodal_grasp`).

        Returns:
            The :class:`~objm_robots.grasping.Grasp`, or ``None`` (with :attr:`failure` set)
            when the mask is too small or no pixel on it has finite predictions.
        """
        self.failure = None
        v, u = np.nonzero(mask)
        if len(u) < 5:
            self.failure = "the object's mask holds too few pixels for GG-CNN"
            return None
        cu, cv = int(round(u.mean())), int(round(v.mean()))
        h, w = depth.shape
        top_left = (cu - CROP // 2, cv - CROP // 2)
        crop = np.full((CROP, CROP), float(np.median(depth[~mask])) if (~mask).any() else float(depth.max()))
        m_crop = np.zeros((CROP, CROP), bool)
        ys, xs = slice(max(0, top_left[1]), min(h, top_left[1] + CROP)), slice(max(0, top_left[0]),
                                                                               min(w, top_left[0] + CROP))
        dy, dx = ys.start - top_left[1], xs.start - top_left[0]
        crop[dy:dy + ys.stop - ys.start, dx:dx + xs.stop - xs.start] = depth[ys, xs]
        m_crop[dy:dy + ys.stop - ys.start, dx:dx + xs.stop - xs.start] = mask[ys, xs]
        q, angle, width_px = self.predict(crop)
        usable = m_crop & np.isfinite(q) & np.isfinite(angle) & np.isfinite(width_px)
        if not usable.any():
            self.failure = "GG-CNN's output is not finite on the object (NaN or infinite quality, angle or width)"
            return None
        q = np.where(usable, q, -np.inf)
        bv, bu = np.unravel_index(int(np.argmax(q)), q.shape)
        pu, pv = bu + top_left[0], bv + top_left[1]
        d = float(depth[pv, pu])
        a = float(angle[bv, bu])
        # The angle is counter-clockwise in the image with its y axis up; map the closing
        # direction's two ends into the world through the camera (any camera pose works).
        half = max(float(width_px[bv, bu]) / 2.0, 1.0)
        ends = [(pu + s * half * math.cos(a), pv - s * half * math.sin(a)) for s in (-1.0, 1.0)]
        (x0, y0, _), (x1, y1, _) = (camera.pixel_to_world(eu, ev, d) for eu, ev in ends)
        width = float(math.hypot(x1 - x0, y1 - y0))
        centre = camera.pixel_to_world(pu, pv, d)
        pts = mask_points(depth, mask, camera)
        if len(pts) < 5:
            self.failure = "the object's mask holds too few valid depth pixels for GG-CNN"
            return None
        top = float(np.percentile(pts[:, 2], 95))
        height = top - table_z
        z = max(top - min(max(0.5 * height, 0.01), self.pad_depth), table_z + FINGER_TIP_BELOW + self.clearance)
        major, elongation = principal_axes(pts[:, :2])
        grasp = Grasp(position=(float(centre[0]), float(centre[1]), float(z)),
                      yaw=math.atan2(y1 - y0, x1 - x0), opening=min(self.max_width, width + 2 * self.margin),
                      width=width, height=height, elongation=elongation, axis_yaw=major)
        if not grasp.finite():
            self.failure = "GG-CNN's grasp is not finite (the depth under it is invalid)"
            return None
        return grasp
