"""The referee's rules, as pure functions: the push budget and the singulation check.

The check uses simulator ground truth, which only the referee sees: every pair of objects must
be at least ``SUCCESS_DISTANCE`` apart, measured between the objects' collision surfaces (every
collision shape is convex, so this is an exact convex-hull distance), and no object may have
fallen off the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.geometry import convex_distance, convex_vertices, pose_matrix, transform_points

SUCCESS_DISTANCE = 0.03   # m, the paper's 3 cm
FALLEN_DEPTH = 0.05       # m: an object whose centre is this far below the table top fell off
BUDGET_FACTOR = 1.3


def push_budget(n_objects: int) -> int:
    """The paper's n_pushes = floor(1.3 n_o) + 1."""
    return math.floor(BUDGET_FACTOR * n_objects + 1e-9) + 1


@dataclass(frozen=True)
class Check:
    min_distance: float           # m, smallest surface distance over all pairs (inf for one object)
    closest: tuple[str, str] | None
    off_table: tuple[str, ...]    # objects that fell off the table
    success: bool


def pairwise_distances(objects: list[dict[str, Any]], specs: dict[str, dict[str, Any]]) -> np.ndarray:
    """Surface distances between every pair of ground-truth objects (name, position, quaternion),
    with their shapes from the scene's ``specs`` by name."""
    hulls = [transform_points(pose_matrix(o["position"], o["quaternion"]), convex_vertices(specs[o["name"]]))
             for o in objects]
    n = len(hulls)
    dist = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            dist[i, j] = dist[j, i] = convex_distance(hulls[i], hulls[j])
    return dist


def check_singulation(objects: list[dict[str, Any]], specs: dict[str, dict[str, Any]], table_top: float,
                      threshold: float = SUCCESS_DISTANCE) -> Check:
    dist = pairwise_distances(objects, specs)
    off = tuple(o["name"] for o in objects if float(o["position"][2]) < table_top - FALLEN_DEPTH)
    if len(objects) < 2:
        return Check(math.inf, None, off, not off)
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    d = float(dist[i, j])
    return Check(d, (objects[i]["name"], objects[j]["name"]), off, d >= threshold and not off)
