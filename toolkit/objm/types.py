"""The public data contracts of objm (see DESIGN.md, "Contracts").

Third-party plugins are written against these names and shapes: extend them only
with optional fields at the end, never rename or reorder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Crop", "MatchingProblem", "ProblemFailure", "MATCH_BY"]

#: How a problem decides that a target and a source are the same object.
MATCH_BY = ("label", "instance")


@dataclass(frozen=True)
class Crop:
    """One object cut out of an image.

    Attributes:
        image: H×W×3 uint8 RGB, the object's bounding box (after padding).
        mask: H×W bool, the object's pixels inside that box.
        label: semantic class name where known (ground truth).
        instance: instance id where known (same-instance settings).
        key: stable, unique id, e.g. ``"lvis:ann/123456"``; the cache and trace key.
        box: where the crop was cut from its source image, ``(x0, y0, x1, y1)`` in that
            image's pixels, after padding, ``x1``/``y1`` exclusive: ``image`` is
            ``source[y0:y1, x0:x1]`` (with the crop's background fill). A square crop of an
            object longer than the image's shorter side may reach past the image (negative
            or beyond its size; those pixels are fill). None where unknown (a crop read
            from a file, a third-party segmenter's). Not part of the crop's identity: the
            embedding cache keys on ``key`` and the pixels only. Optional extension of the
            DESIGN contract.
    """

    image: np.ndarray
    mask: np.ndarray
    label: str | None
    instance: str | None
    key: str
    box: tuple[int, int, int, int] | None = None

    def __post_init__(self) -> None:
        if self.image.ndim != 3 or self.image.shape[2] != 3 or self.image.dtype != np.uint8:
            raise ValueError(
                f"crop {self.key!r}: image must be H×W×3 uint8 RGB, "
                f"got shape {self.image.shape} dtype {self.image.dtype}"
            )
        if self.mask.shape != self.image.shape[:2] or self.mask.dtype != np.bool_:
            raise ValueError(
                f"crop {self.key!r}: mask must be H×W bool matching the image "
                f"{self.image.shape[:2]}, got shape {self.mask.shape} dtype {self.mask.dtype}"
            )
        if self.box is not None:
            box = tuple(self.box)
            if len(box) != 4 or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in box):
                raise ValueError(f"crop {self.key!r}: box must be four integers (x0, y0, x1, y1), got {self.box!r}")
            x0, y0, x1, y1 = (int(v) for v in box)
            object.__setattr__(self, "box", (x0, y0, x1, y1))
            if (x1 - x0, y1 - y0) != (self.image.shape[1], self.image.shape[0]):
                raise ValueError(
                    f"crop {self.key!r}: box {self.box} (x0, y0, x1, y1) must span the image's "
                    f"{self.image.shape[1]}×{self.image.shape[0]} pixels"
                )

    @property
    def area(self) -> int:
        """Number of object pixels in the mask."""
        return int(self.mask.sum())


@dataclass(frozen=True)
class MatchingProblem:
    """One matching problem: which source crop is each target crop?

    Attributes:
        id: unique id of the problem within its dataset and seed.
        source: crops of the current scene.
        target: crops of the goal scene.
        labels: the K labels of the dataset (used by ``-K`` semantic matchers;
            ``-N`` uses the target's labels).
        match_by: ``"label"`` (cross-instance: any object of the same class is a
            correct partner) or ``"instance"`` (same-instance: only the same
            physical object is). Optional extension of the DESIGN contract.
        meta: JSON-serialisable facts about how the problem was drawn (images,
            scenes, views); written to ``problems.jsonl`` so a dataset's rules can be
            checked there. Optional extension of the DESIGN contract.
    """

    id: str
    source: list[Crop]
    target: list[Crop]
    labels: list[str]
    match_by: str = field(default="label")
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.match_by not in MATCH_BY:
            raise ValueError(f"problem {self.id!r}: match_by must be one of {MATCH_BY}, got {self.match_by!r}")

    def identity(self, crop: Crop) -> str | None:
        """The value that decides whether two crops of this problem match."""
        return crop.instance if self.match_by == "instance" else crop.label


@dataclass(frozen=True)
class ProblemFailure:
    """What a dataset yields instead of a problem it could not build (e.g. an unreadable image).

    The pipeline records it in ``failures.jsonl``, goes on, and reports the count; it
    aborts when failures exceed the run's ``max_failure_rate``. A failed problem is not
    in ``problems.jsonl``, so a resumed run tries it again.

    Attributes:
        id: the problem's id.
        reason: one line saying what went wrong.
        path: the file at fault, where there is one.
    """

    id: str
    reason: str
    path: str | None = None
