"""The paper's ColourHist baseline: cosine of hue+saturation histograms.

As in the paper, the histograms cover "all pixels in an image", i.e. the whole crop
(``pixels: crop``, default); ``pixels: mask`` counts only the object's pixels. The paper
does not state bin counts: objm uses 30 hue bins (12° of hue each) and 32 saturation bins
(see :class:`~objm_plugins.extractors.colour_hist.ColourHistExtractor` for why).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from objm.method.similarity import visual_similarity
from objm.types import Crop
from objm_plugins.extractors.colour_hist import ColourHistExtractor

__all__ = ["ColourHistMatcher"]


class ColourHistMatcher:
    """Match objects by colour: ``S = v_t v_sᵀ`` with ``v`` the normalised histograms.

    Args:
        hue_bins: hue bins of :class:`~objm_plugins.extractors.colour_hist.ColourHistExtractor`
            (default 30, 12° of hue each).
        saturation_bins: saturation bins of the extractor (default 32, 8 levels each).
        pixels: ``crop`` (default, the paper's: every pixel of the crop) or ``mask`` (the
            object's pixels only).

    Colour needs no labels, so there is no ``by`` here (``matcher.by`` is
    :class:`~objm_plugins.matchers.ground_truth.GroundTruthMatcher`'s: what counts as the same object).

    Raises:
        ConfigError: if a bin count or ``pixels`` is invalid.
    """

    def __init__(self, hue_bins: int = 30, saturation_bins: int = 32, pixels: str = "crop") -> None:
        self.extractor = ColourHistExtractor(hue_bins=hue_bins, saturation_bins=saturation_bins, pixels=pixels)

    def stats(self) -> dict[str, str]:
        """What results.json's ``matcher_stats`` records: which pixels were counted."""
        return {"pixels": self.extractor.pixels}

    def similarity(self, source: Sequence[Crop], target: Sequence[Crop], labels: Sequence[str]) -> np.ndarray:
        """Cosine similarity of the crops' colour histograms.

        Args:
            source: crops of the current scene.
            target: crops of the goal scene.
            labels: the dataset's labels (unused: colour needs no labels).

        Returns:
            ``(len(target), len(source))`` float32 in [0, 1] (histograms are non-negative).

        Raises:
            DataError: with ``pixels="mask"``, if a crop's mask is empty.
        """
        return visual_similarity(self.extractor.encode_images(source), self.extractor.encode_images(target))
