"""Is an arm configuration free? Links against the cloud and the table, the arm against the body.

``tool_in_cloud`` says whether the gripper must keep clear of the cloud too (during the reach)
or may touch it (during the push and the retract, where contact is the point). The table counts
only where a part is over the table's hull: beside the table an arm may hang lower.
"""

from __future__ import annotations

import numpy as np

from services.planner.body import (
    BOX_CENTRE_X,
    BOX_HALVES,
    BOX_PARTS,
    CYLINDER_PARTS,
    PARTS,
    SPHERE_PART,
    SPHERE_RADII,
    TOOL_MASK,
    body_boxes,
    self_check_mask,
    sphere_centres,
    table_clearances,
)
from services.planner.config import PlannerConfig
from services.planner.world import World
from shared.robot import pr2

_CLEARANCE_PARTS = CYLINDER_PARTS + BOX_PARTS
_CLEARANCE_SPHERES = [SPHERE_PART == PARTS.index(p) for p in _CLEARANCE_PARTS]
_LINK_SPHERES = ~TOOL_MASK  # the upper arm's and forearm's spheres; the gripper is checked as its boxes


class ArmChecker:
    """``world`` for the arm's links (spheres); ``tool_world`` (default: the same) for the gripper
    (its exact boxes), which near the pushed object must keep clear of its neighbours but may
    touch the object itself."""

    def __init__(self, arm: str, world: World, joints: dict[str, float], config: PlannerConfig,
                 tool_world: World | None = None):
        self.arm, self.world, self.config = arm, world, config
        self.tool_world = tool_world or world
        self.torso = pr2.torso_lift(joints)
        self.boxes = body_boxes(arm, joints)
        self.self_mask = self_check_mask(arm, self.boxes)
        self.cloud_reach = SPHERE_RADII + config.cloud_margin
        self.body_reach = np.where(self.self_mask, SPHERE_RADII[:, None] + config.body_margin, -np.inf)

    def problem(self, q: np.ndarray, tool_in_cloud: bool = True) -> str | None:
        """What makes ``q`` invalid ("table: palm ...", "self: forearm vs torso", "cloud: forearm"),
        or None. The cloud comes last: a "cloud" problem means the table and body are clear."""
        cfg, world = self.config, self.world
        frames = pr2.arm_frames(self.arm, q, self.torso)
        origins = np.array([frames[0][1], frames[1][1], frames[2][1]])
        x_axes = np.array([frames[0][0][:, 0], frames[1][0][:, 0], frames[2][0][:, 0]])
        y_axes = np.array([frames[0][0][:, 1], frames[1][0][:, 1], frames[2][0][:, 1]])
        centres = sphere_centres(origins, x_axes, y_axes)
        heights = table_clearances(origins, x_axes, frames[2][0], world.normal, world.offset)
        low = np.flatnonzero(heights < cfg.table_margin)
        if len(low):
            over = world.over_table(centres[:, :2], SPHERE_RADII.max() + cfg.table_margin)
            for k in low:
                if over[_CLEARANCE_SPHERES[k]].any():
                    return f"table: {_CLEARANCE_PARTS[k]} {100 * heights[k]:.1f} cm above the plane"
        body = self.boxes.distances(centres) < self.body_reach
        if body.any():
            i, j = np.unravel_index(int(np.argmax(body)), body.shape)
            return f"self: {PARTS[SPHERE_PART[i]]} vs {self.boxes.names[j]}"
        short = world.field(centres[_LINK_SPHERES]) < self.cloud_reach[_LINK_SPHERES]
        if short.any():
            return f"cloud: {PARTS[SPHERE_PART[_LINK_SPHERES][np.argmax(short)]]}"
        if tool_in_cloud:
            hit = self._gripper_hit(*frames[2])
            if hit:
                return f"cloud: {hit}"
        return None

    def _gripper_hit(self, R: np.ndarray, wrist: np.ndarray) -> str | None:
        """The gripper's box (palm or fingers, the simulated shapes) that comes within
        ``cloud_margin`` of a cloud point: exact, as the gap behind a pushed object is tight."""
        for name, cx, halves in zip(BOX_PARTS, BOX_CENTRE_X, BOX_HALVES):
            if len(self.tool_world.field.near_box(wrist + R[:, 0] * cx, R, halves, self.config.cloud_margin)):
                return name
        return None

    def valid(self, q: np.ndarray, tool_in_cloud: bool = True) -> bool:
        return self.problem(q, tool_in_cloud) is None


CODE_OF_PROBLEM = {"table": "table_collision", "self": "self_collision", "cloud": "object_collision"}


def problem_code(problem: str) -> str:
    """The refusal code of a checker problem."""
    return CODE_OF_PROBLEM[problem.split(":")[0]]
