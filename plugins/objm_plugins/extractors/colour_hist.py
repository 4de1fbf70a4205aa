"""ColourHist features: concatenated hue and saturation histograms of a crop's pixels.

The paper's ColourHist baseline compares objects by colour alone, with histograms
computed over "all pixels in an image": the crop, background included, as its CNN and
CLIP baselines see it (``pixels="crop"``, the default). ``pixels="mask"`` (objm's variant
before issue 12) takes only the mask's pixels, so the background inside the box (table,
neighbouring objects) does not enter.

Bin counts are not stated in the paper; objm's choice, 30 hue bins and 32 saturation
bins, is explained in :class:`ColourHistExtractor`.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from objm.errors import ConfigError, DataError
from objm.types import Crop

__all__ = ["ColourHistExtractor", "HUE_LEVELS", "SATURATION_LEVELS", "PIXELS"]

#: Accepted values of ``pixels``: the whole ``crop`` (the paper's) or the ``mask``'s pixels only.
PIXELS = ("crop", "mask")

#: OpenCV's uint8 RGB→HSV gives H in [0, 180) (degrees / 2) and S in [0, 256).
HUE_LEVELS = 180
SATURATION_LEVELS = 256


def _check_bins(value: int, name: str, levels: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= levels:
        raise ConfigError(
            f"{name} must be an integer in 1..{levels} (the number of distinct {name.split('_')[0]} values), "
            f"got {value!r}"
        )
    return int(value)


class ColourHistExtractor:
    """Hue and saturation histograms over a crop's pixels (all of them, or the mask's).

    Each crop's image is converted with OpenCV's ``COLOR_RGB2HSV`` (uint8: H in
    [0, 180), S in [0, 256)). The hue and saturation values of the counted pixels
    (every pixel of the crop with ``pixels="crop"``; those where ``crop.mask`` is True
    with ``pixels="mask"``) are binned into equal-width bins (bin ``value * bins //
    levels``), each histogram is divided by the number of counted pixels (so it sums to 1
    and a large and a small crop compare alike), and the two are concatenated, hue first.

    Value (brightness) is left out, as in the paper: it depends mostly on
    lighting, not on the object.

    Args:
        hue_bins: number of hue bins over [0, 180). The default 30 makes bins of 6
            OpenCV units (12° of hue): red, orange, yellow, green, ... fall in
            different bins, while the small hue shifts of shading and white balance
            mostly stay within one. Hue is circular: pure red (H=0) and deep
            magenta-red (H≈178) sit at opposite ends of the histogram.
        saturation_bins: number of saturation bins over [0, 256). The default 32
            (8 units per bin) separates grey/white objects (low saturation, whose
            hue is unreliable) from vivid ones, with finer steps than hue because
            saturation varies smoothly over an object.

        pixels: ``crop`` (default: every pixel of the crop, the paper's "all pixels in an
            image") or ``mask`` (only the object's pixels).

    Raises:
        ConfigError: if a bin count is not an integer within the channel's range, or
            ``pixels`` is unknown.
    """

    def __init__(self, hue_bins: int = 30, saturation_bins: int = 32, pixels: str = "crop") -> None:
        self.hue_bins = _check_bins(hue_bins, "hue_bins", HUE_LEVELS)
        self.saturation_bins = _check_bins(saturation_bins, "saturation_bins", SATURATION_LEVELS)
        if pixels not in PIXELS:
            raise ConfigError(f"pixels must be 'crop' (every pixel of the crop, the paper's) or 'mask' (the object's "
                              f"pixels only), got {pixels!r}", hint="e.g. matcher.pixels=mask")
        self.pixels = pixels

    @property
    def dim(self) -> int:
        """Feature dimension: ``hue_bins + saturation_bins``."""
        return self.hue_bins + self.saturation_bins

    def encode_images(self, crops: Sequence[Crop]) -> np.ndarray:
        """Histogram features of crops.

        Args:
            crops: the crops to encode.

        Returns:
            ``(len(crops), hue_bins + saturation_bins)`` float32; each half sums to 1.

        Raises:
            DataError: with ``pixels="mask"``, if a crop's mask is empty (the crop's key is named).
        """
        out = np.zeros((len(crops), self.dim), dtype=np.float32)
        for i, crop in enumerate(crops):
            out[i] = self._encode_one(crop)
        return out

    def _encode_one(self, crop: Crop) -> np.ndarray:
        mask = np.asarray(crop.mask, dtype=bool)
        if self.pixels == "crop":
            mask = np.ones(mask.shape, dtype=bool)
        n = int(mask.sum())
        if n == 0 and self.pixels == "crop":
            raise DataError(f"crop {crop.key!r}: empty image (0 pixels), no colour histogram to build")
        if n == 0:
            raise DataError(
                f"crop {crop.key!r}: empty mask, no object pixels to build a colour histogram from "
                "(drop the crop or fix its segmentation)"
            )
        hsv = cv2.cvtColor(np.ascontiguousarray(crop.image, dtype=np.uint8), cv2.COLOR_RGB2HSV)
        pixels = hsv[mask].astype(np.int64)  # (n, 3): with pixels="mask", background pixels never enter
        # Integer binning (value * bins // levels) gives exact, equal-width bins with
        # no floating-point edge cases at bin boundaries (cv2.calcHist's float edges
        # can move a boundary pixel between bins).
        hue = np.bincount(pixels[:, 0] * self.hue_bins // HUE_LEVELS, minlength=self.hue_bins)
        sat = np.bincount(pixels[:, 1] * self.saturation_bins // SATURATION_LEVELS, minlength=self.saturation_bins)
        return np.concatenate([hue, sat]).astype(np.float64) / n
