"""``sim``: the embedded default dataset — table-top scenes rendered with PyBullet.

Each problem samples ``n_way`` distinct classes of the object catalogue
(:mod:`objm_robots.world.catalogue`), stands one instance of each on a table at random
non-overlapping upright poses, renders a source image and a target image with
pybullet's TinyRenderer, and cuts crops out of both with the segmentation buffer's
ground-truth masks.

- ``setting`` decides the instances: ``same_instance`` shows the same objects in both
  images (``match_by="instance"``); ``cross_instance`` shows each class by one instance
  in the source and by its twin in the target (``match_by="label"``).
- ``distractors`` and ``missing`` unbalance the problems (default 0 and 0: one-to-one, the
  paper's): ``distractors=k`` stands k more objects in the source only, of classes no target
  has; ``missing=k`` leaves k targets' partners out of the source (their slots stay empty);
  each may be ``[low, high]``, drawn per problem. They are recorded in each problem's ``meta``
  (:meth:`SimPlanner.unbalance`); with both 0 every problem is exactly what it was before.
- ``difficulty`` decides what else changes, each level adding one change to the one
  before: ``easy`` — same scene, cameras ``view_change`` (20°) apart; ``medium`` — same
  scene, opposite views (180° ± 10°); ``hard`` — the objects rearranged (new positions
  and yaws) on the same table, seen from the opposite side at any elevation;
  ``hardest`` — as hard, and a different table texture/colour, background and lighting.
  Problem ``i`` shows the same objects at every difficulty, and the levels' scenes are
  paired (hard and hardest differ only in the target's look), so they compare fairly.

Problem ``i`` depends only on (seed, i, setting, difficulty, n_way, catalogue, camera
settings), never on which problems were generated before, so runs can be resumed and
sharded. Renders are cached on disk (``cache_dir("sim", "renders")``), keyed by a hash
of everything that determines the image, so a second pass renders nothing; and so are the
built problems (``cache_dir("sim", "problems")``: each problem's crops, keys and ground
truth, :mod:`objm_datasets.sim_problem_cache`), keyed by a hash of everything that decides
problem ``i`` (:meth:`SimDataset.problem_key`), so a second pass neither plans, reads
renders nor cuts crops: it reads ~60 KB a problem. A problem entry is served only while the
render entries it was cut from are the same files; otherwise the problem is built again from
them (and a damaged render is rendered again).

The planning half (objects, layouts, cameras, looks: :meth:`SimDataset.plan`) lives in
:mod:`objm_datasets.sim_scenes`; this module renders and crops.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Iterable, Iterator, Sequence

import numpy as np

from objm.method.cropping import check_crop_options, crop_from_mask
from objm.errors import ConfigError
from objm.runs import progress
from objm.types import Crop, MatchingProblem
from objm_robots.world import Camera, Catalogue, World, load_catalogue
from objm_robots.world.cache import RENDER_VERSION, RenderCache, render_key
from objm_datasets._unbalanced import count_range, unbalanced_meta
from objm_datasets.sim_problem_cache import ProblemCache, RenderStamp, library_versions, source_digest
from objm_datasets.sim_scenes import DIFFICULTIES, PROBLEM_VERSION, SETTINGS, SideSpec, SimPlanner  # noqa: F401 (re-exported)

__all__ = ["SimDataset", "SimView", "SideSpec", "RenderStats", "STATS", "SETTINGS", "DIFFICULTIES", "RENDER_VERSION"]


#: Constructor arguments that do not decide what problem ``i`` holds; every other one is part of
#: :meth:`SimDataset.problem_key` (``catalogue`` by its fingerprint).
_NOT_IN_PROBLEM_KEY = ("self", "n_problems", "cache", "device", "catalogue")

#: The modules whose code decides a problem's content (plan, render key, crops); their source is
#: part of the problem key, so editing any of them gives new keys (the dataset's own module is added).
_PROBLEM_MODULES = (
    "objm_datasets.sim", "objm_datasets.sim_scenes", "objm_datasets._unbalanced", "objm_datasets.sim_problem_cache",
    "objm_robots.world.scene", "objm_robots.world.world", "objm_robots.world.camera",
    "objm_robots.world.appearance", "objm_robots.world.catalogue", "objm_robots.world.render",
    "objm_robots.world.cache", "objm.method.cropping",
)

#: Bump when the problem cache's key or entries change meaning (old entries are then not found).
PROBLEM_CACHE_VERSION = 1


@dataclass
class RenderStats:
    """Counts of images rendered and read from the cache (process-wide in :data:`STATS`).

    A problem read from the problem cache counts its two scenes as cache hits.
    """

    renders: int = 0
    cache_hits: int = 0


#: Process-wide render counters (every :class:`SimDataset` adds to them).
STATS = RenderStats()


@dataclass(frozen=True)
class SimView:
    """One rendered side of a problem, with its ground truth.

    Attributes:
        rgb: H×W×3 uint8 image.
        depth: H×W float32 depth in metres along the optical axis.
        seg: H×W int16 object index (position in ``instances``), -1 for table and background.
        camera: the camera (``camera.K``, ``camera.world_to_camera``, ``camera.pixel_to_world``).
        instances: catalogue instance ids, in object-index order.
        labels: class names, in object-index order.
        key: the render's cache key (sha256 hex).
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    camera: Camera
    instances: list[str]
    labels: list[str]
    key: str


class SimDataset(SimPlanner):
    """Simulated table-top matching problems (see the module docstring).

    Args:
        setting: ``same_instance`` or ``cross_instance``.
        difficulty: ``easy``, ``medium``, ``hard`` or ``hardest``.
        n_way: classes (objects) per problem, at most the catalogue's number of classes.
        n_problems: problems that :meth:`problems` yields.
        image_size: (width, height) of the rendered images in pixels.
        catalogue: path of a user catalogue YAML that extends the built-in one, or ``None``.
        padding: crop padding, a fraction of the object box's longer side.
        background: ``"keep"`` or an RGB triple filling non-object crop pixels.
        square: pad each crop box to a square (:func:`objm.method.cropping.crop_from_mask`).
        min_area: objects with fewer visible pixels are left out of that side.
        cache: read and write rendered images, and built problems (their crops), in the on-disk cache.
        camera_distance: camera distance from the table centre (metres).
        fov: vertical field of view (degrees).
        elevation: (low, high) camera elevation range in degrees.
        view_change: azimuth difference in degrees between the views of ``easy`` problems.
        shadows: render shadows (about twice the render time).
        device: ignored (rendering runs on the CPU); accepted because pipelines pass it.
        distractors: source-only objects per problem, an integer or ``[low, high]`` drawn per
            problem (0: none, the paper's).
        missing: targets per problem whose partner is left out of the source, likewise.
    """

    def __init__(
        self,
        setting: str = "same_instance",
        difficulty: str = "easy",
        n_way: int = 8,
        n_problems: int = 200,
        image_size: Sequence[int] = (320, 240),
        catalogue: str | os.PathLike | None = None,
        padding: float = 0.1,
        background: str | Sequence[int] = "keep",
        square: bool = False,
        min_area: int = 64,
        cache: bool = True,
        camera_distance: float = 0.8,
        fov: float = 50.0,
        elevation: Sequence[float] = (40.0, 60.0),
        view_change: float = 20.0,
        shadows: bool = True,
        device: str | None = None,
        distractors: int | Sequence[int] = 0,
        missing: int | Sequence[int] = 0,
    ) -> None:
        if setting not in SETTINGS:
            raise ConfigError(f"setting={setting!r} is not valid for dataset 'sim'; use one of: {', '.join(SETTINGS)}")
        if difficulty not in DIFFICULTIES:
            raise ConfigError(
                f"difficulty={difficulty!r} is not valid for dataset 'sim'; use one of: {', '.join(DIFFICULTIES)}"
            )
        self.setting, self.difficulty = setting, difficulty
        self.catalogue: Catalogue = load_catalogue(catalogue)
        k = len(self.catalogue)
        if not isinstance(n_way, int) or isinstance(n_way, bool) or n_way < 1:
            raise ConfigError(f"n_way={n_way!r} must be a positive integer; use 1 <= n_way <= {k}")
        if n_way > k:
            raise ConfigError(f"n_way={n_way} but dataset 'sim' has {k} classes; use n_way<={k}")
        if setting == "cross_instance":
            single = [c.name for c in self.catalogue.classes if len(c.instances) < 2]
            if single:
                raise ConfigError(
                    f"setting='cross_instance' needs two instances (twins) of every class, but {single} have one; "
                    "add an instance to each in the catalogue, or use setting=same_instance"
                )
        if not isinstance(n_problems, int) or isinstance(n_problems, bool) or n_problems < 0:
            raise ConfigError(f"n_problems={n_problems!r} must be an integer >= 0")
        self.distractors = count_range("distractors", distractors, dataset="sim")
        self.missing = count_range("missing", missing, dataset="sim")
        if n_way + self.distractors[1] > k:
            raise ConfigError(f"n_way={n_way} with distractors up to {self.distractors[1]} needs "
                              f"{n_way + self.distractors[1]} classes, but dataset 'sim' has {k}; "
                              f"use n_way + distractors <= {k}")
        if self.missing[1] > n_way:
            raise ConfigError(f"missing={self.missing[1]} but a problem has only n_way={n_way} targets; "
                              f"use missing <= {n_way}")
        size = list(image_size) if isinstance(image_size, Iterable) and not isinstance(image_size, str) else []
        if len(size) != 2 or not all(isinstance(v, int) and v >= 16 for v in size):
            raise ConfigError(f"image_size={image_size!r} must be [width, height], two integers >= 16, e.g. [320, 240]")
        el = list(elevation) if isinstance(elevation, Iterable) else []
        if len(el) != 2 or not 0 < float(el[0]) <= float(el[1]) < 90:
            raise ConfigError(f"elevation={elevation!r} must be [low, high] degrees with 0 < low <= high < 90")
        for name, value, low in (("camera_distance", camera_distance, 1e-3),
                                 ("fov", fov, 1.0), ("view_change", view_change, 0.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < low:
                raise ConfigError(f"{name}={value!r} must be a number >= {low:g}")
        check_crop_options(padding=padding, background=background, min_area=min_area, square=square)
        self.square = bool(square)
        self.n_way, self.n_problems = n_way, n_problems
        self.image_size = (size[0], size[1])
        self.padding, self.min_area = float(padding), min_area
        self.background = background if background == "keep" else [int(v) for v in background]
        self.cache = bool(cache)
        self.camera_distance, self.fov = float(camera_distance), float(fov)
        self.elevation = (float(el[0]), float(el[1]))
        self.view_change, self.shadows = float(view_change), bool(shadows)
        self.renders = 0  # images rendered by this dataset (cache misses)
        self.cache_hits = 0  # scenes read from the on-disk cache (a cached problem's two included)
        self.problems_from_cache = 0  # problems read whole from the problem cache
        self._world: World | None = None
        self._cache = RenderCache()
        self._problems = ProblemCache()

    # ------------------------------------------------------------------ public API
    @property
    def classes(self) -> list[str]:
        """All class names of the catalogue (the K labels)."""
        return self.catalogue.names

    @property
    def match_by(self) -> str:
        """``"instance"`` for same-instance problems, ``"label"`` for cross-instance ones."""
        return "instance" if self.setting == "same_instance" else "label"

    def problem_count(self) -> int:
        """How many problems :meth:`problems` yields (for progress bars)."""
        return self.n_problems

    @staticmethod
    def problem_id(index: int) -> str:
        """The id of problem ``index`` (``"sim:000042"``)."""
        return f"sim:{index:06d}"

    def problems(
        self, seed: int, *, start: int = 0, skip: Iterable[str] | None = None
    ) -> Iterator[MatchingProblem]:
        """Yield problems ``start .. n_problems-1`` lazily, rendering as it goes.

        Args:
            seed: the seed; problem ``i`` depends only on (seed, i, config, catalogue).
            start: index of the first problem to yield (a resumed run skips finished ones).
            skip: problem ids (``problem_id(i)``) not to yield — nor render — e.g. those a
                resumed run has already scored.

        Yields:
            :class:`~objm.types.MatchingProblem`, in index order.
        """
        done = set(skip or ())
        todo = [i for i in range(max(0, int(start)), self.n_problems) if self.problem_id(i) not in done]
        # Two scenes a problem, rendered or read from the cache: the command's "rendering" progress stage.
        rendering = progress.stage("rendering", unit="scenes")
        rendering.add_total(2 * len(todo))
        for i in todo:
            yield self._problem(i, seed, rendering)
        rendering.finish()

    def problem(self, index: int, seed: int) -> MatchingProblem:
        """Problem ``index`` alone (random access: for sharding and resuming).

        Args:
            index: problem index, ``0 <= index`` (may exceed ``n_problems``).
            seed: the seed.

        Returns:
            The :class:`~objm.types.MatchingProblem`; objects with fewer than ``min_area``
            visible pixels are absent from that side.
        """
        return self._problem(index, seed, progress.stage("rendering", unit="scenes"))

    def problem_key(self, index: int, seed: int) -> str | None:
        """The problem cache's key of problem ``index``: a hash of everything that decides it.

        That is the seed and index, every constructor setting but ``n_problems``, ``cache`` and
        ``device`` (the catalogue by its fingerprint, asset bytes included), the numpy, pybullet and
        Python versions, and the source code of the modules that plan, render-key and cut problems.

        Returns:
            ``"<generation>/<sha256 hex>"``: the generation (16 hex digits) hashes the code and the
            versions alone, so each version of objm keeps its problems in a folder of its own (an
            old one can be deleted whole); or None when the problem cache cannot be used (no
            source code to hash).
        """
        prefix = self._problem_key_prefix
        if prefix is None:
            return None
        generation, settings = prefix
        return f"{generation}/{hashlib.sha256(f'{settings}|{int(seed)}|{int(index)}'.encode()).hexdigest()}"

    @cached_property
    def _problem_key_prefix(self) -> tuple[str, str] | None:
        modules = tuple(dict.fromkeys((*_PROBLEM_MODULES, type(self).__module__)))
        code = source_digest(modules)
        if code is None:
            return None
        generation = {"format": PROBLEM_CACHE_VERSION, "problem_version": PROBLEM_VERSION,
                      "render_version": RENDER_VERSION, "code": code, "versions": library_versions()}
        names = [n for n in inspect.signature(SimDataset.__init__).parameters if n not in _NOT_IN_PROBLEM_KEY]
        settings = {"generation": generation, "class": f"{type(self).__module__}.{type(self).__qualname__}",
                    "catalogue": self.catalogue.fingerprint, "settings": {n: getattr(self, n) for n in names}}
        return (hashlib.sha256(json.dumps(generation, sort_keys=True).encode()).hexdigest()[:16],
                hashlib.sha256(json.dumps(settings, sort_keys=True, default=list).encode()).hexdigest())

    def views(self, index: int, seed: int) -> tuple[SimView, SimView]:
        """The full source and target renders of problem ``index`` (e.g. to test segmenters).

        Args:
            index: problem index.
            seed: the seed.

        Returns:
            ``(source, target)`` :class:`SimView` s with RGB, depth, object-index seg and camera.
        """
        src, tgt = self.plan(index, seed)
        return self._render(src)[0], self._render(tgt)[0]

    def close(self) -> None:
        """Disconnect the pybullet client (it reconnects on the next render)."""
        if self._world is not None:
            self._world.close()
            self._world = None

    def __del__(self) -> None:  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ building problems
    def _problem(self, index: int, seed: int, rendering: progress.Stage) -> MatchingProblem:
        """Problem ``index``, from the problem cache where it holds it, else planned, rendered (or read) and cut."""
        t0 = time.perf_counter()
        key = self.problem_key(index, seed) if self.cache else None
        cached = self._problems.load(key) if key is not None else None
        if cached is not None and cached.id == self.problem_id(index) and self._renders_unchanged(cached.renders):
            self.cache_hits += 2
            self.problems_from_cache += 1
            STATS.cache_hits += 2
            rendering.advance(2, seconds=time.perf_counter() - t0, from_cache=2)
            return MatchingProblem(id=cached.id, source=cached.source, target=cached.target, labels=self.classes,
                                   match_by=cached.match_by, meta=cached.meta)
        problem, stamps = self._build(index, seed, rendering)
        if key is not None and stamps is not None:
            self._problems.save(key, problem.id, problem.match_by, problem.meta, problem.source, problem.target, stamps)
        return problem

    def build_problem(self, index: int, seed: int) -> MatchingProblem:
        """Problem ``index`` built the long way, as :meth:`problem` does when the problem cache lacks it.

        Planned, rendered (or read from the render cache) and cut, neither reading nor writing
        the problem cache: the same problem :meth:`problem` returns (``benchmarks/problem_building.py``
        times the two side by side).
        """
        return self._build(index, seed, progress.stage("rendering", unit="scenes"))[0]

    def _build(self, index: int, seed: int, rendering: progress.Stage
               ) -> tuple[MatchingProblem, list[RenderStamp] | None]:
        """Plan, render (or read) and cut problem ``index``; with the render entries' stamps when both are cached."""
        src_side, tgt_side = self.plan(index, seed)
        (src, src_stamp), (tgt, tgt_stamp) = self._render(src_side, rendering), self._render(tgt_side, rendering)
        extra = self.unbalance(index, seed)
        problem = MatchingProblem(
            id=self.problem_id(index),
            source=self._crops(src),
            target=self._crops(tgt),
            labels=self.classes,
            match_by=self.match_by,
            # The paper's one-to-one problems carry no meta (their problems.jsonl lines are as before).
            meta={} if extra is None else unbalanced_meta(extra.distractors, extra.missing_instances),
        )
        stamps = None if src_stamp is None or tgt_stamp is None else [src_stamp, tgt_stamp]
        return problem, stamps

    def _renders_unchanged(self, stamps: list[RenderStamp]) -> bool:
        """Whether each render entry a cached problem was cut from is still the same file (else: rebuild)."""
        for render, digest, size in stamps:
            if self._cache.stamp(render) != (digest, size):
                return False
        return True

    # ------------------------------------------------------------------ rendering and crops
    def _render(self, side: SideSpec, rendering: progress.Stage | None = None
                ) -> tuple[SimView, RenderStamp | None]:
        """The render of one side (from the render cache, or rendered and stored), and its cache entry's stamp."""
        rendering = rendering or progress.stage("rendering", unit="scenes")
        t0 = time.perf_counter()  # the rendering stage's rate counts the time spent here
        key = render_key(self.catalogue, self.world.table, side.scene, side.camera, side.appearance)
        instances = side.scene.instances
        labels = [self.catalogue.instance(i).label for i in instances]
        cached = self._cache.load(key, names=("rgb", "depth", "seg")) if self.cache else None
        if cached is not None and cached["rgb"].shape[:2] == (side.camera.height, side.camera.width):
            self.cache_hits += 1
            STATS.cache_hits += 1
            rendering.advance(1, seconds=time.perf_counter() - t0, from_cache=1)
            view = SimView(cached["rgb"], cached["depth"], cached["seg"], side.camera, instances, labels, key)
            return view, self._stamp(key)
        world = self.world
        world.set_appearance(side.appearance)
        bodies = world.arrange(side.scene)
        out = world.render(side.camera, side.appearance.lighting)
        # Body ids depend on loading order; object indices do not, so the cache stores those.
        seg = np.full(out.seg.shape, -1, dtype=np.int16)
        for j, iid in enumerate(instances):
            seg[out.seg == bodies[iid]] = j
        self.renders += 1
        STATS.renders += 1
        rendering.advance(1, seconds=time.perf_counter() - t0, from_cache=0)
        stamp = None
        if self.cache and self._cache.save(key, rgb=out.rgb, depth=out.depth, seg=seg) is not None:
            stamp = self._stamp(key)
        return SimView(out.rgb, out.depth, seg, side.camera, instances, labels, key), stamp

    def _stamp(self, key: str) -> RenderStamp | None:
        found = self._cache.stamp(key)
        return None if found is None else (key, found[0], found[1])

    def _crops(self, view: SimView) -> list[Crop]:
        # Crop parameters are part of the key: another padding or fill is another crop.
        tag = hashlib.sha256(f"{view.key}|{self.padding}|{self.background}{'|square' if self.square else ''}"
                             .encode()).hexdigest()[:16]
        crops = []
        for j, (iid, label) in enumerate(zip(view.instances, view.labels)):
            mask = view.seg == j
            if int(mask.sum()) < self.min_area:
                continue  # occluded or out of view: absent from this side
            crops.append(
                crop_from_mask(
                    view.rgb,
                    mask,
                    key=f"sim:{tag}/{j}",
                    label=label,
                    instance=iid,
                    padding=self.padding,
                    background=self.background,
                    min_area=self.min_area,
                    square=self.square,
                )
            )
        return crops
