"""The paper's "free space + tracking" baseline, as pure functions (numpy in, numpy out).

Segments become axis-aligned boxes in the table plane (metres). The graph's edges are Manhattan
distances between boxes. A proposal's free space f_s comes from moving its segment's box along
the push by the push length and measuring the Manhattan distance to every other box, which stays
put: the minimum, zero on overlap, divided by ``FREE_SPACE_SCALE`` and capped at 1. Segments are
tracked from one push to the next by d = 0.6 d_pca + 0.4 d_c, and f_h = exp(-r) for r earlier
pushes of the segment. Score: 0.5 f_s + 0.5 f_h. docs/protocol.md defines d_pca.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from shared.geometry import back_project_pixels

FREE_SPACE_SCALE = 0.10   # m of free space that earns f_s = 1
MATCH_DISTANCE = 0.08     # m: segments farther apart than this (in d) are not the same segment
PCA_WEIGHT, CENTROID_WEIGHT = 0.6, 0.4


@dataclass(frozen=True)
class PlaneFrame:
    """Axes of the table plane: u is base x projected into the plane, v = normal x u."""
    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray

    def project(self, points: np.ndarray) -> np.ndarray:
        return self.project_vector(points - self.origin)

    def project_vector(self, vectors: np.ndarray) -> np.ndarray:
        return np.stack([vectors @ self.u, vectors @ self.v], axis=-1)


def plane_frame(normal: np.ndarray, offset: float) -> PlaneFrame:
    n = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    u = np.array([1.0, 0.0, 0.0]) - n[0] * n
    u /= np.linalg.norm(u)
    return PlaneFrame(origin=-offset * n, u=u, v=np.cross(n, u), normal=n)


@dataclass(frozen=True)
class Segment:
    """A segment in the table plane: its box, centroid and scaled principal axes (all metres)."""
    lo: np.ndarray        # (2,) box corner, plane coordinates
    hi: np.ndarray        # (2,)
    centroid: np.ndarray  # (3,) in base_footprint
    axes: np.ndarray      # (2, 2) rows: principal directions times the standard deviation along them

    def moved(self, shift: np.ndarray, shift_3d: np.ndarray) -> "Segment":
        return replace(self, lo=self.lo + shift, hi=self.hi + shift, centroid=self.centroid + shift_3d)


def describe_segments(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, segments: np.ndarray,
                      plane: PlaneFrame, min_points: int = 5) -> dict[int, Segment]:
    """One ``Segment`` per segment id > 0 with at least ``min_points`` pixels of valid depth."""
    rows, cols = np.nonzero((segments > 0) & np.isfinite(depth) & (depth > 0))
    labels = segments[rows, cols]
    flat = back_project_pixels(depth, K, T_base_camera, rows, cols)
    order = np.argsort(labels, kind="stable")
    labels, flat = labels[order], flat[order]
    ids, starts = np.unique(labels, return_index=True)
    out: dict[int, Segment] = {}
    for seg_id, pts in zip(ids, np.split(flat, starts[1:])):
        if len(pts) < min_points:
            continue
        uv = plane.project(pts)
        centred = uv - uv.mean(axis=0)
        eigval, eigvec = np.linalg.eigh(centred.T @ centred / len(uv))
        order2 = eigval.argsort()[::-1]
        axes = (eigvec[:, order2] * np.sqrt(np.clip(eigval[order2], 0.0, None))).T
        out[int(seg_id)] = Segment(uv.min(axis=0), uv.max(axis=0), pts.mean(axis=0), axes)
    return out


def manhattan(a: Segment, b: Segment) -> float:
    """Manhattan distance between two boxes: the sum of the gaps along u and v (0 on overlap)."""
    gap = np.maximum(0.0, np.maximum(a.lo - b.hi, b.lo - a.hi))
    return float(gap.sum())


def free_space(described: dict[int, Segment], segment: np.ndarray, direction: np.ndarray, length: np.ndarray,
               plane: PlaneFrame, scale: float = FREE_SPACE_SCALE) -> np.ndarray:
    """f_s per proposal: the pushed box moved by the push, its minimum Manhattan distance to every
    other (static) box, 0 on overlap, over ``scale``, capped at 1. A lone segment gets 1; a proposal
    whose segment has no box (too few valid points) gets 0."""
    out = np.zeros(len(segment))
    for k, seg_id in enumerate(segment.tolist()):
        pushed = described.get(int(seg_id))
        if pushed is None:
            continue
        shift_3d = direction[k] * length[k]
        moved = pushed.moved(plane.project_vector(shift_3d), shift_3d)
        gaps = [manhattan(moved, other) for other_id, other in described.items() if other_id != seg_id]
        out[k] = min(min(gaps, default=np.inf) / scale, 1.0)
    return out


def pca_distance(a: Segment, b: Segment) -> float:
    """d_pca: the summed distance between matching scaled principal axes, each axis taken with the
    sign that brings it closer (an axis has no direction)."""
    return float(sum(min(np.linalg.norm(x - y), np.linalg.norm(x + y)) for x, y in zip(a.axes, b.axes)))


def segment_distance(a: Segment, b: Segment) -> float:
    """d = 0.6 d_pca + 0.4 d_c, d_c the distance between the centroids."""
    return PCA_WEIGHT * pca_distance(a, b) + CENTROID_WEIGHT * float(np.linalg.norm(a.centroid - b.centroid))


def match_segments(previous: dict[int, Segment], current: dict[int, Segment],
                   max_distance: float = MATCH_DISTANCE) -> dict[int, int]:
    """{current id: previous id}: the assignment of least total d, pairs within ``max_distance``."""
    if not previous or not current:
        return {}
    prev_ids, cur_ids = sorted(previous), sorted(current)
    cost = np.array([[segment_distance(current[c], previous[p]) for p in prev_ids] for c in cur_ids])
    rows, cols = linear_sum_assignment(cost)
    return {cur_ids[r]: prev_ids[c] for r, c in zip(rows, cols) if cost[r, c] <= max_distance}


def carry_history(previous: dict[int, Segment], counts: dict[int, int], pushed: int | None,
                  shift_3d: np.ndarray | None, current: dict[int, Segment], plane: PlaneFrame) -> dict[int, int]:
    """Push counts of the current segments: the previous counts with the last push added to its
    segment, carried over the tracking match. The pushed segment is matched where the push should
    have moved it (its box and centroid shifted by the push)."""
    counts = dict(counts)
    expected = dict(previous)
    if pushed is not None and pushed in previous:
        counts[pushed] = counts.get(pushed, 0) + 1
        if shift_3d is not None:
            expected[pushed] = previous[pushed].moved(plane.project_vector(shift_3d), shift_3d)
    return {cur: counts.get(prev, 0) for cur, prev in match_segments(expected, current).items() if counts.get(prev)}


def history_feature(segment: np.ndarray, counts: dict[int, int]) -> np.ndarray:
    """f_h = exp(-r) per proposal, r the earlier pushes of its segment."""
    return np.exp(-np.array([counts.get(int(s), 0) for s in segment.tolist()], dtype=np.float64))


def baseline_scores(f_s: np.ndarray, f_h: np.ndarray) -> np.ndarray:
    return 0.5 * f_s + 0.5 * f_h
