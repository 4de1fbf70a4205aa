"""A tiny benchmark in the `folder` dataset's documented format (goal/current pairs, masks, label images).

- :func:`write_scene`: one scene folder (rgb.png, depth.png, masks or instances.png, objects.yaml);
- :func:`build_folder`: two pairs (same-instance and cross-instance) and their ``pairs.yaml``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

H, W = 60, 80
COLOURS = {"mug_red": (200, 30, 30), "mug_green": (30, 190, 40), "bowl_blue": (30, 40, 210),
           "bowl_white": (235, 235, 235), "banana_1": (230, 210, 30)}
LABELS = {"mug_red": "mug", "mug_green": "mug", "bowl_blue": "bowl", "bowl_white": "bowl", "banana_1": "banana"}


def write_scene(root: Path, scene: str, objects: dict[str, str], *, label_image: bool = False,
                hidden: tuple[str, ...] = ()) -> Path:
    """One scene: object id -> instance; squares of 12×12 px, in object order along the image."""
    folder = root / "scenes" / scene
    folder.mkdir(parents=True)
    rgb = np.full((H, W, 3), 100, np.uint8)
    labels = np.zeros((H, W), np.uint8)
    entries = {}
    for j, (oid, inst) in enumerate(objects.items()):
        mask = np.zeros((H, W), bool)
        if oid not in hidden:
            x = 5 + 18 * j + (3 if scene.startswith("current") else 0)
            mask[20:32, x:x + 12] = True
        rgb[mask] = COLOURS[inst]
        key = int(oid) if label_image else oid
        entries[key] = {"label": LABELS[inst], "instance": inst}
        if label_image:
            labels[mask] = int(oid)
        else:
            (folder / "masks").mkdir(exist_ok=True)
            cv2.imwrite(str(folder / "masks" / f"{oid}.png"), mask.astype(np.uint8) * 255)
    if label_image:
        cv2.imwrite(str(folder / "instances.png"), labels)
    cv2.imwrite(str(folder / "rgb.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(folder / "depth.png"), np.full((H, W), 800, np.uint16))
    (folder / "objects.yaml").write_text(yaml.safe_dump(entries, sort_keys=False))
    return folder


def build_folder(root: Path) -> Path:
    """Two pairs under ``root``: current_01->goal_01 (match by instance), twins (match by label)."""
    # Same-instance: the goal and the current image show the same three objects.
    write_scene(root, "goal_01", {"mug_a": "mug_red", "bowl": "bowl_blue", "banana": "banana_1"})
    write_scene(root, "current_01", {"1": "banana_1", "2": "mug_red", "3": "bowl_blue"}, label_image=True)
    # Cross-instance: twins, same kind of object, different physical objects.
    write_scene(root, "twins_goal_01", {"mug": "mug_red", "bowl": "bowl_blue"})
    write_scene(root, "twins_current_01", {"mug": "mug_green", "bowl": "bowl_white", "banana": "banana_1"},
                hidden=("banana",))
    (root / "pairs.yaml").write_text(
        "# which image is the current scene (source) and which the goal (target)\n"
        "match_by: instance\n"
        "pairs:\n"
        "  - {source: current_01, target: goal_01}\n"
        "  - {source: twins_current_01, target: twins_goal_01, match_by: label}\n")
    return root
