"""Where the gripper must stand before a push: is it free? A geometric estimate, for rankers.

The planner's reach ends with the closed fingertips ``STANDOFF`` behind the push start. When
another object's surface is seen there (within ``RADIUS``, seen from above), the planner will find
no pre-push pose, and the push cannot be executed. A learned ranker trained only on executed
pushes estimates p(singulate | executed); multiplied by this 0/1 estimate of being executable it
ranks what the robot can do. Pure numpy, from the rank request's own fields.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from shared.geometry import back_project_pixels

STANDOFF = 0.06       # m behind the start: the planner's default pre-push distance
RADIUS = 0.04         # m around that point, in the table plane: fingers, palm and margins
MIN_HEIGHT = 0.012    # m above the table: lower points are the table itself
STRIDE = 2            # every n-th pixel of the frame


def _standing_points(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, segments: np.ndarray,
                     table: dict, proposals: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(segment surface points above the table, flattened onto the table plane; each one's
    segment; each proposal's pre-push point, flattened too), or None without any such point."""
    seg = np.asarray(segments)[::STRIDE, ::STRIDE]
    rows, cols = np.nonzero(seg > 0)
    if len(rows) == 0:
        return None
    z = np.asarray(depth, np.float32)[rows * STRIDE, cols * STRIDE]
    keep = z > 0
    rows, cols = rows[keep], cols[keep]
    points = back_project_pixels(np.asarray(depth, np.float32), np.asarray(K, np.float64),
                                 np.asarray(T_base_camera, np.float64), rows * STRIDE, cols * STRIDE)
    normal = np.asarray(table["normal"], np.float64)
    high = points @ normal + float(table["offset"]) > MIN_HEIGHT
    points, owner = points[high], seg[rows, cols][high]
    if len(points) == 0:
        return None
    flat = points - np.outer(points @ normal, normal)       # onto the plane through the origin
    where = np.asarray(proposals["start"], np.float64) - STANDOFF * np.asarray(proposals["direction"], np.float64)
    return flat, owner, where - np.outer(where @ normal, normal)


def blocked(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, segments: np.ndarray,
            table: dict, proposals: dict) -> np.ndarray:
    """(M,) bool: proposals whose pre-push point has another segment's surface within RADIUS."""
    m = len(proposals["angle"])
    out = np.zeros(m, bool)
    standing = _standing_points(depth, K, T_base_camera, segments, table, proposals) if m else None
    if standing is None:
        return out
    flat, owner, where = standing
    # another segment is near when more points are near than the pushed segment's own: counts
    # from one tree of all points and one tree per pushed segment (no per-point lists)
    total = cKDTree(flat).query_ball_point(where, RADIUS, return_length=True)
    own = np.zeros(m, np.int64)
    pushed = np.asarray(proposals["segment"])
    for segment in np.unique(pushed):
        mine, theirs = pushed == segment, owner == segment
        if theirs.any():
            own[mine] = cKDTree(flat[theirs]).query_ball_point(where[mine], RADIUS, return_length=True)
    return total > own


def segments_near(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, segments: np.ndarray,
                  table: dict, proposals: dict) -> list[set[int]]:
    """Per proposal, the segments other than its own with surface within RADIUS of its pre-push
    point: what ``blocked`` finds there (for measurement; the ranker needs only ``blocked``)."""
    m = len(proposals["angle"])
    standing = _standing_points(depth, K, T_base_camera, segments, table, proposals) if m else None
    if standing is None:
        return [set() for _ in range(m)]
    flat, owner, where = standing
    near = cKDTree(flat).query_ball_point(where, RADIUS)
    pushed = np.asarray(proposals["segment"])
    return [{int(s) for s in owner[idx]} - {int(pushed[k])} for k, idx in enumerate(near)]
