"""Reading the MIT-Princeton APC 2016 "Shelf & Tote" benchmark in its published format.

What the format is, and where that was read (github.com/andyzeng/apc-vision-toolbox,
the toolbox of Zeng et al., "Multi-view Self-supervised Deep Learning for 6D Pose
Estimation in the Amazon Picking Challenge", ICRA 2017):

- Layout of the extracted ``benchmark.zip`` (``data/benchmark`` in the toolbox;
  ``evaluation/prepBenchmark.m``, ``evaluation/runEval.m``, ``evaluation/getError.m``)::

      ROOT/office/test/{shelf,tote}/scene-NNNN/
      ROOT/warehouse/{practice,competition}/{shelf,tote}/scene-NNNN/
      ROOT/{office,warehouse}/calibration/…           camera calibration, not scenes
      ROOT/{office,warehouse}/empty/{shelf,tote}/…    empty bins and tote (used as
                                                      background by other loaders)
      ROOT/labels.mat, objects.mat, scenes.mat         6D pose labels (not used here)

  The scene name is its path below ROOT, e.g. ``office/test/shelf/scene-0001``
  (``tmpPrediction.sceneName`` in ``runEval.m``); ``office``/``warehouse`` is the
  location (the two lightings).
- ``scene-NNNN/cam.info.txt`` (``rgbd-utils/matlab/loadScene.m``,
  ``data/sample/scene-0000/cam.info.txt``)::

      # Environment: shelf                 (or tote)
      # Bin ID: B                          (tote scenes: N/A)
      # Objects: ["crayola_24_ct","kleenex_tissue_box"]   (a repeated name = several instances)

      # Color camera intrinsic matrix      (3 rows of 3 tab-separated %15.8e numbers)
      # Depth camera intrinsic matrix
      # Depth-to-color camera extrinsic matrix   (4 rows of 4)
      # Bin-to-world transformation matrix
      # Camera-to-world extrinsic matrix (camera pose) for frame-000000   (4×4, one per frame)
      …
- ``frame-NNNNNN.color.png``: 640×480 8-bit RGB. Shelf scenes have 15 frames (a
  3×5 grid of viewpoints swept row by row, alternating direction), tote scenes 18
  (six sweeps of three; ``getObjectPose.m`` uses frames 1–15 / 1–18, and the poses in
  ``data/sample/scene-0000/cam.info.txt`` and ``data/sample/calibration/tote/cam.poses.txt``
  show the patterns).
- ``frame-NNNNNN.depth.png``: 16-bit PNG, aligned to colour, depth in 0.1 mm,
  stored circularly bit-shifted left by 3 (``rgbd-utils/matlab/readDepth.m``:
  ``bitor(bitshift(d,13), bitshift(d,-3)) / 10000`` gives metres; ``writeDepth.m``
  the inverse); ``raw/frame-NNNNNN.depth.png`` is the unaligned raw depth.
- ``segm/frame-NNNNNN.segm.png``: the ground-truth segmentation, an 8-bit label
  image whose pixel is ``6 × object id`` (0 = background), the id being the 1-based
  index in the toolbox's ``objectNames.mat`` (``runEval.m``:
  ``double(segm)./6 == objId``). That list is the 39 names in alphabetical order:
  the APC 2016 loaders of K. Wada (``APC2016DatasetBase.label_names``, with the note
  "54/6 = 9 (dasani_water_bottle)") use that order and decode the same way.
- Per-object masks ``masks/frame-NNNNNN.<object>.mask.png`` appear in the toolbox
  only as segmentation *outputs*: 16-bit confidence maps (``value / 65535`` in 0..1),
  each object with its own threshold in ``masks/<object>.thresh.txt`` (one number,
  read with ``dlmread``). ``runEval.m`` scores the predicted mask
  ``double(mask)./65535 > dlmread('<object>.thresh.txt')`` per object; a
  commented-out branch of it writes ground-truth masks as 0/65535 from ``segm``.
  Use them with ``mask_pattern="masks/frame-{frame:06d}.{object}.mask.png"`` and
  either one raw threshold for every object (``threshold``: the largest stored value
  that is background) or, as the toolbox does, each object's own
  (``threshold_pattern="masks/{object}.thresh.txt"``: object = value / dtype max > t).

Assumptions (not stated by the sources): several instances of one object in a scene
share one label, so they form one crop; a ``segm`` value that is no listed object of
the scene is ignored.
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from objm.errors import DataError
from objm_datasets._files import ImageFileError, did_you_mean, read_raw

__all__ = [
    "APC_OBJECTS", "SEGM_SCALE", "DEFAULT_MASK_PATTERN", "COLOR_PATTERN", "DEPTH_PATTERN", "ENVIRONMENTS",
    "CamInfo", "ApcScene", "parse_cam_info", "find_scenes", "decode_depth", "encode_depth", "read_depth",
    "mask_path", "object_masks", "visibility_index", "THRESHOLD_PATTERN", "read_threshold",
]

log = logging.getLogger("objm.datasets.apc")

#: The 39 APC 2016 objects, exactly as ``cam.info.txt`` names them, in ``objectNames.mat``
#: order: ``segm`` pixel ``6 * (i + 1)`` is ``APC_OBJECTS[i]``.
APC_OBJECTS: tuple[str, ...] = (
    "barkely_hide_bones", "cherokee_easy_tee_shirt", "clorox_utility_brush", "cloud_b_plush_bear",
    "command_hooks", "cool_shot_glue_sticks", "crayola_24_ct", "creativity_chenille_stems",
    "dasani_water_bottle", "dove_beauty_bar", "dr_browns_bottle_brush", "easter_turtle_sippy_cup",
    "elmers_washable_no_run_school_glue", "expo_dry_erase_board_eraser", "fiskars_scissors_red",
    "fitness_gear_3lb_dumbbell", "folgers_classic_roast_coffee", "hanes_tube_socks", "i_am_a_bunny_book",
    "jane_eyre_dvd", "kleenex_paper_towels", "kleenex_tissue_box", "kyjen_squeakin_eggs_plush_puppies",
    "laugh_out_loud_joke_book", "oral_b_toothbrush_green", "oral_b_toothbrush_red", "peva_shower_curtain_liner",
    "platinum_pets_dog_bowl", "rawlings_baseball", "rolodex_jumbo_pencil_cup", "safety_first_outlet_plugs",
    "scotch_bubble_mailer", "scotch_duct_tape", "soft_white_lightbulb", "staples_index_cards",
    "ticonderoga_12_pencils", "up_glucose_bottle", "womens_knit_gloves", "woods_extension_cord",
)
#: ``segm`` pixel value = SEGM_SCALE × (1-based object id).
SEGM_SCALE = 6
DEFAULT_MASK_PATTERN = "segm/frame-{frame:06d}.segm.png"
COLOR_PATTERN = "frame-{frame:06d}.color.png"
DEPTH_PATTERN = "frame-{frame:06d}.depth.png"
#: Where the toolbox keeps each object's segmentation threshold (``runEval.m``), below the scene.
THRESHOLD_PATTERN = "masks/{object}.thresh.txt"
ENVIRONMENTS = ("shelf", "tote")
LOCATIONS = ("office", "warehouse")
#: Bump when the visibility index's content changes (its on-disk cache is then rebuilt).
INDEX_VERSION = 1

_POSE_TITLE = re.compile(r"camera pose\)?\s+for\s+frame-(\d+)", re.IGNORECASE)
_FRAME_FILE = re.compile(r"^frame-(\d+)\.color\.png$")
# Folders below ROOT that hold no benchmark scenes, though some have a cam.info.txt.
_NOT_SCENES = {"empty", "calibration"}


@dataclass(frozen=True)
class CamInfo:
    """The content of one ``cam.info.txt``.

    Attributes:
        environment: ``"shelf"`` or ``"tote"``.
        bin_id: the shelf bin (``"A"`` … ``"L"``), ``None`` for the tote.
        objects: object names as listed (a repeated name is several instances).
        poses: frame index → 4×4 camera-to-world matrix.
    """

    environment: str
    bin_id: str | None
    objects: tuple[str, ...]
    poses: dict[int, np.ndarray]


@dataclass(frozen=True)
class ApcScene:
    """One benchmark scene folder.

    Attributes:
        id: its path below the root (``office/test/shelf/scene-0001``).
        path: the folder.
        environment: ``"shelf"`` or ``"tote"``.
        location: ``"office"``, ``"warehouse"`` or ``None`` where the path names neither.
        bin_id: shelf bin, ``None`` for the tote.
        objects: the distinct objects listed (in listed order; only the dataset's classes).
        frames: the frame indices.
        centres: ``len(frames)×3`` camera centres (metres), ``None`` without poses.
        axes: ``len(frames)×3`` unit optical axes, ``None`` without poses.
    """

    id: str
    path: Path
    environment: str
    location: str | None
    bin_id: str | None
    objects: tuple[str, ...]
    frames: tuple[int, ...]
    centres: np.ndarray | None
    axes: np.ndarray | None


def _parse_objects(value: str, path: Path, line: int) -> tuple[str, ...]:
    try:
        names = json.loads(value)
    except json.JSONDecodeError:
        # loadScene.m splits on '"' and keeps every second part; do the same.
        names = value.split('"')[1::2] if '"' in value else None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DataError(f"{path}:{line}: cannot read the object list {value.strip()[:60]!r}; "
                        'expected # Objects: ["name","name",...]')
    return tuple(n.strip() for n in names)


def parse_cam_info(path: str | os.PathLike) -> CamInfo:
    """Read one scene's ``cam.info.txt``.

    Args:
        path: the file.

    Returns:
        The :class:`CamInfo`.

    Raises:
        DataError: if the file cannot be read or is malformed (one line naming file and line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DataError(f"cannot read {path}: {exc.strerror or exc}") from exc
    env = bin_id = objects = None
    sections: list[tuple[str, int, list[list[float]]]] = []
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            key, sep, value = body.partition(":")
            key = key.strip().lower()
            if sep and key == "environment":
                env = value.strip().lower()
            elif sep and key == "bin id":
                bin_id = value.strip() or None
            elif sep and key == "objects":
                objects = _parse_objects(value, path, n)
            else:
                sections.append((body, n, []))
            continue
        try:
            row = [float(v) for v in s.replace(",", " ").split()]
        except ValueError:
            raise DataError(f"{path}:{n}: cannot read {s[:40]!r} as numbers of a matrix") from None
        if not sections:
            raise DataError(f"{path}:{n}: matrix numbers before any '# …' header")
        sections[-1][2].append(row)
    if env not in ENVIRONMENTS:
        found = "no '# Environment:' line" if env is None else f"environment {env!r}"
        raise DataError(f"{path}: {found}; expected '# Environment: shelf' or '# Environment: tote'")
    if objects is None:
        raise DataError(f'{path}: no \'# Objects: ["name",...]\' line')
    poses: dict[int, np.ndarray] = {}
    for title, n, rows in sections:
        m = _POSE_TITLE.search(title)
        if m is None:
            continue
        if len(rows) != 4 or any(len(r) != 4 for r in rows):
            raise DataError(f"{path}:{n}: the camera pose of frame-{m.group(1)} must be 4 rows of 4 numbers")
        poses[int(m.group(1))] = np.array(rows, dtype=np.float64)
    if bin_id is not None and (env == "tote" or bin_id.upper() in ("N/A", "NA")):
        bin_id = None
    return CamInfo(environment=env, bin_id=bin_id, objects=objects, poses=poses)


def find_scenes(root: str | os.PathLike, classes: tuple[str, ...] | list[str] = APC_OBJECTS) -> list[ApcScene]:
    """Every benchmark scene below ``root``, sorted by name.

    A scene is a folder with a ``cam.info.txt``, outside ``empty/`` and ``calibration/``
    folders, listing at least one of ``classes``.

    Args:
        root: the extracted benchmark (any folder above the scene folders).
        classes: the objects to keep; other (valid APC) objects are left out of the scenes.

    Returns:
        The scenes, sorted by their folder below ``root``.

    Raises:
        DataError: a malformed ``cam.info.txt`` or an object name that is not an APC
            object, naming the file and the name.
    """
    root = Path(root)
    keep = set(classes)
    scenes = []
    for info_path in sorted(root.rglob("cam.info.txt")):
        folder = info_path.parent
        rel = folder.relative_to(root)
        if _NOT_SCENES & set(rel.parts):
            continue
        info = parse_cam_info(info_path)
        for name in info.objects:
            if name not in APC_OBJECTS:
                raise DataError(f"{info_path}: unknown APC object {name!r}{did_you_mean(name, APC_OBJECTS)}; "
                                "the 39 names are the `classes` of conf/dataset/apc.yaml")
        objects = tuple(dict.fromkeys(o for o in info.objects if o in keep))
        if not objects:
            continue
        if info.poses:
            frames = tuple(sorted(info.poses))
            poses = np.stack([info.poses[f] for f in frames])
            centres = poses[:, :3, 3].copy()
            axes = poses[:, :3, 2] / np.maximum(np.linalg.norm(poses[:, :3, 2], axis=1, keepdims=True), 1e-12)
        else:  # no poses: the frames are the colour images present
            frames = tuple(sorted(int(m.group(1)) for p in folder.iterdir()
                                  if (m := _FRAME_FILE.match(p.name))))
            centres = axes = None
        if not frames:
            continue
        location = next((p for p in rel.parts if p in LOCATIONS), None)
        # The toolbox's scene name starts at the location ("office/test/shelf/scene-0001"),
        # whichever folder above it is the root (the archive may add "benchmark/").
        parts = rel.parts[rel.parts.index(location):] if location else rel.parts
        scenes.append(ApcScene(id="/".join(parts), path=folder, environment=info.environment, location=location,
                               bin_id=info.bin_id, objects=objects, frames=frames, centres=centres, axes=axes))
    return scenes


def decode_depth(raw: np.ndarray) -> np.ndarray:
    """Depth in metres from a stored depth PNG's values (``readDepth.m``).

    Args:
        raw: H×W uint16 as stored (0.1 mm units, circularly shifted left by 3 bits).

    Returns:
        H×W float32 metres (0 = no depth).
    """
    d = np.asarray(raw).astype(np.uint16)
    return (((d << np.uint16(13)) | (d >> np.uint16(3))).astype(np.float32) / np.float32(10000.0))


def encode_depth(metres: np.ndarray) -> np.ndarray:
    """The stored depth PNG values of a depth map (``writeDepth.m``).

    Args:
        metres: H×W depth in metres (up to 6.5535 m).

    Returns:
        H×W uint16 to write as a 16-bit PNG.
    """
    d = np.clip(np.round(np.asarray(metres, dtype=np.float64) * 10000.0), 0, 65535).astype(np.uint16)
    return (d << np.uint16(3)) | (d >> np.uint16(13))


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Read a ``frame-NNNNNN.depth.png`` as float32 metres.

    Raises:
        ImageFileError: if the file is missing or not a 16-bit single-channel PNG.
    """
    raw = read_raw(path)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise ImageFileError(f"{path}: expected a 16-bit single-channel depth PNG, got {raw.dtype} {raw.shape}", path)
    return decode_depth(raw)


# The mask readers live in objm_datasets.apc.masks (which imports this module); they stay
# importable from here, resolved on first use so that either module may be imported first.
_MASK_NAMES = frozenset({"mask_path", "object_masks", "visibility_index", "read_threshold"})


def __getattr__(name: str) -> object:
    """``mask_path``, ``object_masks``, ``visibility_index``, ``read_threshold`` from :mod:`objm_datasets.apc.masks`."""
    if name in _MASK_NAMES:
        from objm_datasets.apc import masks

        return getattr(masks, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
