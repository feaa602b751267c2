"""The table: a RANSAC plane fit to the back-projected depth and the convex hull of its inliers.

Plane convention: ``normal . p + offset = 0`` for p on the table, in base_footprint, with the
unit normal pointing up (normal_z > 0); ``normal . p + offset`` is then the height above it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from services.perception.config import PerceptionConfig
from shared.geometry import inside_convex


class PerceptionError(ValueError):
    """A frame that cannot be used; the message says why."""


@dataclass(frozen=True)
class Table:
    normal: np.ndarray   # (3,) unit, up
    offset: float
    hull: np.ndarray     # (M, 3) counter-clockwise (seen from above) corners on the plane

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset

    def contains_xy(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which (N, 2) points lie inside the hull's xy outline, at least ``margin`` from its edges."""
        return inside_convex(self.hull[:, :2], xy, margin)


def convex_hull_ccw(xy: np.ndarray) -> np.ndarray:
    """(M, 2) convex hull of (N, 2) points, counter-clockwise seen from above (z up)."""
    hull = cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    x, y = hull[:, 0], hull[:, 1]
    return hull[::-1] if x @ np.roll(y, -1) - y @ np.roll(x, -1) < 0 else hull


def fit_table(points: np.ndarray, config: PerceptionConfig, seed: int | None = None) -> Table:
    """The table plane and hull from an (h, w, 3) point image (NaN where depth is invalid);
    RANSAC draws from ``seed`` (default: the configuration's)."""
    valid = np.isfinite(points[..., 0])
    flat = points[valid]
    if len(flat) < 100:
        raise PerceptionError(f"only {len(flat)} pixels with valid depth: no table to fit")
    rng = np.random.default_rng(config.seed if seed is None else seed)
    scored = flat[rng.choice(len(flat), size=min(config.ransac_samples, len(flat)), replace=False)]
    # candidates: horizontal planes covering a good share of the view; the table is the highest
    # of them (a camera high above the table also sees much of the floor)
    candidates: list[tuple[int, float, np.ndarray, float]] = []  # (count, inliers' median z, n, d)
    min_up = np.cos(config.max_plane_tilt)
    for _ in range(config.ransac_iterations):
        p0, p1, p2 = scored[rng.choice(len(scored), size=3, replace=False)]
        n = np.cross(p1 - p0, p2 - p0)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n = n / norm
        if n[2] < 0:
            n = -n
        if n[2] < min_up:
            continue
        near = np.abs(scored @ n - n @ p0) < config.plane_tolerance
        count = int(near.sum())
        if count >= config.min_table_share * len(scored):
            candidates.append((count, float(np.median(scored[near, 2])), n, -float(n @ p0)))
    if not candidates:
        raise PerceptionError(f"no table plane found: no horizontal surface covers "
                              f"{100 * config.min_table_share:.0f}% of the valid depth")
    top = max(z for _, z, _, _ in candidates)
    _, _, normal, offset = max((c for c in candidates if c[1] > top - 0.05), key=lambda c: c[0])
    # refine on every inlier, then keep the largest connected inlier region (the table itself)
    safe = np.where(valid[..., None], points, 0.0)
    for _ in range(2):
        inliers = valid & (np.abs(safe @ normal + offset) < config.plane_tolerance)
        normal, offset = _least_squares_plane(points[inliers])
    inliers = _largest_region(valid & (np.abs(safe @ normal + offset) < config.plane_tolerance))
    hull_xy = convex_hull_ccw(points[inliers][:, :2])
    if len(hull_xy) < 3:
        raise PerceptionError("the table region is degenerate: its hull has fewer than 3 corners")
    hull_z = -(offset + hull_xy @ normal[:2]) / normal[2]
    return Table(normal, float(offset), np.column_stack([hull_xy, hull_z]))


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[2] if vt[2][2] > 0 else -vt[2]
    return n, -float(n @ centre)


def _largest_region(mask: np.ndarray) -> np.ndarray:
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if count <= 1:
        return mask
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == biggest

