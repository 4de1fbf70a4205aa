"""``objm data fetch lvis``: the LVIS annotations and only the COCO images the classes need.

Steps, each resumable (rerunning the command continues where it stopped):

1. download ``lvis_v1_<split>.json.zip`` (HTTP range resume, size/checksum check) and
   extract ``lvis_v1_<split>.json`` into the root — skipped when the JSON is there;
2. build the dataset's index (the prepare step of ``dataset=lvis``, so the first run does
   not parse the JSON again) for the classes and ``min_area``;
3. download the images that hold a kept instance — ``<root>/<folder>/<file>`` from each
   image's ``coco_url`` — in parallel, skipping those already complete; each arrives as a
   ``.part`` file, is checked (announced length, JPEG start marker) and renamed.
"""

from __future__ import annotations

import logging
import os
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from objm.io.download import download_file, extract_zip, validate_fetch_options
from objm.errors import ConfigError, DataError

__all__ = ["fetch_lvis", "ANNOTATIONS_URL", "IMAGES_URL"]

log = logging.getLogger("objm.lvis")

#: The published annotation archives ({split}: train or val).
ANNOTATIONS_URL = "https://dl.fbaipublicfiles.com/LVIS/lvis_v1_{split}.json.zip"
#: COCO 2017 images: <IMAGES_URL>/<train2017|val2017>/<file>.
IMAGES_URL = "http://images.cocodataset.org"


def _check_jpeg(path: Path) -> str | None:
    if path.suffix.lower() not in (".jpg", ".jpeg"):
        return None
    with open(path, "rb") as fh:
        head = fh.read(2)
    return None if head == b"\xff\xd8" else "not a JPEG file (no start-of-image marker)"


def _fetch_image(url: str, dest: Path, timeout: float, retries: int) -> str | None:
    """Download one image; return what went wrong, or None."""
    try:
        download_file(url, dest, progress=False, timeout=timeout, retries=retries)
    except DataError as exc:
        return str(exc)
    problem = _check_jpeg(dest)
    if problem:
        dest.unlink(missing_ok=True)  # wrong bytes: the next run downloads it again
        return f"{url}: {problem}"
    return None


def fetch_lvis(root: str | os.PathLike, *, split: str = "train", classes: Any = None, min_area: float = 1024,
               annotations_url: str = ANNOTATIONS_URL, images_url: str = IMAGES_URL,
               annotations_sha256: str | None = None, keep_zip: bool = False, workers: int = 8,
               progress: bool = True, timeout: float = 60.0, retries: int = 3,
               index_dir: str | os.PathLike | None = None,
               max_extract_bytes: int | str | None = None) -> dict[str, Any]:
    """Download LVIS v1 annotations and the COCO images the selected classes need.

    Args:
        root: the data folder (created); pass the same one as ``dataset.root``.
        split: ``train`` or ``val``.
        classes: exact LVIS category names, a file of names, or None for the shipped 40.
        min_area: the area rule (only images with a kept instance are downloaded).
        annotations_url: URL of the annotation zip; ``{split}`` is replaced by the split.
        images_url: base URL of the COCO images (``<images_url>/<folder>/<file>``).
        annotations_sha256: expected sha256 of the zip (64 hex digits, as text), where known.
        keep_zip: keep the zip after extracting it.
        workers: parallel image downloads.
        progress: draw progress bars on stderr.
        timeout: seconds to wait for a server before retrying.
        retries: retries per file after a transient failure.
        index_dir: where the dataset keeps its index (as ``dataset.index_dir``).
        max_extract_bytes: cap on the zip's uncompressed size (e.g. ``"8GiB"``); None:
            ``$OBJM_MAX_EXTRACT_BYTES`` or the default (:func:`objm.io.archive.max_extract_bytes`).

    Returns:
        A summary: ``root``, ``annotations``, ``index``, ``images`` (needed), ``downloaded``,
        ``present`` (already there).

    Raises:
        ConfigError: a malformed option (checked before anything is downloaded).
        DataError: if the annotations cannot be fetched, or some images could not be
            (the message says how many and names the first; rerun to resume).
    """
    from objm.console import progress as make_progress
    from objm_datasets.lvis.classes import SPLITS, read_class_list
    from objm_datasets.lvis.index import load_or_build_index

    if split not in SPLITS:
        raise ConfigError(f"split={split!r} is not valid for dataset 'lvis'; use one of: {', '.join(SPLITS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers={workers!r} must be an integer >= 1")
    checked = validate_fetch_options({"annotations_sha256": annotations_sha256,
                                      "max_extract_bytes": max_extract_bytes})
    root = Path(root).expanduser()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"cannot create the LVIS root {root}: {exc.strerror or exc}") from None
    names = read_class_list(classes)
    json_path = root / f"lvis_v1_{split}.json"
    if not json_path.is_file():
        url = annotations_url.replace("{split}", split)
        archive = root / f"lvis_v1_{split}.json.zip"
        download_file(url, archive, sha256=checked["annotations_sha256"], progress=progress, timeout=timeout,
                      retries=retries)
        extracted = extract_zip(archive, root, max_bytes=checked["max_extract_bytes"])
        if not json_path.is_file():
            got = ", ".join(p.name for p in extracted[:5]) or "nothing"
            raise DataError(f"{archive} from {url} holds no {json_path.name} (it holds {got})")
        if not keep_zip:
            archive.unlink()
    index, status, index_file = load_or_build_index(json_path, names, min_area, index_dir=index_dir,
                                                    show_progress=progress)
    files = [str(f) for f in index.image_file]
    missing = [f for f in files if not (root / f).is_file()]
    base = images_url.rstrip("/")
    failures: list[str] = []
    lock = threading.Lock()
    bar = make_progress()
    task = bar.add_task("images", total=len(files), completed=len(files) - len(missing))
    if missing:
        pool = ThreadPoolExecutor(max_workers=workers)
        try:
            with bar if progress else _quiet():
                futures = {pool.submit(_fetch_image, f"{base}/{f}", root / f, timeout, retries): f for f in missing}
                for future in as_completed(futures):
                    problem = future.result()
                    if problem:
                        with lock:
                            failures.append(problem)
                    bar.update(task, advance=1)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    summary = {"root": str(root), "split": split, "annotations": str(json_path), "index": status,
               "index_file": str(index_file) if index_file else None, "instances": len(index),
               "images": len(files), "present": len(files) - len(missing),
               "downloaded": len(missing) - len(failures), "failed": len(failures)}
    if failures:
        raise DataError(f"{len(failures)} of {len(files)} LVIS images could not be downloaded "
                        f"(first: {failures[0]})", hint="rerun the same command to resume")
    return summary


class _quiet:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> None:
        return None
