"""An episode's pictures: goal | initial | final, the matches, and the rollout video.

* :func:`save_overview` — the goal, initial and final overhead images side by side; on the
  final one each object's goal is marked (:func:`goal_marks`: projected with the camera
  the image was taken with), joined to where the object ended, with its error in cm,
  green within the success distance, red beyond.
* :func:`save_matches` — goal crops above current crops, a line per match.
* :func:`save_rollout` — the rollout as a GIF or MP4, each frame captioned
  (:func:`rollout_captions`, :func:`overlay_caption`) with its physics step, the arm's
  stage (approach, descend, grasp, lift, carry, lower, release, retreat, home) and the
  object being moved.

With ``random_weights=True`` (the matcher used random weights) every picture carries the
red "random weights" label (:func:`objm.reports.figures.mark_random_weights`; on video
frames a red tag in the top-right corner). Figures are drawn on matplotlib's Agg canvas
without pyplot and written atomically (:mod:`objm.reports.figures`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from objm.reports.figures import CORRECT, UNCOUNTED, WRONG, mark_random_weights, new_figure, save_png
from objm.types import Crop

__all__ = ["save_overview", "bin_outline", "save_matches", "save_rollout", "GoalMark", "goal_marks",
           "rollout_captions", "overlay_caption", "RANDOM_TAG"]

#: The tag on every video frame of a run with random weights.
RANDOM_TAG = "RANDOM WEIGHTS"


def _mark(fig: Any, random_weights: bool) -> None:
    if random_weights:
        mark_random_weights(fig)


@dataclass(frozen=True)
class GoalMark:
    """One object's goal on an image.

    Attributes:
        label: the object's class.
        goal_uv: its goal centre in the image, ``(u, v)`` pixels (u the column, v the row).
        final_uv: its centre where it ended, in the same image.
        error_cm: the distance between the two in the table plane (centimetres).
        success: within the success distance.
    """

    label: str
    goal_uv: tuple[float, float]
    final_uv: tuple[float, float]
    error_cm: float
    success: bool


def goal_marks(camera: Any, goal_centres: Any, final_centres: Any, labels: Sequence[str],
               errors_cm: Sequence[float], success: Sequence[bool]) -> list[GoalMark]:
    """Each object's goal and final centre projected into ``camera``'s image.

    Args:
        camera: the :class:`~objm_robots.world.Camera` the image was rendered with (its ``project``).
        goal_centres: ``(n, 3)`` world goal centres (metres), object order.
        final_centres: ``(n, 3)`` world centres where the objects ended.
        labels: per object, its class.
        errors_cm: per object, its error (the episode record's ``error_cm``).
        success: per object, whether it is in place.

    Returns:
        One :class:`GoalMark` per object in front of the camera (behind it: none).
    """
    goals = np.asarray(goal_centres, dtype=float).reshape(-1, 3)
    finals = np.asarray(final_centres, dtype=float).reshape(-1, 3)
    if not len(goals):
        return []
    g_uv, g_z = camera.project(goals)
    f_uv, f_z = camera.project(finals)
    return [GoalMark(str(labels[k]), (float(g_uv[k, 0]), float(g_uv[k, 1])), (float(f_uv[k, 0]), float(f_uv[k, 1])),
                     float(errors_cm[k]), bool(success[k]))
            for k in range(len(goals)) if g_z[k] > 0 and f_z[k] > 0]


def _draw_goal_marks(ax: Any, marks: Sequence[GoalMark], size: tuple[int, int]) -> None:
    width, height = size
    for k, m in enumerate(marks):
        colour = CORRECT if m.success else WRONG
        (gu, gv), (fu, fv) = m.goal_uv, m.final_uv
        ax.scatter([fu], [fv], s=14, color=colour, zorder=3)
        if m.error_cm >= 1.0:  # an arrow from where it ended to its goal (shorter ones would be all head)
            ax.annotate("", xy=(gu, gv), xytext=(fu, fv), zorder=3,
                        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.5, "shrinkA": 0, "shrinkB": 6})
        ax.scatter([gu], [gv], s=110, marker="o", facecolors="none", edgecolors="white", linewidths=3.2, zorder=3)
        ax.scatter([gu], [gv], s=110, marker="o", facecolors="none", edgecolors=colour, linewidths=1.8, zorder=4)
        ax.scatter([gu], [gv], s=40, marker="+", color=colour, linewidths=1.5, zorder=4)
        right = gu < width * 0.75  # the label stays inside the image
        below = gv < 24 or (k % 2 == 1 and gv < height - 24)
        ax.annotate(f"{m.label} {m.error_cm:.1f} cm", (gu, gv), textcoords="offset points",
                    xytext=(9 if right else -9, -11 if below else 9), ha="left" if right else "right",
                    va="top" if below else "bottom", fontsize=7, color=colour, fontweight="bold",
                    bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
                    zorder=5)


def bin_outline(camera: Any, centre: Sequence[float], size: Sequence[float], top_z: float) -> list[tuple[float, float]]:
    """The bin's rectangle on the table top projected into ``camera``'s image: its four corners
    ``(u, v)`` in pixels, in order round the rectangle (empty where a corner is behind the camera)."""
    (cx, cy), (sx, sy) = centre, size
    corners = np.array([[cx - sx / 2, cy - sy / 2, top_z], [cx + sx / 2, cy - sy / 2, top_z],
                        [cx + sx / 2, cy + sy / 2, top_z], [cx - sx / 2, cy + sy / 2, top_z]], dtype=float)
    uv, z = camera.project(corners)
    if not np.all(np.asarray(z) > 0):
        return []
    return [(float(u), float(v)) for u, v in np.asarray(uv, dtype=float)]


def _draw_bin(ax: Any, outline: Sequence[tuple[float, float]]) -> None:
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(outline, closed=True, fill=False, linestyle="--", linewidth=1.4, edgecolor="#1f77b4",
                         zorder=4))
    u, v = min(p[0] for p in outline), min(p[1] for p in outline)
    ax.annotate("bin", (u, v), textcoords="offset points", xytext=(3, -3), ha="left", va="top", fontsize=7,
                color="#1f77b4", fontweight="bold", zorder=5)  # inside its top-left corner


def save_overview(path: str | os.PathLike, goal: np.ndarray, initial: np.ndarray, final: np.ndarray,
                  title: str = "", *, marks: Sequence[GoalMark] | None = None, success_cm: float | None = None,
                  random_weights: bool = False, bin_uv: Sequence[tuple[float, float]] | None = None) -> Path:
    """Goal, initial and final overhead images side by side; the goals marked on the final one.

    Args:
        path: the PNG to write.
        goal: goal image (H×W×3 uint8).
        initial: the current scene before the robot moved.
        final: the scene after the rollout.
        title: a line above the panels (e.g. the episode's outcome).
        marks: each object's goal and error on the final image (:func:`goal_marks`); None: no marks.
        success_cm: the success distance, named in the final panel's title.
        random_weights: the matcher used random weights: mark the picture so.
        bin_uv: the bin distractors are cleared to (``task.clear_distractors``), as :func:`bin_outline`
            projects it; drawn dashed on the initial and final panels. None: no bin.

    Returns:
        The path written.
    """
    fig = new_figure(15.0, 4.6)
    axes = fig.subplots(1, 3)
    for ax, img, name in zip(axes, (goal, initial, final), ("goal", "initial", "final")):
        ax.imshow(img)
        ax.set_title(name, fontsize=10)
        ax.axis("off")
        if bin_uv and name != "goal":
            h, w = np.asarray(img).shape[:2]
            _draw_bin(ax, bin_uv)
            ax.set_xlim(-0.5, w - 0.5)
            ax.set_ylim(h - 0.5, -0.5)
    if marks:
        h, w = np.asarray(final).shape[:2]
        _draw_goal_marks(axes[2], marks, (w, h))
        axes[2].set_xlim(-0.5, w - 0.5)
        axes[2].set_ylim(h - 0.5, -0.5)
        within = f" within {success_cm:g} cm" if success_cm is not None else " in place"
        axes[2].set_title(f"final: ○ each goal, an arrow from where the object ended, its error in cm\n"
                          f"(green{within}, red beyond)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _mark(fig, random_weights)
    return save_png(fig, path)


def save_matches(path: str | os.PathLike, target: Sequence[Crop], source: Sequence[Crop], assignment: Sequence[int],
                 correct: Sequence[bool | None], *, random_weights: bool = False) -> Path:
    """Goal (target) crops above current (source) crops, a line per match.

    Lines are green for correct matches, red for wrong ones and grey where the target
    had no valid partner (a spurious segment, or an object absent from the scene).

    Args:
        path: the PNG to write.
        target: goal crops (top row).
        source: current crops (bottom row).
        assignment: per target, the source index or -1.
        correct: per target, True / False / None.
        random_weights: the matcher used random weights: mark the picture so.

    Returns:
        The path written.
    """
    from matplotlib.patches import ConnectionPatch

    cols = max(len(target), len(source), 1)
    fig = new_figure(1.6 * cols + 0.4, 3.8)
    axes = fig.subplots(2, cols, squeeze=False)
    for row, crops, name in ((0, target, "goal"), (1, source, "current")):
        for c in range(cols):
            ax = axes[row][c]
            ax.axis("off")
            if c < len(crops):
                ax.imshow(crops[c].image)
                ax.set_title(f"{name} {c}\n{crops[c].label or '?'}", fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.93), h_pad=2.5)  # room between the rows for the match lines
    fig.suptitle("matches: green = correct, red = wrong, grey = no valid partner", fontsize=9)
    for k, s in enumerate(assignment):
        if s < 0 or k >= len(target) or s >= len(source):
            continue
        ok = correct[k] if k < len(correct) else None
        colour = CORRECT if ok else (WRONG if ok is False else UNCOUNTED)
        top, bottom = axes[0][k], axes[1][s]
        th = target[k].image.shape[0]
        tw, sw = target[k].image.shape[1], source[s].image.shape[1]
        fig.add_artist(ConnectionPatch(xyA=(tw / 2, th), coordsA=top.transData, xyB=(sw / 2, 0),
                                       coordsB=bottom.transData, color=colour, linewidth=2))
    _mark(fig, random_weights)
    return save_png(fig, path)


def rollout_captions(frame_steps: Sequence[int], frame_stages: Sequence[str], events: Sequence[dict[str, Any]],
                     source_labels: Sequence[str | None], target_labels: Sequence[str | None]) -> list[list[str]]:
    """Each video frame's caption lines: its step and the arm's stage, and the object being moved.

    Args:
        frame_steps: per frame, the physics step it shows.
        frame_stages: per frame, the arm's stage then (``approach``, ``grasp``, ``lift``…).
        events: the episode record's moves; a move covers the steps ``(steps[0], steps[1]]``,
            moves ``object`` (a source index) to ``goal`` (a target index, None: a buffer spot).
        source_labels: per source (current crop), its label (None: an unlabelled segment).
        target_labels: per target (goal crop), its label.

    Returns:
        Per frame, ``["step 1234 · lift", "moving: mug -> goal of mug"]`` (the second line only
        during a move).
    """
    def name(labels: Sequence[str | None], k: Any, what: str) -> str:
        ok = isinstance(k, int) and 0 <= k < len(labels)
        return (labels[k] if ok and labels[k] else None) or f"{what} {k}"

    moves = [e for e in events if isinstance(e.get("steps"), (list, tuple)) and len(e["steps"]) == 2]
    out = []
    for step, stage in zip(frame_steps, frame_stages):
        lines = [f"step {int(step)} · {stage}"]
        move = next((e for e in moves if e["steps"][0] < step <= e["steps"][1]), None)
        if move is not None:
            goal = move.get("goal")
            to = "a buffer spot" if goal is None else f"goal of {name(target_labels, goal, 'goal')}"
            lines.append(f"moving: {name(source_labels, move.get('object'), 'segment')} -> {to}")
        out.append(lines)
    return out


def _ascii(text: str) -> str:
    """OpenCV's fonts draw ASCII only."""
    return text.replace("·", "-").encode("ascii", "replace").decode("ascii")


def overlay_caption(frame: np.ndarray, lines: Sequence[str], *, random_weights: bool = False) -> np.ndarray:
    """A copy of ``frame`` with ``lines`` on a darkened band along its top (and the random-weights tag).

    Args:
        frame: H×W×3 uint8 RGB.
        lines: the caption lines (:func:`rollout_captions`); none: no band.
        random_weights: also a red :data:`RANDOM_TAG` in the top-right corner.

    Returns:
        The captioned frame (same size and dtype).
    """
    import cv2

    out = np.ascontiguousarray(np.array(frame, dtype=np.uint8, copy=True))
    h, w = out.shape[:2]
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = max(0.3, w / 640.0) * 0.5
    thick = 1 if w < 960 else 2
    (_, text_h), base = cv2.getTextSize("Ag", font, scale, thick)
    pad = max(2, text_h // 3)
    line_h = text_h + base + pad
    texts = [_ascii(t) for t in lines]
    joined = "   ".join(texts)
    tag_w = cv2.getTextSize(RANDOM_TAG, font, scale, thick)[0][0] + 4 * pad if random_weights else 0
    if texts and cv2.getTextSize(joined, font, scale, thick)[0][0] + 3 * pad + tag_w <= w:
        texts = [joined]  # one line when it fits: the band hides less of the scene
    if texts:
        band = min(h, pad + line_h * len(texts))
        out[:band] = (out[:band].astype(np.float32) * 0.35).astype(np.uint8)  # darkened, not hidden
        for k, text in enumerate(texts):
            y = pad + line_h * k + text_h + pad // 2  # the text's baseline
            cv2.putText(out, text, (pad + 2, y), font, scale, (255, 255, 255), thick, cv2.LINE_AA)
    if random_weights:
        (tw, th), _ = cv2.getTextSize(RANDOM_TAG, font, scale, thick)
        x0, y0 = max(0, w - tw - 3 * pad), pad // 2
        cv2.rectangle(out, (x0, y0), (w - pad, y0 + th + 2 * pad), (215, 48, 39), -1)
        cv2.putText(out, RANDOM_TAG, (x0 + pad, y0 + th + pad), font, scale, (255, 255, 255), thick, cv2.LINE_AA)
    return out


def save_rollout(path: str | os.PathLike, frames: Sequence[np.ndarray], fps: float = 10.0, *,
                 captions: Sequence[Sequence[str]] | None = None, random_weights: bool = False) -> Path | None:
    """The rollout as an animated GIF (``.gif``) or an MP4 video (``.mp4``).

    Args:
        path: the file to write; its suffix picks the format.
        frames: H×W×3 uint8 frames.
        fps: frames per second.
        captions: per frame, its caption lines (:func:`rollout_captions`), drawn on a band along
            its top (:func:`overlay_caption`); None: the frames as they are.
        random_weights: tag every frame "random weights".

    Returns:
        The path written, or ``None`` without frames.
    """
    if not frames:
        return None
    if captions is not None or random_weights:
        lines = list(captions or [])
        frames = [overlay_caption(f, lines[k] if k < len(lines) else [], random_weights=random_weights)
                  for k, f in enumerate(frames)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    if path.suffix.lower() == ".mp4":
        import cv2

        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for f in frames:
            writer.write(np.ascontiguousarray(f[:, :, ::-1]))
        writer.release()
    else:
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        # One shared palette keeps the GIF small and the colours steady between frames.
        palette = images[len(images) // 2].quantize(colors=128)
        quantised = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
        # optimize: each frame stores only the palette entries it uses (a third of the bytes at 640×480).
        quantised[0].save(tmp, format="GIF", save_all=True, append_images=quantised[1:],
                          duration=int(round(1000 / fps)), loop=0, optimize=True)
    os.replace(tmp, path)
    return path
