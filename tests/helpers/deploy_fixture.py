"""A rendered sim pair exported as the folder dataset's layout, for `objm match` / `objm serve` tests.

:func:`export_sim_pair` renders problem ``index`` of the ``sim`` dataset and writes its two
images as ``ROOT/scenes/goal`` (the target) and ``ROOT/scenes/current`` (the source): ``rgb.png``,
``depth.png`` (16-bit millimetres), ``masks/obj<j>.png`` for every object in view,
``objects.yaml``, plus ``ROOT/pairs.yaml`` (one pair) and ``ROOT/camera.yaml`` (the render's
intrinsics), so the same pair runs as ``objm run dataset=folder dataset.root=ROOT`` and as
``objm match ROOT/scenes/goal/rgb.png ROOT/scenes/current/rgb.png --goal-masks … --current-masks …``.
:func:`export_robot_demo` writes the files the README's "On a real robot" examples use, and
:func:`readme_robot_blocks` gives those examples (code blocks with what they print).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml


def _write_side(folder: Path, view) -> list[str]:
    (folder / "masks").mkdir(parents=True)
    cv2.imwrite(str(folder / "rgb.png"), view.rgb[:, :, ::-1])
    depth_mm = np.clip(np.round(view.depth * 1000.0), 0, 65535).astype(np.uint16)
    cv2.imwrite(str(folder / "depth.png"), depth_mm)
    objects, names = {}, []
    for j, (inst, label) in enumerate(zip(view.instances, view.labels)):
        mask = view.seg == j
        if not mask.any():
            continue  # out of view: not an object of this image
        name = f"obj{j}"
        cv2.imwrite(str(folder / "masks" / f"{name}.png"), mask.astype(np.uint8) * 255)
        objects[name] = {"label": label, "instance": inst}
        names.append(name)
    (folder / "objects.yaml").write_text(yaml.safe_dump(objects, sort_keys=False))
    return names


def export_sim_pair(root: Path, *, index: int = 0, seed: int = 0, setting: str = "same_instance",
                    difficulty: str = "hard", n_way: int = 4, image_size: tuple[int, int] = (240, 180)) -> dict:
    """Render sim problem ``index`` and write it under ``root`` (see the module docstring).

    Returns:
        ``root``, the two scene folders (``goal``, ``current``), the object names of each side,
        the sim views (``goal_view``, ``current_view``) and the dataset's labels.
    """
    from objm_datasets.sim import SimDataset

    ds = SimDataset(n_way=n_way, n_problems=index + 1, image_size=tuple(image_size), setting=setting,
                    difficulty=difficulty)
    source, target = ds.views(index, seed)
    ds.close()
    goal, current = root / "scenes" / "goal", root / "scenes" / "current"
    goal_names, current_names = _write_side(goal, target), _write_side(current, source)
    match_by = "instance" if setting == "same_instance" else "label"
    (root / "pairs.yaml").write_text(f"match_by: {match_by}\npairs:\n  - {{source: current, target: goal}}\n")
    k = target.camera.K
    (root / "camera.yaml").write_text(yaml.safe_dump({"fx": float(k[0, 0]), "fy": float(k[1, 1]),
                                                      "cx": float(k[0, 2]), "cy": float(k[1, 2]),
                                                      "depth_scale": 0.001, "far": float(target.camera.far)}))
    labels = sorted(set(target.labels) | set(source.labels))
    return {"root": root, "goal": goal, "current": current, "goal_names": goal_names,
            "current_names": current_names, "goal_view": target, "current_view": source, "labels": labels}


def export_robot_demo(folder: Path) -> Path:
    """The README's "On a real robot" files: sim problem 1 (same-instance, 5 objects, 320×240) as
    ``goal.png``, ``goal_masks/<label>.png``, ``current.png``, ``current_instances.png`` (ids 1…5),
    ``goal_depth.png``, ``current_depth.png`` and ``camera.yaml`` in ``folder``."""
    import shutil

    pair = export_sim_pair(folder / "_sim", index=1, n_way=5, image_size=(320, 240))
    for side in ("goal", "current"):
        shutil.copy(pair[side] / "rgb.png", folder / f"{side}.png")
        shutil.copy(pair[side] / "depth.png", folder / f"{side}_depth.png")
    shutil.copy(pair["root"] / "camera.yaml", folder / "camera.yaml")
    (folder / "goal_masks").mkdir()
    for name, obj in yaml.safe_load((pair["goal"] / "objects.yaml").read_text()).items():
        shutil.copy(pair["goal"] / "masks" / f"{name}.png", folder / "goal_masks" / f"{obj['label']}.png")
    label = np.zeros(pair["current_view"].seg.shape, np.uint8)
    for k, name in enumerate(pair["current_names"], 1):
        label[cv2.imread(str(pair["current"] / "masks" / f"{name}.png"), cv2.IMREAD_UNCHANGED) > 0] = k
    cv2.imwrite(str(folder / "current_instances.png"), label)
    shutil.rmtree(folder / "_sim")
    return folder


def readme_robot_blocks(readme: str) -> list[tuple[str, str]]:
    """The README's "On a real robot" section as ``(language, text)`` code blocks, in order."""
    import re

    section = readme.split("\n## On a real robot\n", 1)[1].split("\n## ", 1)[0]
    return [(m.group(1), m.group(2)) for m in re.finditer(r"```(\w*)\n(.*?)```", section, re.S)]
