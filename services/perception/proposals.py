"""Push handles on each segment's footprint and the push proposals made from them.

A handle is a point on the convex outline of the segment's footprint (its points projected onto
the table plane), raised to a push height, with the push direction n_h = (-n_x, -n_y, 0): the
outline's inward normal, parallel to base_footprint's xy-plane. A proposal is a handle and one of
the configured push ``lengths`` whose push ends on the table, projected into the image as a start
pixel and an angle: a handle gives one proposal per length that fits, next to each other, in the
order of ``lengths``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from services.perception.config import PerceptionConfig
from services.perception.table import Table, convex_hull_ccw
from shared.geometry import inside_convex, project

FOOTPRINT_GROW = 0.01  # m: points this close outside a segment's footprint count as under it
LOCAL_RADIUS = 0.02    # m around a handle (seen from above) whose surface sets its height


@dataclass(frozen=True)
class Proposals:
    pixel: np.ndarray      # (M, 2) int32 (u, v) start pixel, full resolution
    angle: np.ndarray      # (M,) float64 image angle atan2(dv, du) of the push, (-pi, pi]
    start: np.ndarray      # (M, 3) float64 base_footprint
    direction: np.ndarray  # (M, 3) float64 unit, z = 0
    length: np.ndarray     # (M,) float64 m
    segment: np.ndarray    # (M,) int32 segment id

    def __len__(self) -> int:
        return len(self.angle)

    @staticmethod
    def empty() -> "Proposals":
        return Proposals(np.zeros((0, 2), np.int32), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                         np.zeros(0), np.zeros(0, np.int32))


def spread_order(n: int) -> np.ndarray:
    """0..n-1 in van der Corput order, so that any prefix spreads around a closed outline."""
    bits = max(1, int(np.ceil(np.log2(max(n, 2)))))
    keys = [int(f"{i:0{bits}b}"[::-1], 2) for i in range(n)]
    return np.argsort(keys, kind="stable")


def segment_handles(points: np.ndarray, table: Table, config: PerceptionConfig,
                    others: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3) handle points and (k, 3) push directions of one segment's (N, 3) points, in spread order.

    ``others`` are all object points (every segment's): those under the segment's footprint tell
    how low the object it belongs to reaches, so that a top face is pushed from its object's side.
    """
    heights = table.height(points)
    top = float(np.percentile(heights, 90))  # robust to the few stray pixels grown in at its outline
    if top < config.min_handle_height:
        return np.zeros((0, 3)), np.zeros((0, 3))
    on_plane = points - heights[:, None] * table.normal
    hull = convex_hull_ccw(on_plane[:, :2])  # counter-clockwise: edge e's outward normal is (e_y, -e_x)
    if len(hull) < 2:
        return np.zeros((0, 3)), np.zeros((0, 3))
    edges = np.roll(hull, -1, axis=0) - hull
    lengths = np.linalg.norm(edges, axis=1)
    perimeter = lengths.sum()
    if perimeter < 1e-6:
        return np.zeros((0, 3)), np.zeros((0, 3))
    n = config.handles_per_segment
    along = (np.arange(n) + 0.5) * perimeter / n
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    edge = np.clip(np.searchsorted(cum, along, side="right") - 1, 0, len(hull) - 1)
    t = (along - cum[edge]) / np.maximum(lengths[edge], 1e-12)
    xy = hull[edge] + t[:, None] * edges[edge]
    outward = np.column_stack([edges[edge, 1], -edges[edge, 0]]) / np.maximum(lengths[edge], 1e-12)[:, None]
    # push low on the object (a tall one tips over otherwise): its bottom is the lowest point
    # under the footprint, far above the table for an object resting on another
    column = heights if others is None else _heights_under(hull, others, table)
    bottom = min(float(np.percentile(column, 2)), top) if len(column) else top
    rise = min(config.handle_height_fraction * (top - bottom), config.max_handle_rise)
    push_height = float(np.clip(bottom + rise, config.min_handle_height, top))
    # where the surface at a handle is lower than that (the foot of a slope), push at its height
    near = np.linalg.norm(on_plane[None, :, :2] - xy[:, None, :], axis=2) < LOCAL_RADIUS
    local_top = np.where(near, heights[None, :], -np.inf).max(axis=1)
    handle_height = np.clip(np.minimum(push_height, local_top), config.min_handle_height, None)
    plane_z = -(table.offset + xy @ table.normal[:2]) / table.normal[2]
    handles = np.column_stack([xy, plane_z]) + handle_height[:, None] * table.normal
    directions = np.column_stack([-outward, np.zeros(n)])
    order = spread_order(n)
    return handles[order], directions[order]


def _heights_under(hull: np.ndarray, points: np.ndarray, table: Table) -> np.ndarray:
    """Heights of the points whose footprint lies within FOOTPRINT_GROW of a (ccw) footprint hull."""
    lo, hi = hull.min(axis=0) - FOOTPRINT_GROW, hull.max(axis=0) + FOOTPRINT_GROW
    near = points[((points[:, :2] >= lo) & (points[:, :2] <= hi)).all(axis=1)]  # cheap box test first
    heights = table.height(near)
    on_plane = near - heights[:, None] * table.normal
    return heights[inside_convex(hull, on_plane[:, :2], -FOOTPRINT_GROW)]


def make_proposals(segment_points: dict[int, np.ndarray], table: Table, K: np.ndarray,
                   T_base_camera: np.ndarray, image_size: tuple[int, int], config: PerceptionConfig,
                   exclude: Callable[[np.ndarray], np.ndarray] | None = None,
                   hidden: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> Proposals:
    """Proposals of every segment (``{id: (N, 3) base_footprint points}``), at most ``max_proposals``.

    ``exclude`` marks start pixels ((M, 2) u, v) that must not start a push, before the cap.
    ``hidden`` marks points ((M, 3), with the (M,) segments they push) that another object hides
    from the camera: a handle whose gripper spot, ``gripper_spot`` behind it, is hidden so lies on
    an occlusion boundary, not on its object's outline (the object may go on behind the occluder,
    and the push would start inside it), and is dropped.
    """
    starts, dirs, seg_ids, ranks = [], [], [], []
    every = np.concatenate(list(segment_points.values())) if segment_points else np.zeros((0, 3))
    for seg_id, pts in segment_points.items():
        h, d = segment_handles(pts, table, config, every)
        starts.append(h)
        dirs.append(d)
        seg_ids.append(np.full(len(h), seg_id, np.int32))
        ranks.append(np.arange(len(h)))
    if not starts or sum(len(s) for s in starts) == 0:
        return Proposals.empty()
    start, direction = np.concatenate(starts), np.concatenate(dirs)
    seg, rank = np.concatenate(seg_ids), np.concatenate(ranks)
    pixel_f, depth = project(start, K, T_base_camera)
    step_f, step_depth = project(start + config.angle_step * direction, K, T_base_camera)
    width, height = image_size
    pixel = np.rint(pixel_f).astype(np.int64)
    usable = (table.height(start) >= 0) & table.contains_xy(start[:, :2]) & (depth > 0) & (step_depth > 0)
    usable &= (pixel[:, 0] >= 0) & (pixel[:, 0] < width) & (pixel[:, 1] >= 0) & (pixel[:, 1] < height)
    handles = np.flatnonzero(usable)
    if exclude is not None and len(handles):
        handles = handles[~exclude(pixel[handles])]
    if hidden is not None and len(handles):
        handles = handles[~hidden(start[handles] - config.gripper_spot * direction[handles], seg[handles])]
    # each usable handle once per length whose push ends on the table, its lengths next to each other
    lengths = np.asarray(config.lengths, np.float64)
    h, which = np.repeat(handles, len(lengths)), np.tile(np.arange(len(lengths)), len(handles))
    end = start[h] + lengths[which][:, None] * direction[h]
    fits = table.contains_xy(end[:, :2], config.hull_margin)
    h, which = h[fits], which[fits]
    # the cap takes every segment's best-spread handles first: rank-major, then segment, then length
    pick = np.lexsort((which, seg[h], rank[h]))[: config.max_proposals]
    pick.sort(kind="stable")
    h, which = h[pick], which[pick]
    delta = step_f[h] - pixel_f[h]
    angle = np.arctan2(delta[:, 1], delta[:, 0])
    angle = np.where(angle <= -np.pi, np.pi, angle)
    return Proposals(pixel=pixel[h].astype(np.int32), angle=angle, start=start[h], direction=direction[h],
                     length=lengths[which], segment=seg[h])
