"""Writing crops as a crop folder (``objm data crops``): the layout :func:`objm.embedding.crops.folder_crops` reads.

A dataset's labelled crops (:func:`~objm.embedding.crops.crop_source`, the ones ``objm classify`` and
``objm prompts tune`` would use) become::

    OUT/
      crops.csv                  file,label,instance,key: where each crop came from
      <label>/0000.png           the crop, 8-bit RGB
      <label>/0000.mask.png      its mask, 0 = background, 255 = object
      …

so that ``crops=OUT`` reads back the same labels and the same pixels (image and mask). The
folder is written under a temporary name beside ``OUT`` and renamed to it at the end: a
killed export leaves no folder that looks complete.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from objm.embedding.crops import CropSource
from objm.errors import ConfigError, DataError
from objm.types import Crop

__all__ = ["CropExport", "MANIFEST", "export_crops", "check_out_folder", "check_label"]

#: The file listing each written crop's source (beside the class folders; the reader ignores it).
MANIFEST = "crops.csv"
_MANIFEST_FIELDS = ("file", "label", "instance", "key")


@dataclass
class CropExport:
    """What :func:`export_crops` wrote.

    Attributes:
        out: the crop folder.
        per_class: label → crops written, in the order classes were first met.
        stats: the source's counts (problems walked, failures, crops without a known label).
    """

    out: Path
    per_class: dict[str, int] = field(default_factory=dict)
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def n_crops(self) -> int:
        """Crops written in all."""
        return sum(self.per_class.values())


def check_out_folder(out: str | os.PathLike) -> Path:
    """``--out``: a folder that does not exist yet, or an empty one (nothing of the user's is replaced).

    Raises:
        ConfigError: ``out`` is a file, or a folder that is not empty.
    """
    path = Path(out).expanduser()
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {path} is a file, not a folder", hint="give a new folder, e.g. --out my_crops")
    if path.is_dir() and any(path.iterdir()):
        raise ConfigError(f"--out {path} is not empty: crops are written only into a new or empty folder",
                          hint=f"choose another --out, or remove it first (rm -r {path})")
    return path


def check_label(label: str) -> str:
    """A label as a folder name the crop-folder reader gives back unchanged.

    Raises:
        DataError: a label with a path separator, a NUL, a leading ``.`` (hidden folders are not read),
            or none at all.
    """
    if not label or label.startswith(".") or "/" in label or "\0" in label or (os.sep != "/" and os.sep in label):
        raise DataError(f"label {label!r} cannot be a folder name of a crop folder "
                        "(no '/', no leading '.', not empty)",
                        hint="rename the class in the dataset (classes=…) or export another dataset")
    return label


def _png(array: np.ndarray, what: str, key: str) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", array)
    if not ok:
        raise DataError(f"{what} of crop {key} could not be encoded as PNG ({array.shape}, {array.dtype})")
    return buf.tobytes()


def _crop_pngs(crop: Crop) -> tuple[bytes, bytes]:
    """The crop's image (RGB, 8-bit) and mask (0/255) as PNG bytes."""
    import cv2

    image = np.asarray(crop.image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise DataError(f"crop {crop.key} is {image.dtype} {image.shape}; a crop is H×W×3 uint8 RGB")
    mask = np.asarray(crop.mask).astype(bool)
    if mask.shape != image.shape[:2]:
        raise DataError(f"crop {crop.key}: mask {mask.shape} does not fit its image {image.shape[:2]}")
    return (_png(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), "image", crop.key),
            _png(mask.astype(np.uint8) * 255, "mask", crop.key))


def export_crops(source: CropSource, out: str | os.PathLike, *, per_class: int | None = None,
                 advance: Callable[[int], None] | None = None) -> CropExport:
    """Write every labelled crop of ``source`` (at most ``per_class`` per class) as a crop folder.

    Args:
        source: the crops (:func:`objm.embedding.crops.crop_source`).
        out: the folder to create (it must not exist, or be empty: :func:`check_out_folder`).
        per_class: the most crops per class, the first ones met; None = all.
        advance: called with 1 per crop looked at (a progress bar).

    Returns:
        The :class:`CropExport`.

    Raises:
        ConfigError: ``out`` is not new or empty, or ``per_class`` is not a positive integer.
        DataError: no labelled crop at all, or a label that cannot be a folder name.
    """
    if per_class is not None and (isinstance(per_class, bool) or not isinstance(per_class, int) or per_class < 1):
        raise ConfigError(f"--per-class must be a positive integer, got {per_class!r}")
    path = check_out_folder(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.part-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    result = CropExport(out=path, stats=source.stats)
    rows: list[dict[str, str]] = []
    full: set[str] = set()
    try:
        tmp.mkdir()
        for crop in source.crops(set()):
            if advance is not None:
                advance(1)
            label = check_label(str(crop.label))
            n = result.per_class.get(label, 0)
            if per_class is not None and n >= per_class:
                continue
            image, mask = _crop_pngs(crop)
            folder = tmp / label
            folder.mkdir(exist_ok=True)
            name = f"{n:04d}"
            (folder / f"{name}.png").write_bytes(image)
            (folder / f"{name}.mask.png").write_bytes(mask)
            result.per_class[label] = n + 1
            rows.append({"file": f"{label}/{name}.png", "label": label, "instance": crop.instance or "",
                         "key": crop.key})
            if per_class is not None and n + 1 >= per_class:
                full.add(label)
                if full >= set(source.classes):  # every class has its crops: build no more problems
                    break
        if not rows:
            raise DataError(f"no labelled crops in {source.name}: nothing to write",
                            hint="check the dataset (n_problems, classes)")
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=_MANIFEST_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        (tmp / MANIFEST).write_text(buf.getvalue(), encoding="utf-8")
        check_out_folder(path)  # still new or empty: nothing of the user's was put there meanwhile
        if path.is_dir():
            path.rmdir()
        os.replace(tmp, path)  # the whole folder appears at once
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result
