"""The PR2's collision geometry as the planner sees it: spheres on the moving arm, exact
cylinders and boxes against the table plane, boxes for the body, both in base_footprint.

The shapes enclose the links of ``shared.robot.pr2``'s URDF (the simulated PR2): the upper arm
and forearm cylinders, the palm and the closed fingers. The gripper (palm and fingers) is the
*tool*: it may touch the cloud while pushing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.robot import pr2


def _along(xs: np.ndarray, y: float = 0.0) -> np.ndarray:
    return np.column_stack([xs, np.full(len(xs), y)])


# link -> ((x, y) of sphere centres in the link's frame, radius): each set covers its link's shape
_SPHERES = {
    "upper_arm": (_along(np.linspace(0.07, 0.33, 5)), 0.068),   # cylinder r 0.06, x 0.07 .. 0.33
    "forearm": (_along(np.linspace(0.05, 0.27, 5)), 0.058),     # cylinder r 0.05, x 0.05 .. 0.27
    "palm": (np.vstack([_along(np.array([0.025, 0.06, 0.095]), y) for y in (-0.02, 0.02)]),
             0.04),                                              # box 0.10 x 0.08 x 0.06 at x 0.06
    "fingers": (_along(np.arange(0.115, 0.19, 0.01)), 0.022),   # box 0.08 x 0.035 x 0.025 at x 0.15
}
LINK_OF = {"upper_arm": 0, "forearm": 1, "palm": 2, "fingers": 2}  # index into pr2.arm_frames
TOOL_PARTS = ("palm", "fingers")
# exact shapes for the table: cylinders (x from, x to, radius) and boxes (centre x, half sizes)
_CYLINDERS = {"upper_arm": (0.07, 0.33, 0.06), "forearm": (0.05, 0.27, 0.05)}
_BOXES = {"palm": (0.06, (0.05, 0.04, 0.03)), "fingers": (0.15, (0.04, 0.0175, 0.0125))}


PARTS = tuple(_SPHERES)
SPHERE_LINK = np.concatenate([np.full(len(x), LINK_OF[name]) for name, (x, _) in _SPHERES.items()])
SPHERE_XY = np.concatenate([xy for xy, _ in _SPHERES.values()])
SPHERE_PART = np.concatenate([np.full(len(x), i) for i, (x, _) in enumerate(_SPHERES.values())])
SPHERE_RADII = np.concatenate([np.full(len(x), r) for x, r in _SPHERES.values()])
TOOL_MASK = np.isin(SPHERE_PART, [PARTS.index(p) for p in TOOL_PARTS])
CYLINDER_PARTS = tuple(_CYLINDERS)
CYLINDER_LINK = np.array([LINK_OF[n] for n in _CYLINDERS])
CYLINDER_ENDS = np.array([(x0, x1) for x0, x1, _ in _CYLINDERS.values()])
CYLINDER_RADII = np.array([r for _, _, r in _CYLINDERS.values()])
BOX_PARTS = tuple(_BOXES)
BOX_CENTRE_X = np.array([cx for cx, _ in _BOXES.values()])
BOX_HALVES = np.array([h for _, h in _BOXES.values()])  # both boxes are on the gripper (link 2)


def sphere_centres(origins: np.ndarray, x_axes: np.ndarray, y_axes: np.ndarray) -> np.ndarray:
    """(n, 3) sphere centres from the (3, 3) link origins, x and y axes (rows: upper, fore, gripper)."""
    return (origins[SPHERE_LINK] + SPHERE_XY[:, :1] * x_axes[SPHERE_LINK]
            + SPHERE_XY[:, 1:] * y_axes[SPHERE_LINK])


def table_clearances(origins: np.ndarray, x_axes: np.ndarray, gripper: np.ndarray, normal: np.ndarray,
                     offset: float) -> np.ndarray:
    """Lowest height above the plane ``normal . p + offset = 0`` of the upper arm and forearm
    cylinders, then the palm and finger boxes (m), in the order CYLINDER_PARTS + BOX_PARTS."""
    base = origins @ normal + offset
    up = x_axes @ normal
    ends = base[CYLINDER_LINK, None] + CYLINDER_ENDS * up[CYLINDER_LINK, None]
    tilt = np.sqrt(np.maximum(0.0, 1.0 - up[CYLINDER_LINK] ** 2))
    cylinders = ends.min(axis=1) - CYLINDER_RADII * tilt
    boxes = base[2] + BOX_CENTRE_X * up[2] - BOX_HALVES @ np.abs(normal @ gripper)
    return np.concatenate([cylinders, boxes])


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes: rotation (B, 3, 3) whose columns are the box axes, centres, half sizes."""
    rotations: np.ndarray
    centres: np.ndarray
    halves: np.ndarray
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        # p -> every box's local coordinates in one product: p @ axes - local centres
        object.__setattr__(self, "_axes", np.concatenate(list(self.rotations), axis=1))
        object.__setattr__(self, "_local_centres", np.einsum("bj,bji->bi", self.centres, self.rotations).ravel())
        object.__setattr__(self, "_flat_halves", self.halves.ravel())

    def distances(self, points: np.ndarray) -> np.ndarray:
        """(n, B) distance from each point to each box (0 inside)."""
        local = points @ self._axes - self._local_centres
        outside = np.maximum(np.abs(local) - self._flat_halves, 0.0).reshape(len(points), -1, 3)
        return np.sqrt((outside * outside).sum(axis=2))


def body_boxes(arm: str, joints: dict[str, float]) -> Boxes:
    """Boxes around what the moving ``arm`` must not hit: base, torso, head, both shoulders, and
    the other arm's links at their positions in ``joints``."""
    q = {**pr2.default_joint_positions(), **joints}
    torso = pr2.torso_lift(q)
    top = pr2.BASE_LINK_Z + pr2.TORSO_ORIGIN[2] + torso   # torso_lift_link origin height
    x0 = pr2.TORSO_ORIGIN[0]
    rotations, centres, halves, names = [], [], [], []

    def add(name: str, R: np.ndarray, c: np.ndarray, h: tuple[float, float, float]) -> None:
        names.append(name)
        rotations.append(R)
        centres.append(np.asarray(c, dtype=np.float64))
        halves.append(h)

    eye = np.eye(3)
    add("base", eye, [0.0, 0.0, pr2.BASE_LINK_Z + 0.10], (0.334, 0.334, 0.15))
    add("torso", eye, [x0 - 0.10, 0.0, top - 0.08], (0.15, 0.28, 0.31))
    add("head", eye, [x0 + 0.03, 0.0, top + 0.43], (0.13, 0.17, 0.12))
    for side in pr2.ARMS:
        pan = q[pr2.arm_joints(side)[0]]
        sign = 1.0 if side == "left" else -1.0
        Rz = np.array([[math.cos(pan), -math.sin(pan), 0.0], [math.sin(pan), math.cos(pan), 0.0], [0.0, 0.0, 1.0]])
        add(f"{side}_shoulder", Rz, [x0, sign * pr2.SHOULDER_Y, top - 0.12], (0.11, 0.10, 0.21))
    other = "right" if arm == "left" else "left"
    frames = pr2.arm_frames(other, [q[n] for n in pr2.arm_joints(other)], torso)
    for name, (x_from, x_to, r) in _CYLINDERS.items():
        R, origin = frames[LINK_OF[name]]
        add(f"{other}_{name}", R, origin + R[:, 0] * (x_from + x_to) / 2, ((x_to - x_from) / 2 + r, r, r))
    R, wrist = frames[2]
    add(f"{other}_gripper", R, wrist + R[:, 0] * 0.095, (0.095, 0.04, 0.03))
    return Boxes(np.stack(rotations), np.stack(centres), np.array(halves), tuple(names))


def self_check_mask(arm: str, boxes: Boxes) -> np.ndarray:
    """(n_spheres, B) which sphere-box pairs count as self collision.

    The upper arm's first spheres sit in the shoulder joint, so only the distal ones are checked,
    and never against the arm's own shoulder.
    """
    mask = np.ones((len(SPHERE_RADII), len(boxes.names)), bool)
    own_shoulder = boxes.names.index(f"{arm}_shoulder")
    upper = np.flatnonzero(SPHERE_PART == PARTS.index("upper_arm"))
    mask[upper[:3], :] = False
    mask[upper, own_shoulder] = False
    return mask
