"""The project's PR2: a URDF written from the kinematic numbers of the PR2 description.

Kinematics (joint origins, axes, limits, efforts, velocities, masses) are the PR2's own (see
``../shared/reference/pr2.md``); collision and visual geometry are primitives of roughly the
PR2's size. The grippers are closed and serve as pushing tools. A Kinect v2-like RGB-D camera
sits on the head plate. Frames follow ROS: x forward, y left, z up; ``base_footprint`` is the
robot's odometry frame on the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ARMS = ("left", "right")
ARM_JOINT_SUFFIXES = (
    "shoulder_pan_joint", "shoulder_lift_joint", "upper_arm_roll_joint", "elbow_flex_joint",
    "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint",
)
BODY_JOINTS = ("torso_lift_joint", "head_pan_joint", "head_tilt_joint")
CAMERA_LINK = "head_camera_link"            # x forward, y left, z up (SAPIEN mounts cameras so)
CAMERA_OPTICAL_FRAME = "head_camera_optical_frame"  # x right, y down, z forward
CAMERA_MOUNT_XYZ = (0.02, 0.0, 0.06)        # on head_plate_frame: our Kinect v2 mount

# the arm chain's joint origins (pr2_description), shared by the URDF and the forward kinematics
BASE_LINK_Z = 0.051
TORSO_ORIGIN = (-0.05, 0.0, 0.739675)
SHOULDER_Y = 0.188          # shoulder_pan origin on the torso, +y left arm, -y right arm
SHOULDER_LIFT_X = 0.1
ELBOW_X = 0.4
WRIST_X = 0.321
TOOL_X = 0.18


def prefix(arm: str) -> str:
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    return arm[0]


def arm_joints(arm: str) -> list[str]:
    return [f"{prefix(arm)}_{s}" for s in ARM_JOINT_SUFFIXES]


def tool_frame(arm: str) -> str:
    return f"{prefix(arm)}_gripper_tool_frame"


@dataclass(frozen=True)
class JointLimit:
    lower: float
    upper: float
    effort: float
    velocity: float

    @property
    def continuous(self) -> bool:
        return math.isinf(self.lower)


_INF = math.inf
_LEFT_LIMITS = {
    "shoulder_pan_joint": JointLimit(-0.7146, 2.2854, 30.0, 2.088),
    "shoulder_lift_joint": JointLimit(-0.5236, 1.3963, 30.0, 2.082),
    "upper_arm_roll_joint": JointLimit(-0.8, 3.9, 30.0, 3.27),
    "elbow_flex_joint": JointLimit(-2.3213, 0.0, 30.0, 3.3),
    "forearm_roll_joint": JointLimit(-_INF, _INF, 30.0, 3.6),
    "wrist_flex_joint": JointLimit(-2.18, 0.0, 10.0, 3.078),
    "wrist_roll_joint": JointLimit(-_INF, _INF, 10.0, 3.6),
}


def _arm_limits(arm: str) -> dict[str, JointLimit]:
    limits = dict(_LEFT_LIMITS)
    if arm == "right":  # the right arm mirrors y: pan and upper-arm roll limits flip sign
        for name in ("shoulder_pan_joint", "upper_arm_roll_joint"):
            lim = limits[name]
            limits[name] = JointLimit(-lim.upper, -lim.lower, lim.effort, lim.velocity)
    return {f"{prefix(arm)}_{k}": v for k, v in limits.items()}


JOINT_LIMITS: dict[str, JointLimit] = {
    "torso_lift_joint": JointLimit(0.0, 0.33, 10000.0, 0.013),
    "head_pan_joint": JointLimit(-3.007, 3.007, 6.0, 6.0),
    "head_tilt_joint": JointLimit(-0.471, 1.396, 25.0, 5.0),
    **_arm_limits("left"),
    **_arm_limits("right"),
}

# Body pose during a trial: torso partly raised, head looking down at the table in front.
BODY_POSE = {"torso_lift_joint": 0.10, "head_pan_joint": 0.0, "head_tilt_joint": 0.68}

# Home: each arm raised out to its side, forearm folded back, out of the head camera's view.
HOME_POSE = {
    "left": [1.70, -0.30, 0.0, -1.90, 0.0, -0.60, 0.0],
    "right": [-1.70, -0.30, 0.0, -1.90, 0.0, -0.60, 0.0],
}


def home_pose(arm: str) -> np.ndarray:
    return np.array(HOME_POSE[arm], dtype=np.float64)


def torso_lift(joints: dict[str, float]) -> float:
    """The torso lift of a joint state (the body pose's when the state leaves it out)."""
    return float(joints.get("torso_lift_joint", BODY_POSE["torso_lift_joint"]))


def default_joint_positions() -> dict[str, float]:
    q = dict(BODY_POSE)
    for arm in ARMS:
        q.update(zip(arm_joints(arm), HOME_POSE[arm]))
    return q


# ------------------------------------------------------------------ URDF


def _box_inertia(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    return (m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12)


def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="{rpy[0]:.6g} {rpy[1]:.6g} {rpy[2]:.6g}"/>'


def _geometry(kind: str, dims: tuple[float, ...]) -> str:
    if kind == "box":
        return f'<geometry><box size="{dims[0]:.6g} {dims[1]:.6g} {dims[2]:.6g}"/></geometry>'
    return f'<geometry><cylinder radius="{dims[0]:.6g}" length="{dims[1]:.6g}"/></geometry>'


_ALONG_X = (0.0, math.pi / 2, 0.0)  # turns a URDF cylinder (z axis) to lie along x


@dataclass(frozen=True)
class Shape:
    kind: str                 # box | cylinder
    dims: tuple[float, ...]   # box: size xyz; cylinder: radius, length
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _link(name: str, mass: float, shapes: tuple[Shape, ...] = (), color: str = "0.75 0.75 0.78 1",
          com: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> str:
    extent = shapes[0].dims if shapes and shapes[0].kind == "box" else (0.1, 0.1, 0.1)
    ixx, iyy, izz = _box_inertia(mass, *extent[:3]) if len(extent) >= 3 else _box_inertia(mass, 0.1, 0.1, 0.1)
    parts = [f'<link name="{name}">',
             f'<inertial>{_origin(com)}<mass value="{mass:.6g}"/>'
             f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>']
    for s in shapes:
        geo = _geometry(s.kind, s.dims)
        material = f'<material name="{name}_mat"><color rgba="{color}"/></material>'
        parts.append(f'<visual>{_origin(s.xyz, s.rpy)}{geo}{material}</visual>')
        parts.append(f'<collision>{_origin(s.xyz, s.rpy)}{geo}</collision>')
    parts.append("</link>")
    return "".join(parts)


def _joint(name: str, kind: str, parent: str, child: str, xyz=(0.0, 0.0, 0.0),
           rpy=(0.0, 0.0, 0.0), axis=None) -> str:
    parts = [f'<joint name="{name}" type="{kind}">', _origin(xyz, rpy),
             f'<parent link="{parent}"/><child link="{child}"/>']
    if axis is not None:
        parts.append(f'<axis xyz="{axis[0]} {axis[1]} {axis[2]}"/>')
    lim = JOINT_LIMITS.get(name)
    if lim is not None:
        if lim.continuous:
            parts.append(f'<limit effort="{lim.effort}" velocity="{lim.velocity}"/>')
        else:
            parts.append(f'<limit lower="{lim.lower}" upper="{lim.upper}" effort="{lim.effort}" '
                         f'velocity="{lim.velocity}"/>')
    parts.append("</joint>")
    return "".join(parts)


def _arm(arm: str) -> list[str]:
    p = prefix(arm)
    side = 1.0 if arm == "left" else -1.0
    dark, light = "0.25 0.25 0.28 1", "0.8 0.8 0.82 1"
    xml = [
        _link(f"{p}_shoulder_pan_link", 25.8, (Shape("box", (0.22, 0.2, 0.42), (0.0, 0.0, -0.12)),), dark),
        _joint(f"{p}_shoulder_pan_joint", "revolute", "torso_lift_link", f"{p}_shoulder_pan_link",
               (0.0, side * SHOULDER_Y, 0.0), axis=(0, 0, 1)),
        _link(f"{p}_shoulder_lift_link", 2.75, (Shape("cylinder", (0.08, 0.14), rpy=(math.pi / 2, 0, 0)),), dark),
        _joint(f"{p}_shoulder_lift_joint", "revolute", f"{p}_shoulder_pan_link", f"{p}_shoulder_lift_link",
               (SHOULDER_LIFT_X, 0.0, 0.0), axis=(0, 1, 0)),
        _link(f"{p}_upper_arm_roll_link", 0.1),
        _joint(f"{p}_upper_arm_roll_joint", "revolute", f"{p}_shoulder_lift_link", f"{p}_upper_arm_roll_link",
               axis=(1, 0, 0)),
        _link(f"{p}_upper_arm_link", 6.02, (Shape("cylinder", (0.06, 0.26), (0.2, 0.0, 0.0), _ALONG_X),), light,
              com=(0.2, 0.0, 0.0)),
        _joint(f"{p}_upper_arm_joint", "fixed", f"{p}_upper_arm_roll_link", f"{p}_upper_arm_link"),
        _link(f"{p}_elbow_flex_link", 1.90),
        _joint(f"{p}_elbow_flex_joint", "revolute", f"{p}_upper_arm_link", f"{p}_elbow_flex_link",
               (ELBOW_X, 0.0, 0.0), axis=(0, 1, 0)),
        _link(f"{p}_forearm_roll_link", 0.1),
        _joint(f"{p}_forearm_roll_joint", "continuous", f"{p}_elbow_flex_link", f"{p}_forearm_roll_link",
               axis=(1, 0, 0)),
        _link(f"{p}_forearm_link", 2.58, (Shape("cylinder", (0.05, 0.22), (0.16, 0.0, 0.0), _ALONG_X),), light,
              com=(0.16, 0.0, 0.0)),
        _joint(f"{p}_forearm_joint", "fixed", f"{p}_forearm_roll_link", f"{p}_forearm_link"),
        _link(f"{p}_wrist_flex_link", 0.61),
        _joint(f"{p}_wrist_flex_joint", "revolute", f"{p}_forearm_link", f"{p}_wrist_flex_link",
               (WRIST_X, 0.0, 0.0), axis=(0, 1, 0)),
        _link(f"{p}_wrist_roll_link", 0.1),
        _joint(f"{p}_wrist_roll_joint", "continuous", f"{p}_wrist_flex_link", f"{p}_wrist_roll_link",
               axis=(1, 0, 0)),
        # palm plus closed fingers: one box from the wrist to just past the tool frame
        _link(f"{p}_gripper_palm_link", 0.58 + 0.2,
              (Shape("box", (0.10, 0.08, 0.06), (0.06, 0.0, 0.0)),
               Shape("box", (0.08, 0.035, 0.025), (0.15, 0.0, 0.0))), dark, com=(0.08, 0.0, 0.0)),
        _joint(f"{p}_gripper_palm_joint", "fixed", f"{p}_wrist_roll_link", f"{p}_gripper_palm_link"),
        _link(tool_frame(arm), 0.01),
        _joint(f"{p}_gripper_tool_joint", "fixed", f"{p}_gripper_palm_link", tool_frame(arm), (TOOL_X, 0.0, 0.0)),
    ]
    return xml


def urdf() -> str:
    """The PR2 as URDF text (root link ``base_footprint``)."""
    white, grey = "0.9 0.9 0.9 1", "0.35 0.35 0.38 1"
    xml = [
        '<?xml version="1.0"?>', '<robot name="pr2">',
        _link("base_footprint", 0.01),
        _link("base_link", 116.0, (Shape("box", (0.668, 0.668, 0.30), (0.0, 0.0, 0.10)),), grey),
        _joint("base_footprint_joint", "fixed", "base_footprint", "base_link", (0.0, 0.0, BASE_LINK_Z)),
        _link("torso_lift_link", 36.2, (Shape("box", (0.30, 0.56, 0.62), (-0.10, 0.0, -0.08)),), white,
              com=(-0.10, 0.0, -0.08)),
        _joint("torso_lift_joint", "prismatic", "base_link", "torso_lift_link", TORSO_ORIGIN,
               axis=(0, 0, 1)),
        _link("head_pan_link", 1.0, (Shape("box", (0.12, 0.16, 0.10), (0.0, 0.0, 0.05)),), grey),
        _joint("head_pan_joint", "revolute", "torso_lift_link", "head_pan_link", (-0.01707, 0.0, 0.38145),
               axis=(0, 0, 1)),
        _link("head_tilt_link", 1.0, (Shape("box", (0.16, 0.30, 0.10), (0.0, 0.0, 0.02)),), white),
        _joint("head_tilt_joint", "revolute", "head_pan_link", "head_tilt_link", (0.068, 0.0, 0.0), axis=(0, 1, 0)),
        _link("head_plate_frame", 0.01),
        _joint("head_plate_frame_joint", "fixed", "head_tilt_link", "head_plate_frame", (0.0232, 0.0, 0.0645)),
        _link(CAMERA_LINK, 0.2, (Shape("box", (0.06, 0.25, 0.07)),), grey),
        _joint("head_camera_joint", "fixed", "head_plate_frame", CAMERA_LINK, CAMERA_MOUNT_XYZ),
        _link(CAMERA_OPTICAL_FRAME, 0.01),
        _joint("head_camera_optical_joint", "fixed", CAMERA_LINK, CAMERA_OPTICAL_FRAME,
               rpy=(-math.pi / 2, 0.0, -math.pi / 2)),
    ]
    for arm in ARMS:
        xml += _arm(arm)
    xml.append("</robot>")
    return "\n".join(xml)


# Rotation from the camera link (x forward, y left, z up) to the optical frame (x right, y down,
# z forward): columns are the optical axes expressed in the link frame.
LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


# ------------------------------------------------------------------ forward kinematics


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def arm_frames(arm: str, q: "np.ndarray | list[float]", torso: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R, origin) in base_footprint of the upper arm (at the shoulder), forearm (at the elbow) and
    gripper (at the wrist, x along the fingers) of an arm at joint positions ``q`` (7, chain order).

    The frames are those of upper_arm_link, forearm_link and gripper_palm_link; the tool frame is at
    ``gripper origin + R[:, 0] * TOOL_X``.
    """
    side = 1.0 if arm == "left" else -1.0
    pan = np.array([TORSO_ORIGIN[0], side * SHOULDER_Y, BASE_LINK_Z + TORSO_ORIGIN[2] + torso])
    R = _rot("z", q[0])
    shoulder = pan + R[:, 0] * SHOULDER_LIFT_X
    R = R @ _rot("y", q[1]) @ _rot("x", q[2])
    upper = (R, shoulder)
    elbow = shoulder + R[:, 0] * ELBOW_X
    R = R @ _rot("y", q[3]) @ _rot("x", q[4])
    fore = (R, elbow)
    wrist = elbow + R[:, 0] * WRIST_X
    R = R @ _rot("y", q[5]) @ _rot("x", q[6])
    return [upper, fore, (R, wrist)]


def tool_pose(arm: str, q: "np.ndarray | list[float]", torso: float) -> np.ndarray:
    """(4, 4) pose of the arm's tool frame in base_footprint."""
    R, wrist = arm_frames(arm, q, torso)[2]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, wrist + R[:, 0] * TOOL_X
    return T


def arm_keypoints(arm: str, joints: dict[str, float]) -> dict[str, np.ndarray]:
    """base_footprint positions of the shoulder, elbow, wrist and tool frame of an arm.

    ``joints`` maps joint names to positions; missing ones take the home / body pose.
    """
    q = {**default_joint_positions(), **joints}
    (_, shoulder), (_, elbow), (R, wrist) = arm_frames(arm, [q[n] for n in arm_joints(arm)], q["torso_lift_joint"])
    return {"shoulder": shoulder, "elbow": elbow, "wrist": wrist, "tool": wrist + R[:, 0] * TOOL_X}


# radius of a capsule around each arm segment that holds the link geometry above
_SEGMENT_RADII = (("shoulder", "elbow", 0.08), ("elbow", "wrist", 0.06), ("wrist", "tool", 0.055))


def arm_capsules(joints: dict[str, float]) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(start, end, radius) capsules in base_footprint that enclose both arms' links."""
    capsules = []
    for arm in ARMS:
        k = arm_keypoints(arm, joints)
        capsules += [(k[a], k[b], r) for a, b, r in _SEGMENT_RADII]
    return capsules


def reported_arm_capsules(joints: dict[str, float]) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """``arm_capsules`` of a frame's joints when the robot reports every arm joint; otherwise none.
    A robot that reports its arms gets them masked out of perception and planning; one that does
    not (a replacement driver), nothing."""
    if set(arm_joints("left") + arm_joints("right")) <= set(joints):
        return arm_capsules(joints)
    return []
