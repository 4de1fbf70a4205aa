"""``depth_tabletop``: objects on a table from an RGB-D image, without learning.

1. The depth image is back-projected through the camera model and the dominant plane
   is fitted by RANSAC (seeded, so the result is repeatable), then refined by least
   squares on its inliers: the table.
2. The table's extent in the image is the convex hull of the largest connected patch
   of plane inliers; only pixels inside it count (a robot beside the table is not an
   object on it).
3. Pixels standing between ``min_height`` and ``max_height`` above the plane are object
   pixels; jumps in height between neighbouring pixels cut touching objects apart, and
   touching pieces of one colour are joined again (one object's parts at two heights);
   a piece holding two solid regions of clearly different colours is split in two.
4. Connected components with at least ``min_area`` pixels are the objects; components
   touching the table's border are dropped (``drop_border``).
5. Colour refines each mask's edge where depth is unsure: pixels in a thin band around it
   that stand near the table's height go to the object or the table by their nearest
   colour sample in Lab space (depth alone misses an object's lowest millimetres, where
   it meets the table).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from objm.errors import ConfigError, DataError
from objm_plugins.segmenters._base import MaskSegmenter, centroid_order

__all__ = ["DepthTabletopSegmenter", "fit_plane"]


def fit_plane(points: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator) -> np.ndarray:
    """RANSAC plane fit refined by least squares.

    Args:
        points: (n, 3) points.
        threshold: inlier distance (metres).
        iterations: RANSAC hypotheses.
        rng: the generator (a fixed seed makes the fit repeatable).

    Returns:
        (4,) plane ``(a, b, c, d)`` with unit normal: ``a x + b y + c z + d = 0``.

    Raises:
        DataError: fewer than three points.
    """
    if len(points) < 3:
        raise DataError("depth_tabletop: fewer than 3 valid depth points; is the depth image empty?")
    best, best_count = None, -1
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), size=3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        count = int((np.abs((points - a) @ n) < threshold).sum())
        if count > best_count:
            best, best_count = np.append(n, -n @ a), count
    if best is None:
        raise DataError("depth_tabletop: the depth points are collinear; no table plane")
    inl = points[np.abs(points @ best[:3] + best[3]) < threshold]
    centre = inl.mean(axis=0)
    normal = np.linalg.svd(inl - centre, full_matrices=False)[2][-1]
    return np.append(normal, -normal @ centre)


class DepthTabletopSegmenter(MaskSegmenter):
    """Objects standing on a table, from depth (see the module docstring).

    Args:
        min_area: components with fewer pixels are dropped.
        plane_threshold: RANSAC inlier distance from the plane (metres).
        min_height: least height above the table of an object pixel (metres).
        max_height: pixels higher than this above the table are not objects (an arm passing over).
        edge_height: a height jump between neighbouring pixels larger than this cuts touching
            objects apart (metres), e.g. a cube pushed against a flat block; ``null`` never cuts.
        merge_colour: pieces that touch and whose mean colours differ by less than this (Lab,
            lightness halved) are one object after all, as is a piece mostly enclosed by
            another (an object's own parts jump in height too: a mug's rim above its side
            wall, a duck's head above its back); 0 merges only enclosed pieces.
        ransac_iterations: plane hypotheses.
        sample: depth points the plane is fitted on (a random subset, for speed).
        split_colour: split a component in two where it holds two solid regions whose colours
            differ by more than this (Lab, lightness halved): touching objects of different
            colours at about the same height; 0 never splits.
        drop_border: drop components touching the border of the table's image region.
        refine: refine mask edges by colour.
        refine_band: width of the refined band on either side of the edge (pixels).
        seed: RANSAC seed.
        padding: crop padding, a fraction of the box's longer side.
        background: ``keep`` or an RGB triple painted outside the mask in each crop.
    """

    name = "depth_tabletop"

    def __init__(self, min_area: int = 80, plane_threshold: float = 0.004, min_height: float = 0.004,
                 max_height: float = 0.35, edge_height: float | None = 0.02, merge_colour: float = 25.0, split_colour: float = 35.0, ransac_iterations: int = 150,
                 sample: int = 3000, drop_border: bool = True, refine: bool = True, refine_band: int = 2,
                 seed: int = 0, padding: float = 0.1, background: Any = "keep") -> None:
        super().__init__(min_area=min_area, padding=padding, background=background)
        for key, value in (("plane_threshold", plane_threshold), ("min_height", min_height),
                           ("max_height", max_height), ("edge_height", 1.0 if edge_height is None else edge_height)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise ConfigError(f"segmenter.{key}={value!r} must be a positive number (metres)")
        if min_height >= max_height:
            raise ConfigError(f"segmenter.min_height={min_height} must be below max_height={max_height}")
        self.plane_threshold, self.min_height, self.max_height = float(plane_threshold), float(min_height), \
            float(max_height)
        self.edge_height = None if edge_height is None else float(edge_height)
        self.merge_colour, self.split_colour = float(merge_colour), float(split_colour)
        self.ransac_iterations, self.sample = int(ransac_iterations), int(sample)
        self.drop_border, self.refine, self.refine_band = bool(drop_border), bool(refine), int(refine_band)
        self.seed = int(seed)

    def masks(self, rgb: np.ndarray, depth: np.ndarray | None = None, camera: Any = None,
              **kwargs: Any) -> list[np.ndarray]:
        """Masks of the objects on the table.

        Args:
            rgb: H×W×3 uint8 image.
            depth: H×W metric depth along the optical axis (required).
            camera: the camera (required: ``point_cloud`` and ``eye``).

        Returns:
            H×W bool masks, ordered by their centroid (top to bottom, then left to right).

        Raises:
            DataError: without depth or camera, or when no table plane is found.
        """
        if depth is None or camera is None:
            raise DataError("segmenter depth_tabletop needs a depth image and its camera "
                            "(segment(rgb, depth, camera)); use it with RGB-D data")
        depth = np.asarray(depth, dtype=np.float64)
        if depth.shape != rgb.shape[:2]:
            raise DataError(f"depth_tabletop: depth has shape {depth.shape}, the image {rgb.shape[:2]}")
        height, roi = self.table_height(depth, camera)
        objects = roi & (height > self.min_height) & (height < self.max_height)
        labels, count = self._components(objects, height)
        if self.edge_height is not None:
            labels, count = self._merge_alike(rgb, labels, count)
        out = []
        pieces = [labels == k for k in range(1, count + 1)]
        if self.split_colour > 0:
            pieces = [part for m in pieces for part in self._split_colours(rgb, m)]
        for m in pieces:
            if m.sum() < self.min_area:
                continue
            if self.drop_border and _touches_border(m, roi):
                continue
            if self.refine:
                m = self._refine(rgb, m, height, roi)
            if m.sum() >= self.min_area:
                out.append(m)
        return sorted(out, key=centroid_order)

    def table_height(self, depth: np.ndarray, camera: Any) -> tuple[np.ndarray, np.ndarray]:
        """Height of every pixel above the fitted table plane, and the table's image region.

        Returns:
            ``(height, roi)``: H×W metres (positive towards the camera) and H×W bool.
        """
        pts = camera.point_cloud(depth)
        valid = depth < camera.far * 0.999
        flat = pts[valid]
        rng = np.random.default_rng(self.seed)
        sub = flat[rng.choice(len(flat), size=min(self.sample, len(flat)), replace=False)] if len(flat) else flat
        plane = fit_plane(sub, self.plane_threshold, self.ransac_iterations, rng)
        if plane[:3] @ (np.asarray(camera.eye) - sub.mean(axis=0)) < 0:
            plane = -plane  # heights grow towards the camera
        height = pts @ plane[:3] + plane[3]
        height[~valid] = 0.0
        inliers = (valid & (np.abs(height) < 2 * self.plane_threshold)).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(inliers, connectivity=8)
        if n < 2:
            raise DataError("depth_tabletop: no table plane in the depth image")
        biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        ys, xs = np.nonzero(labels == biggest)
        hull = cv2.convexHull(np.stack([xs, ys], axis=1).astype(np.int32))
        roi = np.zeros(depth.shape, np.uint8)
        cv2.fillConvexPoly(roi, hull, 1)
        return height, roi.astype(bool) & valid

    def _components(self, objects: np.ndarray, height: np.ndarray) -> tuple[np.ndarray, int]:
        """Connected components, cut apart where the height jumps (touching objects)."""
        if self.edge_height is None:
            count, labels = cv2.connectedComponents(objects.astype(np.uint8), connectivity=8)
            return labels, count - 1
        jump = np.zeros_like(objects)
        dy = np.abs(np.diff(height, axis=0)) > self.edge_height
        dx = np.abs(np.diff(height, axis=1)) > self.edge_height
        jump[1:, :] |= dy
        jump[:-1, :] |= dy
        jump[:, 1:] |= dx
        jump[:, :-1] |= dx
        core = objects & ~jump
        count, labels = cv2.connectedComponents(core.astype(np.uint8), connectivity=4)
        # Give the cut pixels back to the nearest component (the object they belong to).
        rest = objects & ~core
        if rest.any() and count > 1:
            _, nearest = cv2.distanceTransformWithLabels((~core).astype(np.uint8), cv2.DIST_L2, 3,
                                                         labelType=cv2.DIST_LABEL_PIXEL)
            v, u = np.nonzero(core)
            by_pixel = np.zeros(int(nearest.max()) + 1, dtype=np.int32)
            by_pixel[nearest[v, u]] = labels[v, u]
            labels[rest] = by_pixel[nearest[rest]]
        return labels, count - 1

    def _merge_alike(self, rgb: np.ndarray, labels: np.ndarray, count: int) -> tuple[np.ndarray, int]:
        """Join touching components of one colour: parts of one object that a height jump cut
        apart (a duck's head from its body, a mug's rim from its inside)."""
        if count < 2:
            return labels, count
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
        # Shading changes lightness across one object far more than its hue: weigh L down.
        lab[..., 0] *= 0.5
        means = [lab[labels == k].mean(axis=0) if (labels == k).any() else np.zeros(3) for k in range(count + 1)]
        parent = list(range(count + 1))

        def root(k: int) -> int:
            while parent[k] != k:
                parent[k] = parent[parent[k]]
                k = parent[k]
            return k

        kernel = np.ones((5, 5), np.uint8)
        for k in range(1, count + 1):
            mask = labels == k
            ring = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool) & ~mask
            around = labels[ring]
            for j in np.unique(around):
                j = int(j)
                if j == k or j == 0:
                    continue
                # Alike in colour, or mostly surrounded by the other piece (a mug's inside
                # seen through its rim is darker than the rim, but enclosed by it).
                enclosed = float((around == j).mean()) > 0.6
                if enclosed or (j > k and np.linalg.norm(means[k] - means[j]) < self.merge_colour):
                    parent[root(j)] = root(k)
        roots = sorted({root(k) for k in range(1, count + 1)})
        remap = np.zeros(count + 1, dtype=np.int32)
        for k in range(1, count + 1):
            remap[k] = roots.index(root(k)) + 1
        return remap[labels], len(roots)

    def _split_colours(self, rgb: np.ndarray, mask: np.ndarray) -> list[np.ndarray]:
        """Two touching objects of clearly different colours that depth could not tell apart.

        The component's colours are clustered in two; it is split only if the clusters lie
        far apart in colour *and* each is one solid region (a football's black patches, or
        a domino's dots, are many small regions: one object of two colours stays whole).
        """
        if mask.sum() < 2 * self.min_area:
            return [mask]
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
        lab[..., 0] *= 0.5  # shading changes lightness far more than hue
        px = lab[mask]
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
        cv2.setRNGSeed(self.seed)
        _, assign, centres = cv2.kmeans(px, 2, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
        if np.linalg.norm(centres[0] - centres[1]) < self.split_colour:
            return [mask]
        parts = []
        for c in (0, 1):
            part = np.zeros_like(mask)
            part[mask] = assign.ravel() == c
            n, lbl, stats, _ = cv2.connectedComponentsWithStats(part.astype(np.uint8), connectivity=8)
            if n < 2:
                return [mask]
            big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            if stats[big, cv2.CC_STAT_AREA] < 0.9 * part.sum() or stats[big, cv2.CC_STAT_AREA] < self.min_area:
                return [mask]
            region = lbl == big
            # A solid blob, not a thin band (an object's shaded side, or its outline mixed
            # with the table's colour): most of it survives a few pixels of erosion.
            core = cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=2)
            if core.sum() < 0.35 * region.sum():
                return [mask]
            parts.append(region)
        # Pixels of either colour outside the two solid regions go to the nearer one.
        rest = mask & ~(parts[0] | parts[1])
        if rest.any():
            d0 = cv2.distanceTransform((~parts[0]).astype(np.uint8), cv2.DIST_L2, 3)
            d1 = cv2.distanceTransform((~parts[1]).astype(np.uint8), cv2.DIST_L2, 3)
            parts[0] |= rest & (d0 <= d1)
            parts[1] |= rest & (d0 > d1)
        return parts

    def _refine(self, rgb: np.ndarray, mask: np.ndarray, height: np.ndarray, roi: np.ndarray) -> np.ndarray:
        """Reassign the pixels of a thin band around the mask's edge by colour."""
        r = self.refine_band
        kernel = np.ones((3, 3), np.uint8)
        m8 = mask.astype(np.uint8)
        inner = cv2.erode(m8, kernel, iterations=r).astype(bool)
        outer = cv2.dilate(m8, kernel, iterations=r).astype(bool)
        ring = cv2.dilate(m8, kernel, iterations=r + 4).astype(bool) & ~outer & roi & (height < self.min_height)
        # Colour decides only where depth cannot: near the table's height, where an object's
        # lowest millimetres and the table meet. Higher pixels stay object, lower ones table.
        unsure = (height > -self.plane_threshold) & (height < 2 * self.min_height)
        band = outer & ~inner & roi & unsure
        if inner.sum() < 5 or ring.sum() < 5 or not band.any():
            return mask
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
        rng = np.random.default_rng(self.seed)
        obj = _sample(lab[inner], rng)
        bg = _sample(lab[ring], rng)
        px = lab[band]
        d_obj = np.min(np.linalg.norm(px[:, None, :] - obj[None], axis=2), axis=1)
        d_bg = np.min(np.linalg.norm(px[:, None, :] - bg[None], axis=2), axis=1)
        out = mask & ~band
        out[band] = d_obj < d_bg
        out |= inner
        # Keep the part connected to the object's core (a stray table pixel of similar colour
        # elsewhere in the band does not join it).
        n, labels = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
        if n > 2:
            keep = np.bincount(labels[inner].ravel(), minlength=n)
            keep[0] = 0
            out = labels == int(np.argmax(keep))
        return out


def _sample(values: np.ndarray, rng: np.random.Generator, n: int = 200) -> np.ndarray:
    return values if len(values) <= n else values[rng.choice(len(values), size=n, replace=False)]


def _touches_border(mask: np.ndarray, roi: np.ndarray) -> bool:
    edge = roi & ~cv2.erode(roi.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=2).astype(bool)
    h, w = roi.shape
    frame = np.zeros_like(roi)
    frame[:2, :], frame[-2:, :], frame[:, :2], frame[:, -2:] = True, True, True, True
    return bool((mask & (edge | frame)).any())

