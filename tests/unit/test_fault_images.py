"""Fault injection: image files whose header declares a huge size (issue 11, case 9).

A tiny PNG can declare 30000×30000 pixels; decoding it costs gigabytes. Every reader
(`objm.io.images.read_image`, the datasets' `read_rgb`/`read_raw`, crop folders, LVIS) must
refuse it from its header, before anything is decoded: the tests replace `cv2.imdecode`
with a function that fails if called.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import read_jsonl
from objm.io import images
from objm.errors import ConfigError, DataError
from objm.types import ProblemFailure
from objm.io.images import (DEFAULT_MAX_PIXELS, MAX_PIXELS_ENV, ImageFileError, ImageTooLargeError, image_info,
                         max_image_pixels, read_image)
from objm_datasets._files import read_raw, read_rgb
from objm_datasets.folder import FolderDataset
from folder_fixture import build_folder

BIG = 30000  # 900 Mpx declared


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def huge_png(path: Path, width: int = BIG, height: int = BIG, colour_type: int = 2) -> Path:
    """A valid PNG header declaring ``width``×``height`` over a few bytes of (far too little) data."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 1024)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b""))
    return path


def huge_jpeg(path: Path, width: int = BIG, height: int = BIG) -> Path:
    """A JPEG whose frame header (after an APP0 segment) declares ``width``×``height``."""
    app0 = b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = struct.pack(">BHHB", 8, height, width, 3) + b"\x01\x11\x00\x02\x11\x01\x03\x11\x01"
    path.write_bytes(b"\xff\xd8" + b"\xff\xe0" + struct.pack(">H", len(app0) + 2) + app0
                     + b"\xff\xc0" + struct.pack(">H", len(sof) + 2) + sof + b"\xff\xd9")
    return path


@pytest.fixture
def no_decode(monkeypatch):
    """cv2.imdecode / cv2.imread fail the test if called: the header check must come first."""
    def refuse(*args, **kwargs):
        raise AssertionError("an oversized image was decoded")

    monkeypatch.setattr(cv2, "imdecode", refuse)
    monkeypatch.setattr(cv2, "imread", refuse)


@pytest.fixture(autouse=True)
def default_limit(monkeypatch):
    monkeypatch.delenv(MAX_PIXELS_ENV, raising=False)


def test_headers_give_size_and_channels_without_decoding(tmp_path, no_decode):
    assert image_info(huge_png(tmp_path / "a.png")) == images.ImageInfo("png", BIG, BIG, 3)
    assert image_info(huge_png(tmp_path / "g.png", 7, 5, colour_type=0)).grey
    assert image_info(huge_jpeg(tmp_path / "a.jpg", 40000, 20000)) == images.ImageInfo("jpeg", 40000, 20000, 3)
    assert image_info(b"not an image at all") is None


def test_real_files_headers_match_their_decoded_shapes(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 255, (13, 17, 3), np.uint8)
    for name, channels in (("c.png", 3), ("c.jpg", 3), ("c.bmp", 3), ("c.webp", 3), ("c.tiff", 3)):
        cv2.imwrite(str(tmp_path / name), rgb)
        info = image_info(tmp_path / name)
        assert (info.width, info.height, info.channels) == (17, 13, channels), name
    cv2.imwrite(str(tmp_path / "g.jpg"), rgb[:, :, 0])
    cv2.imwrite(str(tmp_path / "d.png"), np.zeros((4, 6), np.uint16))
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 6, 4), np.uint8))
    assert image_info(tmp_path / "g.jpg").grey and image_info(tmp_path / "d.png") == images.ImageInfo("png", 6, 4, 1)
    assert image_info(tmp_path / "a.png").channels == 4
    assert (read_image(tmp_path / "c.png") == rgb).all()  # written as BGR, read back as BGR
    from PIL import Image

    exif = Image.Exif()
    exif[0x010E] = "a scene"  # an EXIF segment before the frame header
    Image.fromarray(rgb).save(tmp_path / "p.jpg", progressive=True, exif=exif)
    assert image_info(tmp_path / "p.jpg") == images.ImageInfo("jpeg", 17, 13, 3)
    assert read_image(tmp_path / "p.jpg").shape == (13, 17, 3)


def test_a_huge_png_is_refused_from_its_header_in_one_line(tmp_path, no_decode):
    path = huge_png(tmp_path / "scene.png")
    assert path.stat().st_size < 200
    with pytest.raises(ImageTooLargeError) as err:
        read_image(path)
    text = str(err.value)
    assert "\n" not in text and err.value.path == str(path)
    assert text == (f"image {path} is 30000×30000 = 900,000,000 pixels, more than the limit of 100,000,000; "
                    f"if it is genuine, raise the limit: export OBJM_MAX_IMAGE_PIXELS=900000000")
    with pytest.raises(ImageTooLargeError, match="30000×30000"):
        images.decode_image(path.read_bytes(), cv2.IMREAD_COLOR, source=path)
    with pytest.raises(ImageTooLargeError, match="40000×20000"):
        read_image(huge_jpeg(tmp_path / "scene.jpg", 40000, 20000))


def test_the_limit_is_raised_by_the_environment_variable_or_the_argument(tmp_path, monkeypatch):
    assert max_image_pixels() == DEFAULT_MAX_PIXELS == 100_000_000
    path = huge_png(tmp_path / "wide.png", 20000, 10000)  # 200 Mpx: over the default
    monkeypatch.setattr(cv2, "imdecode", lambda *a: None)  # past the check, "decoding" fails
    with pytest.raises(ImageTooLargeError):
        read_image(path)
    monkeypatch.setenv(MAX_PIXELS_ENV, "200000000")
    assert max_image_pixels() == 200_000_000
    with pytest.raises(ImageFileError, match="cannot decode image") as err:
        read_image(path)  # the size is allowed now; the (fake) data is what fails
    assert not isinstance(err.value, ImageTooLargeError)
    with pytest.raises(ImageTooLargeError, match="more than the limit of 1,000"):
        read_image(path, max_pixels=1000)
    monkeypatch.setenv(MAX_PIXELS_ENV, "lots")
    with pytest.raises(ConfigError, match="OBJM_MAX_IMAGE_PIXELS='lots' must be a positive integer"):
        max_image_pixels()


def test_small_images_are_read_unchanged_under_a_low_limit(tmp_path, monkeypatch):
    rgb = np.arange(6 * 5 * 3, dtype=np.uint8).reshape(6, 5, 3)
    cv2.imwrite(str(tmp_path / "s.png"), rgb[:, :, ::-1])
    monkeypatch.setenv(MAX_PIXELS_ENV, "30")  # exactly 5×6
    assert (read_rgb(tmp_path / "s.png") == rgb).all()
    monkeypatch.setenv(MAX_PIXELS_ENV, "29")
    with pytest.raises(ImageTooLargeError, match="5×6 = 30 pixels"):
        read_raw(tmp_path / "s.png")


def test_dataset_readers_refuse_without_decoding(tmp_path, no_decode):
    path = huge_png(tmp_path / "color.png")
    for reader in (read_rgb, read_raw):
        with pytest.raises(ImageTooLargeError, match="30000×30000"):
            reader(path)


def test_a_crop_folder_with_a_huge_crop_fails_in_one_line(tmp_path, no_decode):
    from objm.embedding.crops import folder_crops

    (tmp_path / "crops" / "mug").mkdir(parents=True)
    huge_png(tmp_path / "crops" / "mug" / "a.png")
    source = folder_crops(tmp_path / "crops")
    with pytest.raises(DataError, match=r"crops/mug/a.png is 30000×30000"):
        list(source.crops(set()))


def test_a_huge_scene_image_in_a_folder_dataset_is_a_recorded_failure(cli, tmp_path):
    root = build_folder(tmp_path / "robot")
    huge_png(root / "scenes" / "goal_01" / "rgb.png")
    ds = FolderDataset(root=root)  # the header is colour: accepted here, refused when read
    failed = ds.problem(0, 0)
    assert isinstance(failed, ProblemFailure) and failed.path == str(root / "scenes" / "goal_01" / "rgb.png")
    assert "30000×30000" in failed.reason and MAX_PIXELS_ENV in failed.reason
    run_dir = tmp_path / "run"
    code, _, err = cli("run", "matcher=colour_hist", "dataset=folder", f"dataset.root={root}",
                       "max_failure_rate=0.5", f"hydra.run.dir={run_dir}")
    assert code == 0, err
    (failure,) = read_jsonl(run_dir / "failures.jsonl")
    assert failure["id"] == "folder:0000/current_01->goal_01" and "more than the limit" in failure["reason"]
    assert json.loads((run_dir / "results.json").read_text())["failures"] == 1


@pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy keyword")
def test_lvis_refuses_a_huge_image_without_decoding(tmp_path, monkeypatch):
    from lvis_fixture import make_lvis
    from objm_datasets.lvis import LvisDataset, default_classes

    classes = default_classes()[:10]
    info = make_lvis(tmp_path, classes=classes, n_images=8)
    victim = tmp_path / info["data"]["images"][0]["coco_url"].split("/", 3)[-1]
    huge_png(victim)  # a PNG behind a .jpg name: the header decides, not the suffix
    real = cv2.imdecode

    def guarded(data, flags):
        assert image_info(data).pixels <= DEFAULT_MAX_PIXELS, "an oversized image was decoded"
        return real(data, flags)

    monkeypatch.setattr(cv2, "imdecode", guarded)
    ds = LvisDataset(root=tmp_path, classes=classes, n_way=10, n_problems=4, crop_cache=False, show_progress=False)
    failures = [p for p in ds.problems(0) if isinstance(p, ProblemFailure)]
    assert failures and {f.path for f in failures} == {str(victim)}
    assert all("30000×30000" in f.reason and MAX_PIXELS_ENV in f.reason for f in failures)
