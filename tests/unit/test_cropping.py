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


# ---------------------------------------------------------------------------- Crop.box
def test_box_is_the_padded_window_in_the_source_image():
    image, mask = _scene()  # object rows 5..14, columns 10..13; padding 0.2 × 10 = 2 px
    crop = crop_from_mask(image, mask, key="k", padding=0.2)
    assert crop.box == (8, 3, 16, 17)  # (x0, y0, x1, y1), ends exclusive
    x0, y0, x1, y1 = crop.box
    assert (crop.image == image[y0:y1, x0:x1]).all() and (crop.mask == mask[y0:y1, x0:x1]).all()
    assert crop_from_mask(image, mask, key="k", padding=5.0).box == (0, 0, 30, 20)  # clipped to the image


def test_square_box_is_centred_and_may_reach_past_the_image():
    image, mask = _scene()  # side 10 + 2·2 = 14: x from (10+14-14)//2 = 5, y from (5+15-14)//2 = 3
    assert crop_from_mask(image, mask, key="k", padding=0.2, square=True).box == (5, 3, 19, 17)
    wide = np.zeros((20, 30), bool)
    wide[9:11, :] = True  # 30 px long in a 20 px tall image: the square window is 30 tall
    crop = crop_from_mask(image, wide, key="w", padding=0.0, square=True)
    assert crop.box == (0, -5, 30, 25) and crop.image.shape == (30, 30, 3)


@pytest.mark.parametrize("kwargs", [{"padding": 0.2}, {"padding": 5.0}, {"padding": 0.2, "square": True},
                                    {"padding": 0.2, "background": [0, 0, 0]}])
def test_paste_mask_puts_the_crop_back_where_it_was_cut(kwargs):
    from objm.method.cropping import paste_mask

    image, mask = _scene()
    assert (paste_mask(crop_from_mask(image, mask, key="k", **kwargs), image.shape) == mask).all()
    wide = np.zeros((20, 30), bool)
    wide[9:11, 3:29] = True
    assert (paste_mask(crop_from_mask(image, wide, key="w", padding=0.1, square=True), image.shape) == wide).all()


def test_paste_mask_without_a_box_is_a_clear_error():
    from objm.method.cropping import paste_mask
    from objm.types import Crop

    crop = Crop(image=np.zeros((2, 2, 3), np.uint8), mask=np.ones((2, 2), bool), label=None, instance=None, key="c")
    assert crop.box is None  # the new field is optional and last: old constructions are unchanged
    with pytest.raises(DataError, match="crop 'c' has no box"):
        paste_mask(crop, (10, 10, 3))


def test_box_is_not_part_of_the_crop_key_or_cache_digest():
    import dataclasses

    from objm.embedding.cache import crop_digest

    image, mask = _scene()
    crop = crop_from_mask(image, mask, key="k", padding=0.2)
    moved = dataclasses.replace(crop, box=(0, 0, 8, 14))
    assert crop.key == moved.key == "k" and crop_digest(crop) == crop_digest(moved)
    assert crop_digest(crop) == crop_digest(dataclasses.replace(crop, box=None))


def test_a_box_that_does_not_span_the_image_is_refused():
    from objm.types import Crop

    px, m = np.zeros((2, 3, 3), np.uint8), np.ones((2, 3), bool)
    assert Crop(px, m, None, None, "c", (4, 1, 7, 3)).box == (4, 1, 7, 3)  # positional, as the contract lists
    with pytest.raises(ValueError, match=r"box \(0, 0, 2, 3\) .* must span the image's 3×2 pixels"):
        Crop(image=px, mask=m, label=None, instance=None, key="c", box=(0, 0, 2, 3))
    with pytest.raises(ValueError, match="box must be four integers"):
        Crop(image=px, mask=m, label=None, instance=None, key="c", box=(0, 0, 3))
