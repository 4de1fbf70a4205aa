"""Cutting crops from image + mask: box, padding, background, validation."""

from __future__ import annotations

import numpy as np
import pytest

from objm.method.cropping import check_crop_options, crop_from_mask, mask_bbox
from objm.errors import ConfigError, DataError


def _scene():
    image = np.zeros((20, 30, 3), np.uint8)
    image[..., 2] = 200  # blue background
    mask = np.zeros((20, 30), bool)
    mask[5:15, 10:14] = True  # a 10×4 object
    image[mask] = (255, 0, 0)
    return image, mask


def test_bbox_is_tight_with_exclusive_ends():
    _, mask = _scene()
    assert mask_bbox(mask) == (5, 10, 15, 14)


def test_padding_is_a_fraction_of_the_longer_side_and_clipped():
    image, mask = _scene()
    crop = crop_from_mask(image, mask, key="k", padding=0.2)  # 0.2 × 10 = 2 px each side
    assert crop.image.shape == (14, 8, 3) and crop.mask.shape == (14, 8)
    assert crop.mask.sum() == 40 and crop.area == 40
    big = crop_from_mask(image, mask, key="k", padding=5.0)  # 50 px: clipped to the image
    assert big.image.shape == (20, 30, 3)


def test_background_keep_or_fill():
    image, mask = _scene()
    kept = crop_from_mask(image, mask, key="k", padding=0.2, label="red", instance="r1")
    assert (kept.image[~kept.mask] == (0, 0, 200)).all()
    filled = crop_from_mask(image, mask, key="k", padding=0.2, background=[0, 255, 0])
    assert (filled.image[~filled.mask] == (0, 255, 0)).all()
    assert (filled.image[filled.mask] == (255, 0, 0)).all()
    assert kept.label == "red" and kept.instance == "r1" and kept.key == "k"
    assert image[0, 0, 2] == 200  # the source image is not modified


def test_empty_and_small_masks_are_clear_errors():
    image, mask = _scene()
    with pytest.raises(DataError, match=r"crop 'obj/1': mask has 0 pixel\(s\).*\(empty mask\)"):
        crop_from_mask(image, np.zeros_like(mask), key="obj/1")
    with pytest.raises(DataError, match="fewer than min_area=64"):
        crop_from_mask(image, mask, key="obj/1", min_area=64)
    with pytest.raises(DataError, match="does not match image"):
        crop_from_mask(image, mask[:10], key="obj/1")


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"padding": -0.1, "background": "keep", "min_area": 1}, "padding=-0.1 must be >= 0"),
    ({"padding": 0.1, "background": "black", "min_area": 1}, "background='black' must be 'keep' or an RGB triple"),
    ({"padding": 0.1, "background": [0, 0, 300], "min_area": 1}, "must be 'keep' or an RGB triple"),
    ({"padding": 0.1, "background": [0, 0], "min_area": 1}, "must be 'keep' or an RGB triple"),
    ({"padding": 0.1, "background": "keep", "min_area": 0}, "min_area=0 must be an integer >= 1"),
])
def test_crop_options_are_validated(kwargs, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        check_crop_options(**kwargs)


def test_crop_options_are_normalised():
    assert check_crop_options(padding=0, background=[1, 2, 3], min_area=5) == (0.0, (1, 2, 3), 5)
    assert check_crop_options(padding=0.1, background="keep") == (0.1, "keep", None)
