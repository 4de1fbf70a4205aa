"""Reading image files without believing their headers blindly: size is checked before decoding.

A 2.7 MB PNG can declare 30000×30000 pixels and cost gigabytes of memory and most of a
minute to decode before anything could object to it. Every image objm reads from a user
or a dataset (scene images, masks, label images, crop folders, the crop cache) goes
through :func:`read_image` / :func:`decode_image`, which read the width and height from
the file's header (PNG and JPEG parsed here; other formats through Pillow's lazy
``Image.open``, which decodes nothing) and refuse an image of more than
:func:`max_image_pixels` pixels *before* decoding it.

The limit is :data:`DEFAULT_MAX_PIXELS` (100 million pixels, e.g. 10000×10000); the
environment variable ``OBJM_MAX_IMAGE_PIXELS`` raises (or lowers) it, and a call may pass
``max_pixels=``.
"""

from __future__ import annotations

import io
import os
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from objm.errors import ConfigError, DataError

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "MAX_PIXELS_ENV",
    "ImageFileError",
    "ImageTooLargeError",
    "ImageInfo",
    "image_info",
    "max_image_pixels",
    "check_image_size",
    "decode_image",
    "read_image",
    "read_rgb",
    "binary_mask",
    "instance_masks",
    "read_masks",
]

#: Largest image (width × height) read by default: 100 Mpx, 300 MB as decoded 8-bit RGB.
DEFAULT_MAX_PIXELS = 100_000_000
#: Environment variable that sets another limit (a positive integer number of pixels).
MAX_PIXELS_ENV = "OBJM_MAX_IMAGE_PIXELS"

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# PNG colour type -> channels as decoded (palette images decode to colour).
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}
# JPEG start-of-frame markers (SOF0..SOF15 except DHT C4, JPG C8 and DAC CC).
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_JPEG_MAX_JUNK = 1 << 16  # stray bytes between segments before the header is given up as not a JPEG
_PIL_CHANNELS = {"1": 1, "L": 1, "P": 3, "LA": 2, "La": 2, "PA": 4, "I": 1, "I;16": 1, "I;16B": 1,
                 "I;16L": 1, "F": 1, "RGB": 3, "YCbCr": 3, "LAB": 3, "HSV": 3, "RGBA": 4, "RGBa": 4,
                 "RGBX": 4, "CMYK": 4}


class ImageFileError(DataError):
    """An image file is missing, cannot be decoded, or is too large to decode.

    Datasets turn it into a :class:`~objm.types.ProblemFailure` (recorded, the run goes on).

    Attributes:
        path: the file at fault.
    """

    def __init__(self, message: str, path: str | os.PathLike) -> None:
        super().__init__(message)
        self.path = str(path)


class ImageTooLargeError(ImageFileError):
    """An image's header declares more pixels than the limit (:func:`max_image_pixels`)."""


@dataclass(frozen=True)
class ImageInfo:
    """What an image file's header says, read without decoding it.

    Attributes:
        format: ``"png"``, ``"jpeg"`` or Pillow's format name in lower case.
        width: pixels.
        height: pixels.
        channels: channels as stored (1 grey, 2 grey + alpha, 3 colour, 4 colour + alpha / CMYK;
            palette images count as colour).
    """

    format: str
    width: int
    height: int
    channels: int

    @property
    def pixels(self) -> int:
        """``width × height``."""
        return self.width * self.height

    @property
    def grey(self) -> bool:
        """True for a single-channel (or grey + alpha) image."""
        return self.channels in (1, 2)


def max_image_pixels() -> int:
    """The pixel limit in force: ``$OBJM_MAX_IMAGE_PIXELS`` if set, else :data:`DEFAULT_MAX_PIXELS`.

    Raises:
        ConfigError: the variable is set to something other than a positive integer.
    """
    raw = os.environ.get(MAX_PIXELS_ENV, "").strip()
    if not raw:
        return DEFAULT_MAX_PIXELS
    try:
        value = int(raw.replace("_", ""))
    except ValueError:
        value = 0
    if value <= 0:
        raise ConfigError(f"{MAX_PIXELS_ENV}={raw!r} must be a positive integer number of pixels",
                          hint=f"e.g. export {MAX_PIXELS_ENV}=400000000")
    return value


def _png_info(head: bytes) -> ImageInfo | None:
    # signature (8) + IHDR length (4) + b"IHDR" (4) + width, height (4 + 4) + depth, colour type
    if len(head) < 26 or head[12:16] != b"IHDR":
        return None
    width, height = struct.unpack(">II", head[16:24])
    return ImageInfo("png", width, height, _PNG_CHANNELS.get(head[25], 3))


def _jpeg_info(fh: io.BufferedIOBase) -> ImageInfo | None:
    fh.seek(2)
    junk = 0
    while True:
        byte = fh.read(1)
        while byte and byte != b"\xff":  # stray bytes before a marker (decoders tolerate a few)
            junk += 1
            if junk > _JPEG_MAX_JUNK:
                return None
            byte = fh.read(1)
        while byte == b"\xff":  # fill bytes
            byte = fh.read(1)
        if not byte:
            return None
        marker = byte[0]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            continue
        if marker in (0xD9, 0xDA):  # end of image or start of scan before any frame header
            return None
        raw = fh.read(2)
        if len(raw) < 2:
            return None
        length = struct.unpack(">H", raw)[0]
        if length < 2:
            return None
        if marker in _JPEG_SOF:
            frame = fh.read(6)
            if len(frame) < 6:
                return None
            _, height, width, channels = struct.unpack(">BHHB", frame)
            return ImageInfo("jpeg", width, height, channels)
        fh.seek(length - 2, os.SEEK_CUR)


def _pil_info(fh: io.BufferedIOBase, name: str) -> ImageInfo | None:
    from PIL import Image, UnidentifiedImageError

    fh.seek(0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(fh) as im:  # lazy: reads the header only
                return ImageInfo(str(im.format or "").lower(), int(im.size[0]), int(im.size[1]),
                                 _PIL_CHANNELS.get(im.mode, 3))
    except Image.DecompressionBombError:  # over twice Pillow's own limit: it will not even give the size
        raise ImageTooLargeError(
            f"image {name} has more than {2 * (Image.MAX_IMAGE_PIXELS or 0):,} pixels; objm reads images that "
            "large only as PNG or JPEG", name) from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, struct.error):
        return None


def image_info(source: str | os.PathLike | bytes | bytearray | memoryview | np.ndarray,
               name: str | os.PathLike | None = None) -> ImageInfo | None:
    """Width, height and channels from an image's header, without decoding it.

    Args:
        source: a file path, or the file's bytes.
        name: what to call it in errors (default: the path, or ``<bytes>``).

    Returns:
        The :class:`ImageInfo`, or None when the header is not one of a readable image.

    Raises:
        OSError: the file cannot be opened.
        ImageTooLargeError: a format other than PNG/JPEG so large that Pillow refuses its header.
    """
    if isinstance(source, (str, os.PathLike)):
        with open(source, "rb") as fh:
            return _info_of(fh, str(name or source))
    data = source.tobytes() if isinstance(source, np.ndarray) else bytes(source)
    return _info_of(io.BytesIO(data), str(name or "<bytes>"))


def _info_of(fh: io.BufferedIOBase, name: str) -> ImageInfo | None:
    head = fh.read(32)
    if head.startswith(_PNG_SIGNATURE):
        return _png_info(head)
    if head.startswith(b"\xff\xd8"):
        return _jpeg_info(fh)
    return _pil_info(fh, name)


def check_image_size(info: ImageInfo, path: str | os.PathLike, max_pixels: int | None = None) -> None:
    """Refuse an image larger than the limit (before it is decoded).

    Args:
        info: its header.
        path: the file (named in the error).
        max_pixels: the limit; None: :func:`max_image_pixels`.

    Raises:
        ImageTooLargeError: ``info.pixels > max_pixels`` (one line naming the file, its size and
            how to raise the limit).
    """
    limit = max_image_pixels() if max_pixels is None else int(max_pixels)
    if info.pixels > limit:
        raise ImageTooLargeError(
            f"image {path} is {info.width}×{info.height} = {info.pixels:,} pixels, more than the limit of "
            f"{limit:,}; if it is genuine, raise the limit: export {MAX_PIXELS_ENV}={info.pixels}", path)


def decode_image(data: bytes | np.ndarray, flags: int, *, source: str | os.PathLike,
                 max_pixels: int | None = None) -> np.ndarray:
    """Decode an image's bytes with OpenCV after checking its header's size.

    Args:
        data: the file's bytes.
        flags: an OpenCV ``IMREAD_*`` flag.
        source: the file's name, for errors.
        max_pixels: the pixel limit; None: :func:`max_image_pixels`.

    Returns:
        The decoded array (BGR order for colour, as OpenCV gives it).

    Raises:
        ImageTooLargeError: the header declares too many pixels (nothing is decoded).
        ImageFileError: empty, truncated or not an image.
    """
    import cv2  # imported here: plugins are listed by metadata without importing OpenCV

    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1)
    info = image_info(buf, source) if buf.size else None
    if info is None or info.width == 0 or info.height == 0:
        raise ImageFileError(f"cannot decode image {source} (empty, truncated or not an image)", source)
    check_image_size(info, source, max_pixels)
    image = cv2.imdecode(buf, flags)
    if image is None:
        raise ImageFileError(f"cannot decode image {source} (empty, truncated or not an image)", source)
    return image


def read_image(path: str | os.PathLike, flags: int | None = None, *, max_pixels: int | None = None) -> np.ndarray:
    """Read an image file with OpenCV, refusing it before decoding if its header declares too many pixels.

    Bytes are read with NumPy and decoded with ``cv2.imdecode`` (``cv2.imread`` cannot open
    non-ASCII paths on Windows).

    Args:
        path: the file.
        flags: an OpenCV ``IMREAD_*`` flag (default ``IMREAD_COLOR``: 3-channel 8-bit BGR).
        max_pixels: the pixel limit; None: :func:`max_image_pixels`.

    Returns:
        The decoded array.

    Raises:
        ImageFileError: missing, unreadable, empty, truncated or not an image (``.path`` names it).
        ImageTooLargeError: more pixels than the limit.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise ImageFileError(f"missing image {path}", path)
    try:
        info = image_info(path)
    except OSError as exc:
        raise ImageFileError(f"cannot read image {path}: {exc.strerror or exc}", path) from exc
    if info is None or info.width == 0 or info.height == 0:
        raise ImageFileError(f"cannot decode image {path} (empty, truncated or not an image)", path)
    check_image_size(info, path, max_pixels)
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise ImageFileError(f"cannot read image {path}: {exc.strerror or exc}", path) from exc
    image = cv2.imdecode(data, cv2.IMREAD_COLOR if flags is None else flags) if data.size else None
    if image is None:
        raise ImageFileError(f"cannot decode image {path} (empty, truncated or not an image)", path)
    return image


# ---------------------------------------------------------------------------- colour images and masks
# One goal or current image and its object masks, as ``objm match`` and ``objm serve`` read them
# (the layout of the folder dataset's scenes: a folder of one PNG per object, or one label image).


def read_rgb(path: str | os.PathLike, *, max_pixels: int | None = None) -> np.ndarray:
    """Read an 8-bit colour image as H×W×3 uint8 RGB, refusing a greyscale one.

    Args:
        path: a PNG or JPEG file (an alpha channel is dropped).
        max_pixels: the pixel limit; None: :func:`max_image_pixels`.

    Returns:
        The RGB array.

    Raises:
        ImageFileError: missing, unreadable, too large, or greyscale (objm does not guess colour).
    """
    import cv2

    path = Path(path)
    try:
        info = image_info(path) if path.is_file() else None
    except OSError:
        info = None  # read_image names the problem
    if info is not None and info.grey:
        raise ImageFileError(f"{path} is a greyscale image; objm needs colour: save it as 8-bit RGB", path)
    return np.ascontiguousarray(read_image(path, cv2.IMREAD_COLOR, max_pixels=max_pixels)[:, :, ::-1])


def binary_mask(array: np.ndarray) -> np.ndarray:
    """A mask image's object pixels: non-zero in any channel (H×W bool)."""
    array = np.asarray(array)
    return (array.max(axis=2) if array.ndim == 3 else array) > 0


def instance_masks(label: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """The objects of an instance-label image: ``(id, H×W bool)`` per non-zero value, ids ascending.

    Args:
        label: H×W (or H×W×C: the first channel counts) 8- or 16-bit label image; 0 = background.
    """
    label = np.asarray(label)
    label = label[..., 0] if label.ndim == 3 else label
    return [(int(v), label == v) for v in np.unique(label) if v != 0]


def _natural_key(name: str) -> tuple:
    """``obj2`` before ``obj10``: digit runs compare as numbers."""
    import re

    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name))


def read_masks(path: str | os.PathLike, *, max_pixels: int | None = None) -> tuple[list[str], list[np.ndarray]]:
    """The object masks of one image: a folder of one PNG per object, or one instance-label PNG.

    Args:
        path: a folder (each ``<name>.png`` is one object, non-zero pixels; names in natural
            order: ``2`` before ``10``), or a label image (pixel = object id 1, 2, …; 0 = background;
            names are the ids).
        max_pixels: the pixel limit per file; None: :func:`max_image_pixels`.

    Returns:
        ``(names, masks)``: H×W bool masks in that order, with their names.

    Raises:
        ImageFileError: a missing path, a folder without PNGs, or an unreadable file (naming it).
        DataError: masks of different sizes.
    """
    import cv2

    path = Path(path)
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() == ".png" and p.is_file()),
                       key=lambda p: _natural_key(p.stem))
        if not files:
            raise ImageFileError(f"mask folder {path} holds no .png file (one PNG per object, non-zero = object)",
                                 path)
        names = [p.stem for p in files]
        masks = [binary_mask(read_image(p, cv2.IMREAD_UNCHANGED, max_pixels=max_pixels)) for p in files]
        for p, m in zip(files, masks):
            if m.shape != masks[0].shape:
                raise DataError(f"mask {p} is {m.shape[1]}×{m.shape[0]} but {files[0]} is "
                                f"{masks[0].shape[1]}×{masks[0].shape[0]}: every mask of an image has its size")
        return names, masks
    if not path.exists():
        raise ImageFileError(f"no mask folder or instance-label image {path}", path)
    found = instance_masks(read_image(path, cv2.IMREAD_UNCHANGED, max_pixels=max_pixels))
    return [str(i) for i, _ in found], [m for _, m in found]
