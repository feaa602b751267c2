"""Whether a scene's objects can stand where its file puts them: a cheap geometric check of the
poses, before any physics (and before a seed's perturbation). Piles touch and stacks rest on
each other; what this refuses cannot be:

- an object whose footprint's centre lies off the table top;
- an object that nothing supports: its lowest point more than ``SUPPORT_TOLERANCE`` above the
  table top, and farther than that from every other object;
- two objects that interpenetrate by more than ``PENETRATION_TOLERANCE``: the smallest overlap
  of their convex hulls along any of many directions (both hulls' face normals and a spread of
  others) exceeds it, which a settled scene's contacts never do.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from shared.geometry import convex_vertices, gjk_distance, pose_matrix, transform_points

SUPPORT_TOLERANCE = 0.01       # m: an object's lowest point this near the table, or another object, is held
PENETRATION_TOLERANCE = 0.005  # m of overlap two objects' hulls may have (contacts, rounding)


def _directions(n: int = 256) -> np.ndarray:
    """``n`` unit directions spread over the sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    r, phi = np.sqrt(1 - z * z), math.pi * (1 + 5 ** 0.5) * k
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


SPREAD = _directions()


def _normals(points: np.ndarray) -> np.ndarray:
    try:
        return ConvexHull(points).equations[:, :3]
    except Exception:   # a flat or degenerate hull: the spread directions alone
        return np.zeros((0, 3))


def penetration(a: np.ndarray, b: np.ndarray) -> float:
    """How deep two convex hulls overlap (m; 0 when apart): the least overlap of their extents
    along the candidate directions, an upper bound of the exact depth that meets it for faces."""
    directions = np.vstack([SPREAD, _normals(a), _normals(b)])
    pa, pb = a @ directions.T, b @ directions.T
    overlap = np.minimum(pa.max(axis=0) - pb.min(axis=0), pb.max(axis=0) - pa.min(axis=0))
    return max(float(overlap.min()), 0.0)


def _on_table(xy: np.ndarray, table: dict[str, Any]) -> bool:
    T = pose_matrix(table["pose"]["position"], table["pose"]["quaternion"])
    local = np.linalg.inv(T) @ np.array([xy[0], xy[1], T[2, 3], 1.0])
    half = np.asarray(table["size"], np.float64) / 2
    return bool(np.all(np.abs(local[:2]) <= half))


def arrangement_problem(scene: dict[str, Any], source: str = "scene") -> str | None:
    """What makes the scene's arrangement impossible, naming the object and its field, or None."""
    table, objects = scene["table"], scene["objects"]
    top = float(table["pose"]["position"][2] + table["height"])
    hulls = [transform_points(pose_matrix(o["pose"]["position"], o["pose"]["quaternion"]), convex_vertices(o))
             for o in objects]
    for i, (o, hull) in enumerate(zip(objects, hulls)):
        where = f"{source}: objects[{i}] ({o['name']}).pose.position"
        centre = hull.mean(axis=0)
        if not _on_table(centre[:2], table):
            return f"{where}: {np.round(centre[:2], 3).tolist()} is off the table top"
        lowest = float(hull[:, 2].min())
        if lowest - top > SUPPORT_TOLERANCE and all(
                gjk_distance(hull, other) > SUPPORT_TOLERANCE for j, other in enumerate(hulls) if j != i):
            return (f"{where}: nothing holds it up (its lowest point {100 * (lowest - top):.1f} cm above the table, "
                    f"more than {100 * SUPPORT_TOLERANCE:g} cm from every object)")
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            depth = penetration(hulls[i], hulls[j])
            if depth > PENETRATION_TOLERANCE:
                return (f"{source}: objects[{j}] ({objects[j]['name']}).pose: it and objects[{i}] "
                        f"({objects[i]['name']}) overlap by {100 * depth:.1f} cm (at most "
                        f"{100 * PENETRATION_TOLERANCE:g} cm: objects touch, they do not pass through each other)")
    return None
