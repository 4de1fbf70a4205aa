"""``uois``: unseen-object instance segmentation with UOIS-Net-3D (Xie et al., T-RO 2021),
from the authors' checkpoints at a local path.

The weights are not shipped and cannot be fetched automatically (they are a Google
Drive archive): download the models from the UOIS repository (github.com/chrisdxie/uois,
"Models"), unzip them, and pass the folder as ``segmenter.checkpoint_dir=DIR`` (it holds
``DepthSeedingNetwork_3D_TOD_checkpoint.pth`` and ``RRN_OID_checkpoint.pth`` or
``RRN_TOD_checkpoint.pth``), or each file as ``segmenter.dsn_weights=…
segmenter.rrn_weights=…``.

The pipeline is the authors' UOIS-Net-3D, with their published settings as defaults:

1. The depth image becomes an organised point cloud in their camera frame (x right,
   y up, z forward), from the camera's intrinsics.
2. The Depth Seeding Network labels every pixel background/table/object and predicts
   the 3D offset to its object's centre (the image is padded to a multiple of 16 by
   repeating its edge, and the output cropped back).
3. Object pixels' votes (point + offset) are clustered by Gaussian mean shift
   (:mod:`~objm_plugins.segmenters.uois_cluster`); clusters under ``min_area`` pixels go.
4. Initial mask processing: each mask is opened and closed (elliptic kernel) and keeps
   its largest connected component.
5. The Region Refinement Network refines each mask from a 224×224 crop of the RGB image
   (ImageNet-standardised) and the mask, padded by ``rrn_padding`` of its box; the
   refined masks are painted back far-to-near (nearer objects win overlaps), closed again
   for an RRN trained on synthetic tabletop data (``final_close_morphology=auto``), and
   masks under ``min_area`` pixels are dropped.

One departure from the authors' code: masks are resized to and from the RRN's 224×224
with ``nearest-exact`` rather than PyTorch's legacy ``nearest``, whose round trip shifts
a mask by up to a pixel up and to the left (for the small objects of a 480×360 image
that alone cost a sixth of their IoU).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from objm.errors import ConfigError, DataError
from objm_plugins.segmenters._base import MaskSegmenter, centroid_order
from objm_plugins.segmenters.uois_cluster import GaussianMeanShift
from objm_plugins.segmenters.uois_networks import CheckpointsMissingError

__all__ = ["UOISSegmenter", "UOISResult", "camera_xyz", "DSN_FILE", "RRN_FILES"]

DSN_FILE = "DepthSeedingNetwork_3D_TOD_checkpoint.pth"
#: Looked for in ``checkpoint_dir`` in this order: the RRN trained on real images first.
RRN_FILES = ("RRN_OID_checkpoint.pth", "RRN_TOD_checkpoint.pth")
_HOW = ("download the models from the UOIS repository (github.com/chrisdxie/uois, 'Models'), unzip them and pass "
        "segmenter.checkpoint_dir=/path/to/checkpoints (or segmenter.dsn_weights=… segmenter.rrn_weights=…), "
        "or use segmenter=depth_tabletop")
_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
_STD = np.array([0.229, 0.224, 0.225], np.float32)
_CROP = 224
_OBJECT = 2  # the DSN's classes: background 0, table 1, object 2


@dataclass
class UOISResult:
    """Every stage's output on one image (H×W int label images, 0 = no object).

    Attributes:
        foreground: the DSN's class per pixel (0 background, 1 table, 2 object).
        initial: clustered and processed masks, labels 1..K.
        refined: the RRN's masks, labels 1..K' (what :meth:`UOISSegmenter.masks` returns).
    """

    foreground: np.ndarray
    initial: np.ndarray
    refined: np.ndarray


def camera_xyz(depth: np.ndarray, camera: Any) -> np.ndarray:
    """The organised point cloud UOIS reads: 3×H×W, camera frame x right, y up, z forward.

    Pixels without depth (not finite, ≤ 0, or at the camera's far plane) get (0, 0, 0),
    as a real sensor's holes do in the authors' data.

    Args:
        depth: H×W metric depth along the optical axis.
        camera: anything with a 3×3 intrinsics matrix ``K`` (and optionally ``far``).
    """
    k = np.asarray(getattr(camera, "K", None) if camera is not None else None, dtype=np.float64)
    if k.shape != (3, 3):
        raise DataError("segmenter uois needs the camera's intrinsics (an object with a 3×3 K); "
                        "call segment(rgb, depth, camera) with RGB-D data and its camera")
    z = np.asarray(depth, dtype=np.float64).copy()
    bad = ~np.isfinite(z) | (z <= 0)
    far = getattr(camera, "far", None)
    if far is not None:
        bad |= z >= 0.999 * float(far)
    z[bad] = 0.0
    v, u = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    x = (u - k[0, 2]) / k[0, 0] * z
    y = -(v - k[1, 2]) / k[1, 1] * z
    return np.stack([x, y, z]).astype(np.float32)


class UOISSegmenter(MaskSegmenter):
    """UOIS-Net-3D instance masks (see the module docstring).

    Args:
        checkpoint_dir: folder of the published checkpoints (found by their file names).
        dsn_weights: the Depth Seeding Network checkpoint (overrides ``checkpoint_dir``).
        rrn_weights: the Region Refinement Network checkpoint (overrides ``checkpoint_dir``).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``.
        precision: ``auto`` (fp16 on CUDA, fp32 elsewhere), ``fp32``, ``fp16`` or ``bf16``.
        min_area: clusters and final masks with fewer pixels are dropped. The authors used
            500 at 640×480 with the camera about a metre away; 250 keeps the smallest
            objects of the simulated table (about 450 pixels at 480×360).
        num_seeds, max_gms_iters, epsilon, sigma, subsample_factor: mean shift (metres).
        open_close_ksize: the elliptic kernel of the open/close morphology (pixels).
        open_close: open and close the initial masks.
        largest_component: keep each initial mask's largest connected component.
        rrn_padding: crop padding around a mask's box for the RRN, a fraction of its size.
        rrn_threshold: probability above which a refined pixel is the object's.
        rrn_batch: crops refined at once.
        final_close_morphology: open/close the refined masks; ``auto`` does so for an RRN
            trained on synthetic tabletop data (file name with ``TOD`` or ``TableTop``).
        seed: the mean-shift seed generator's seed (a segmentation is repeatable).
        padding, background: the crops' (see :class:`MaskSegmenter`).

    Raises:
        CheckpointsMissingError: no checkpoints given, or not where they were said to be
            (exit code 2).
        DataError: a file that is not a UOIS checkpoint.
        ConfigError: a bad option (exit code 2).
    """

    name = "uois"

    def __init__(self, checkpoint_dir: str | None = None, dsn_weights: str | None = None,
                 rrn_weights: str | None = None, device: str = "auto", precision: str = "auto",
                 min_area: int = 250, num_seeds: int = 200, max_gms_iters: int = 10, epsilon: float = 0.05,
                 sigma: float = 0.02, subsample_factor: int = 5, open_close_ksize: int = 9,
                 open_close: bool = True, largest_component: bool = True, rrn_padding: float = 0.25,
                 rrn_threshold: float = 0.5, rrn_batch: int = 20, final_close_morphology: Any = "auto",
                 seed: int = 0, padding: float = 0.1, background: Any = "keep") -> None:
        from objm_plugins.segmenters.uois_networks import load_uois_checkpoint

        dsn_path, rrn_path = _checkpoints(checkpoint_dir, dsn_weights, rrn_weights)
        if final_close_morphology == "auto":
            final_close_morphology = any(t in rrn_path.name for t in ("TOD", "TableTop"))
        self._configure(min_area=min_area, num_seeds=num_seeds, max_gms_iters=max_gms_iters, epsilon=epsilon,
                        sigma=sigma, subsample_factor=subsample_factor, open_close_ksize=open_close_ksize,
                        open_close=open_close, largest_component=largest_component, rrn_padding=rrn_padding,
                        rrn_threshold=rrn_threshold, rrn_batch=rrn_batch,
                        final_close_morphology=final_close_morphology, seed=seed, padding=padding,
                        background=background)
        dsn = load_uois_checkpoint("dsn", dsn_path, "segmenter.dsn_weights", _HOW)
        rrn = load_uois_checkpoint("rrn", rrn_path, "segmenter.rrn_weights", _HOW)
        self._place(dsn, rrn, device, precision)

    @classmethod
    def with_networks(cls, dsn: Any, rrn: Any, device: str = "cpu", precision: str = "fp32",
                      **options: Any) -> "UOISSegmenter":
        """A segmenter around given networks (any modules with the DSN's and RRN's calls):
        for checkpoints of one's own training, or for testing the pipeline around them."""
        self = cls.__new__(cls)
        options.setdefault("final_close_morphology", False)
        self._configure(**options)
        self._place(dsn, rrn, device, precision)
        return self

    def _configure(self, min_area: int = 250, num_seeds: int = 200, max_gms_iters: int = 10, epsilon: float = 0.05,
                   sigma: float = 0.02, subsample_factor: int = 5, open_close_ksize: int = 9,
                   open_close: bool = True, largest_component: bool = True, rrn_padding: float = 0.25,
                   rrn_threshold: float = 0.5, rrn_batch: int = 20, final_close_morphology: Any = False,
                   seed: int = 0, padding: float = 0.1, background: Any = "keep") -> None:
        super().__init__(min_area=min_area, padding=padding, background=background)
        for key, value in (("num_seeds", num_seeds), ("max_gms_iters", max_gms_iters),
                           ("subsample_factor", subsample_factor), ("open_close_ksize", open_close_ksize),
                           ("rrn_batch", rrn_batch)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"segmenter.{key}={value!r} must be an integer >= 1")
        for key, value in (("epsilon", epsilon), ("sigma", sigma)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise ConfigError(f"segmenter.{key}={value!r} must be a positive number (metres)")
        if isinstance(rrn_padding, bool) or not isinstance(rrn_padding, (int, float)) or rrn_padding < 0:
            raise ConfigError(f"segmenter.rrn_padding={rrn_padding!r} must be a number >= 0")
        if isinstance(rrn_threshold, bool) or not isinstance(rrn_threshold, (int, float)) or not 0 < rrn_threshold < 1:
            raise ConfigError(f"segmenter.rrn_threshold={rrn_threshold!r} must lie strictly between 0 and 1")
        if not isinstance(final_close_morphology, bool):
            raise ConfigError(f"segmenter.final_close_morphology={final_close_morphology!r} must be true, false "
                              "or auto")
        self.mean_shift = GaussianMeanShift(num_seeds=num_seeds, max_iters=max_gms_iters, epsilon=float(epsilon),
                                            sigma=float(sigma), subsample_factor=subsample_factor, seed=int(seed))
        self.open_close_ksize, self.open_close = int(open_close_ksize), bool(open_close)
        self.largest_component = bool(largest_component)
        self.rrn_padding, self.rrn_threshold, self.rrn_batch = float(rrn_padding), float(rrn_threshold), rrn_batch
        self.final_close_morphology = final_close_morphology

    def _place(self, dsn: Any, rrn: Any, device: str, precision: str) -> None:
        import torch

        from objm.embedding.devices import resolve_device, resolve_dtype

        self.device = resolve_device(device)
        self.dtype = resolve_dtype(self.device, precision)
        self.dsn = dsn.to(self.device, self.dtype).eval()
        self.rrn = rrn.to(self.device, self.dtype).eval()
        self._torch = torch

    # ---------------------------------------------------------------- the contract
    def masks(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None,
              **kwargs: Any) -> list[np.ndarray]:
        """UOIS-Net-3D's masks of the objects in an RGB-D image.

        Args:
            rgb: H×W×3 uint8 image.
            depth: H×W metric depth along the optical axis (required).
            camera: the camera (required: its intrinsics ``K``).

        Returns:
            H×W bool masks, ordered by their centroid (top to bottom, then left to right).

        Raises:
            DataError: without depth or camera, or when their shapes disagree.
        """
        refined = self.run(rgb, depth, camera).refined
        out = [refined == k for k in range(1, int(refined.max()) + 1)]
        return sorted((m for m in out if m.any()), key=centroid_order)

    def run(self, rgb: np.ndarray, depth: np.ndarray | None, camera: Any) -> UOISResult:
        """Every stage of the pipeline on one image (see :class:`UOISResult`)."""
        torch = self._torch
        if depth is None or camera is None:
            raise DataError("segmenter uois needs a depth image and its camera (segment(rgb, depth, camera)); "
                            "use it with RGB-D data")
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise DataError(f"segmenter uois: the image has shape {rgb.shape}, expected H×W×3")
        if np.shape(depth) != rgb.shape[:2]:
            raise DataError(f"segmenter uois: depth has shape {np.shape(depth)}, the image {rgb.shape[:2]}")
        xyz_np = camera_xyz(depth, camera)
        with torch.no_grad():
            xyz = torch.from_numpy(xyz_np).to(self.device)
            image = torch.from_numpy(((rgb.astype(np.float32) / 255.0 - _MEAN) / _STD).transpose(2, 0, 1).copy())
            image = image.to(self.device)
            logits, offsets = self._dsn(xyz)
            foreground = logits.argmax(dim=0)
            initial = self._cluster(xyz, offsets, foreground == _OBJECT)
        initial = self._process_initial(initial.cpu().numpy())
        with torch.no_grad():
            refined = self._refine(image, initial, xyz_np[2])
        if self.final_close_morphology:
            refined = _open_close(refined, self.open_close_ksize)
        refined = _drop_small(refined, self.min_area)
        return UOISResult(foreground=foreground.cpu().numpy().astype(np.int64), initial=initial, refined=refined)

    # ---------------------------------------------------------------- stages
    def _dsn(self, xyz: Any) -> tuple[Any, Any]:
        """The DSN on an image padded to a multiple of 16 (edge pixels repeated), cropped back."""
        torch = self._torch
        _, h, w = xyz.shape
        ph, pw = (-h) % 16, (-w) % 16
        x = xyz[None]
        if ph or pw:
            x = torch.nn.functional.pad(x, (0, pw, 0, ph), mode="replicate")
        logits, offsets = self.dsn(x.to(self.dtype))
        return logits[0, :, :h, :w].float(), offsets[0, :, :h, :w].float()

    def _cluster(self, xyz: Any, offsets: Any, fg: Any) -> Any:
        """Mean shift of the object pixels' centre votes: labels 1..K (0 = not an object)."""
        torch = self._torch
        out = torch.zeros(fg.shape, dtype=torch.long, device=fg.device)
        if not bool(fg.any()):
            return out
        votes = (xyz + offsets).permute(1, 2, 0)[fg]
        labels, _ = self.mean_shift.fit(votes)
        out[fg] = labels + 1
        counts = torch.bincount(out.flatten(), minlength=int(out.max()) + 1)
        keep = torch.nonzero(counts[1:] >= self.min_area).flatten() + 1
        remap = torch.zeros_like(counts)
        remap[keep] = torch.arange(1, len(keep) + 1, device=remap.device)
        return remap[out]

    def _process_initial(self, labels: np.ndarray) -> np.ndarray:
        """Open/close each mask, then keep its largest 4-connected component."""
        if self.open_close:
            labels = _open_close(labels, self.open_close_ksize)
        if self.largest_component:
            for k in np.unique(labels[labels > 0]):
                mask = labels == k
                n, comp, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4)
                if n > 2:
                    labels[mask & (comp != 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])))] = 0
        return labels

    def _refine(self, image: Any, initial: np.ndarray, z: np.ndarray) -> np.ndarray:
        """RRN on every mask's padded crop; refined masks painted back far to near."""
        torch = self._torch
        f = torch.nn.functional
        h, w = initial.shape
        ids = [int(k) for k in np.unique(initial[initial > 0])]
        boxes, rgbs, masks = [], [], []
        for k in ids:
            v, u = np.nonzero(initial == k)
            x0, x1, y0, y1 = int(u.min()), int(u.max()), int(v.min()), int(v.max())
            px, py = int(np.round((x1 - x0) * self.rrn_padding)), int(np.round((y1 - y0) * self.rrn_padding))
            x0, x1, y0, y1 = max(x0 - px, 0), min(x1 + px, w - 1), max(y0 - py, 0), min(y1 + py, h - 1)
            boxes.append((x0, y0, x1, y1))
            crop = image[:, y0:y1 + 1, x0:x1 + 1][None]
            rgbs.append(f.interpolate(crop, size=(_CROP, _CROP), mode="bilinear", align_corners=True)[0])
            m = torch.from_numpy((initial[y0:y1 + 1, x0:x1 + 1] == k).astype(np.float32)).to(image.device)
            masks.append(f.interpolate(m[None, None], size=(_CROP, _CROP), mode="nearest-exact")[0, 0])
        refined_crops = []
        for b in range(0, len(ids), self.rrn_batch):
            logits = self.rrn(torch.stack(rgbs[b:b + self.rrn_batch]).to(self.dtype),
                              torch.stack(masks[b:b + self.rrn_batch]).to(self.dtype))
            refined_crops.extend(torch.sigmoid(logits.float()) > self.rrn_threshold)
        placed = []
        for k, (x0, y0, x1, y1), crop in zip(ids, boxes, refined_crops):
            full = f.interpolate(crop[None, None].float(), size=(y1 - y0 + 1, x1 - x0 + 1), mode="nearest-exact")[0, 0]
            full = full.cpu().numpy() > 0.5
            if full.any():
                placed.append((float(z[y0:y1 + 1, x0:x1 + 1][full].mean()), k, (x0, y0), full))
        out = np.zeros((h, w), np.int64)
        for _, k, (x0, y0), full in sorted(placed, key=lambda t: -t[0]):  # far first: the nearer wins
            out[y0:y0 + full.shape[0], x0:x0 + full.shape[1]][full] = k
        return out


def _checkpoints(checkpoint_dir: Any, dsn: Any, rrn: Any) -> tuple[Path, Path]:
    if checkpoint_dir is None and (dsn is None or rrn is None):
        missing = " and ".join(k for k, v in (("segmenter.dsn_weights", dsn), ("segmenter.rrn_weights", rrn))
                               if v is None)
        raise CheckpointsMissingError(f"segmenter uois needs the UOIS-Net-3D checkpoints: give segmenter.checkpoint_dir or "
                          f"{missing}", hint=_HOW)
    folder = Path(str(checkpoint_dir)).expanduser() if checkpoint_dir is not None else None
    if folder is not None and not folder.is_dir():
        raise CheckpointsMissingError(f"segmenter.checkpoint_dir: no folder at {folder}", hint=_HOW)
    dsn_path = Path(str(dsn)).expanduser() if dsn is not None else folder / DSN_FILE
    if rrn is not None:
        rrn_path = Path(str(rrn)).expanduser()
    else:
        found = [folder / name for name in RRN_FILES if (folder / name).is_file()]
        rrn_path = found[0] if found else folder / RRN_FILES[0]
    return dsn_path, rrn_path


def _open_close(labels: np.ndarray, ksize: int) -> np.ndarray:
    """Open then close each labelled mask with an elliptic kernel (later labels overwrite)."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ksize, ksize))
    labels = labels.copy()
    for k in np.unique(labels[labels > 0]):
        mask = (labels == k).astype(np.uint8)
        smooth = cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel), cv2.MORPH_CLOSE, kernel)
        labels[mask.astype(bool)] = 0
        labels[smooth.astype(bool)] = k
    return labels


def _drop_small(labels: np.ndarray, min_area: int) -> np.ndarray:
    """Masks under ``min_area`` pixels become background; the rest are relabelled 1..K."""
    out = np.zeros_like(labels)
    k = 0
    for label in np.unique(labels[labels > 0]):
        mask = labels == label
        if mask.sum() >= min_area:
            k += 1
            out[mask] = k
    return out
