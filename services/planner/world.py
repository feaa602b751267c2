"""The collision world from sensing: the table plane and the frame's cloud (a k-d tree of it).

Nothing here reads simulator ground truth: a real robot's depth image, camera pose and joint
state build the same world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from services.planner.config import PlannerConfig
from shared.geometry import Capsule, back_project, inside_convex, near_capsules

FAR = 0.12  # m: a clearance reported for anything farther from the cloud (only nearness matters)


class PlanningError(ValueError):
    """The inputs of a plan request cannot be used (bad depth, plane, or joint state)."""


class Clearance:
    """Exact distance from query points to the nearest cloud point (a k-d tree), capped at FAR.
    The cloud samples surfaces every few millimetres; the checker's margin covers the gaps."""

    def __init__(self, points: np.ndarray):
        self._tree = cKDTree(points) if len(points) else None

    def near(self, centre: np.ndarray, radius: float) -> np.ndarray:
        """(k, 3) the cloud points within ``radius`` of ``centre``."""
        if self._tree is None:
            return np.zeros((0, 3))
        return self._tree.data[self._tree.query_ball_point(centre, radius)]

    def near_box(self, centre: np.ndarray, R: np.ndarray, halves: np.ndarray, margin: float) -> np.ndarray:
        """(k, 3) the cloud points within ``margin`` of the box at ``centre`` with axes ``R`` (columns)
        and half sizes ``halves``: exact."""
        points = self.near(centre, float(np.linalg.norm(halves)) + margin)
        outside = np.maximum(np.abs((points - centre) @ R) - halves, 0.0)
        return points[np.einsum("ij,ij->i", outside, outside) < margin * margin]

    def __call__(self, points: np.ndarray) -> np.ndarray:
        if self._tree is None:
            return np.full(len(points), FAR)
        distance, _ = self._tree.query(points, distance_upper_bound=FAR)
        return np.minimum(distance, FAR)


@dataclass(frozen=True)
class World:
    normal: np.ndarray    # (3,) table plane normal, pointing up
    offset: float         # normal . p + offset = 0 on the table
    hull: np.ndarray      # (M, 2) counter-clockwise xy outline of the table (grown by a margin)
    cloud: np.ndarray     # (n, 3) obstacle points: above the table, not the robot
    field: Clearance      # distance to the cloud

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset

    def push_worlds(self, start: np.ndarray, direction: np.ndarray, length: float, half_width: float,
                    gap: float) -> tuple["World", "World", "World", float]:
        """The worlds of a push: at its start, during it and after it, and the top height of what
        the push moves.

        The points the push moves are those ahead of ``start`` (up to ``length`` plus
        ``half_width``) within ``half_width`` of its line, seen from above. At the start (the
        gripper in the gap behind the object) only those ahead of the fingers' front, ``gap``
        behind the start, are left out: a neighbour beside the gap still counts. During the
        push the points from a quarter of ``half_width`` behind the start are gone (they stay
        ahead of the tool); after it they are predicted ``length`` further on.
        """
        along, corridor = self._corridor(start, direction, length, half_width)
        moved = corridor & (along > -half_width / 4)
        if not moved.any():
            return self, self, self, 0.0
        rest, ahead = self.cloud[~moved], self.cloud[~(corridor & (along > -gap / 2))]
        after = np.vstack([rest, self.cloud[moved] + length * direction])
        top = float(self.height(self.cloud[moved]).max())
        return (self._with(ahead), self._with(rest), self._with(after), top)

    def start_world(self, start: np.ndarray, direction: np.ndarray, length: float, half_width: float,
                    gap: float) -> "World":
        """``push_worlds``' first world alone (the gripper in the gap behind the object)."""
        along, corridor = self._corridor(start, direction, length, half_width)
        ahead = corridor & (along > -gap / 2)
        return self._with(self.cloud[~ahead]) if ahead.any() else self

    def start_view(self, start: np.ndarray, direction: np.ndarray, length: float, half_width: float,
                   gap: float) -> "StartView":
        """What ``start_world`` answers ``push_line`` (cloud points near a box, heights), without a
        tree of its own: the same points, found in this world's tree, less those ahead."""
        return StartView(self, start, direction, length, half_width, gap)

    def _corridor(self, start: np.ndarray, direction: np.ndarray, length: float,
                  half_width: float, points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        along, lateral = self.along_and_across(start, direction, points)
        return along, (along < length + half_width) & (lateral < half_width)

    def along_and_across(self, start: np.ndarray, direction: np.ndarray,
                         points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Each cloud point's (or each of ``points``') distance along the push line from ``start``
        and from the line seen from above (m)."""
        rel = (self.cloud if points is None else points) - start
        along = rel @ direction
        lateral = rel - np.outer(along, direction)
        lateral -= np.outer(lateral @ self.normal, self.normal)
        return along, np.linalg.norm(lateral, axis=1)

    def _with(self, cloud: np.ndarray) -> "World":
        return World(self.normal, self.offset, self.hull, cloud, Clearance(cloud))

    def over_table(self, xy: np.ndarray, reach: np.ndarray | float = 0.0) -> np.ndarray:
        """(n,) whether each xy point is within ``reach`` of the table's outline (or inside it)."""
        return inside_convex(self.hull, xy, margin=-np.max(reach))


class StartView:
    """``World.start_world``'s answers to ``push_line`` from the whole world's tree: ``field.near_box``
    finds the same points (the whole cloud's near the box, less those ahead of the fingers' front)
    and ``height`` is the plane's. Building no tree per push, the counterfactual labeller uses it."""

    def __init__(self, world: World, start: np.ndarray, direction: np.ndarray, length: float, half_width: float,
                 gap: float):
        self.world, self.field = world, self
        self.start, self.direction, self.length, self.half_width, self.gap = start, direction, length, half_width, gap

    def near_box(self, centre: np.ndarray, R: np.ndarray, halves: np.ndarray, margin: float) -> np.ndarray:
        points = self.world.field.near_box(centre, R, halves, margin)
        along, corridor = self.world._corridor(self.start, self.direction, self.length, self.half_width, points)
        return points[~(corridor & (along > -self.gap / 2))]

    def height(self, points: np.ndarray) -> np.ndarray:
        return self.world.height(points)


def check_plane(normal: np.ndarray, offset: float) -> tuple[np.ndarray, float]:
    normal = np.asarray(normal, dtype=np.float64)
    length = float(np.linalg.norm(normal))
    if not np.isfinite(normal).all() or not np.isfinite(offset) or length < 1e-6:
        raise PlanningError(f"table normal {normal.tolist()} / offset {offset} is not a plane")
    normal, offset = normal / length, float(offset) / length
    if normal[2] < 0.5:
        raise PlanningError(f"table normal {normal.round(3).tolist()} does not point up")
    return normal, offset


def check_hull(hull: np.ndarray, margin: float) -> np.ndarray:
    """The hull's xy corners, counter-clockwise, each moved ``margin`` out from the centroid."""
    xy = np.asarray(hull, dtype=np.float64)[:, :2]
    if len(xy) < 3 or not np.isfinite(xy).all():
        raise PlanningError(f"the table hull needs at least 3 finite corners, got {len(xy)}")
    x, y = xy[:, 0], xy[:, 1]
    area = 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))
    if abs(area) < 1e-4:
        raise PlanningError(f"the table hull encloses {area:.2g} m^2: no table")
    xy = xy if area > 0 else xy[::-1]
    away = xy - xy.mean(axis=0)
    return xy + margin * away / np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)


def toward_the_robot(hull_xy: np.ndarray, back_to_x: float) -> np.ndarray:
    """The table's hull run back to ``x = back_to_x`` (counter-clockwise): the head camera does not
    see the table's near edge, which lies under its view, and an arm below the top there would
    hit the table."""
    back = hull_xy.copy()
    back[:, 0] = np.minimum(back[:, 0], back_to_x)
    points = np.vstack([hull_xy, back])
    return points[ConvexHull(points).vertices]


def build_world(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, normal: np.ndarray,
                offset: float, hull: np.ndarray, robot: list[Capsule], config: PlannerConfig) -> World:
    """Obstacles are the valid depth points above the table plane, minus those on the arms; the
    table is the plane within its hull (grown by ``hull_margin``: the hull is what was seen, and
    run back towards the robot to ``table_back_to_x``)."""
    if depth.ndim != 2 or not np.isfinite(K).all() or not np.isfinite(T_base_camera).all():
        raise PlanningError("depth must be (H, W) and K, T_base_camera finite")
    normal, offset = check_plane(normal, offset)
    hull_xy = toward_the_robot(check_hull(hull, config.hull_margin), config.table_back_to_x)
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    points = back_project(depth, K, T_base_camera, config.cloud_stride).reshape(-1, 3)
    points = points[np.isfinite(points[:, 0])]
    height = points @ normal + offset
    keep = (height > config.min_obstacle_height) & (np.linalg.norm(points[:, :2], axis=1) < config.max_obstacle_range)
    points = points[keep]
    if robot and len(points):
        points = points[~near_capsules(points, robot, config.robot_margin)]
    return World(normal, offset, hull_xy, points, Clearance(points))
