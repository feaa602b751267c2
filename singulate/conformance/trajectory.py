"""What a planned trajectory must be (docs/protocol.md, ``singulate/plan_reply``): the arm's 7
joints, parts ``reach``, ``push``, ``retract`` with increasing times, within the PR2's joint and
velocity limits (``shared/robot/pr2.py``), continuous from the frame's joint state back home,
and a push that moves the gripper along the proposal."""

from __future__ import annotations

import numpy as np

from shared.messages import EXECUTE_REQUEST
from shared.robot import pr2
from singulate.conformance.common import Body

PARTS = ("reach", "push", "retract")
JOIN_TOL = 0.02        # rad between the end of one part and the start of the next (and the frame's state)
HOME_TOL = 0.05        # rad from the home pose at the end
PUSH_ANGLE = 20.0      # degrees the gripper's motion in the push may turn from the proposal's direction


def _wrapped(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b, as angles (the continuous joints wrap)."""
    return np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))


def _part_problems(part: Body, names: list[str]) -> list[str]:
    times, q = part["times"], part["positions"]
    where = f"part {part['name']!r}"
    if q.shape != (len(times), len(names)) or len(times) < 2:
        return [f"{where}: positions {list(q.shape)} for {len(times)} times of {len(names)} joints"]
    if times[0] < 0 or (np.diff(times) <= 0).any():
        return [f"{where}: times do not start at >= 0 and increase strictly"]
    problems = []
    for j, name in enumerate(names):
        limit = pr2.JOINT_LIMITS[name]
        if not limit.continuous and (q[:, j].min() < limit.lower - 1e-6 or q[:, j].max() > limit.upper + 1e-6):
            problems.append(f"{where}: {name} reaches {q[:, j].min():.3f} .. {q[:, j].max():.3f}, outside its "
                            f"limits [{limit.lower}, {limit.upper}]")
        speed = float(np.max(np.abs(_wrapped(q[1:, j], q[:-1, j])) / np.diff(times)))
        if speed > limit.velocity * (1 + 1e-6):
            problems.append(f"{where}: {name} at {speed:.2f} rad/s, over its velocity limit {limit.velocity}")
    return problems


def trajectory_problems(traj: Body, joints: dict[str, float]) -> list[str]:
    """What is wrong with a planned trajectory for a frame whose joint state is ``joints``."""
    arm, names, parts = traj["arm"], traj["joint_names"], traj["parts"]
    if sorted(names) != sorted(pr2.arm_joints(arm)):
        return [f"joint_names {names} are not the 7 joints of the {arm} arm"]
    problems = [] if [p["name"] for p in parts] == list(PARTS) else \
        [f"parts {[p['name'] for p in parts]}, not {list(PARTS)}"]
    problems += [text for part in parts for text in _part_problems(part, names)]
    if problems:
        return problems
    try:
        EXECUTE_REQUEST.encode(traj)
    except ValueError as exc:
        problems.append(f"it is not an execute request as is: {exc}")
    state = np.array([joints[n] for n in names])
    if np.abs(_wrapped(parts[0]["positions"][0], state)).max() > JOIN_TOL:
        problems.append("it does not start at the frame's joint state")
    for a, b in zip(parts, parts[1:]):
        if np.abs(_wrapped(b["positions"][0], a["positions"][-1])).max() > JOIN_TOL:
            problems.append(f"part {b['name']!r} does not start where {a['name']!r} ends")
    home = pr2.home_pose(arm)[[pr2.arm_joints(arm).index(n) for n in names]]
    if np.abs(_wrapped(parts[-1]["positions"][-1], home)).max() > HOME_TOL:
        problems.append("it does not end at the arm's home pose")
    return problems


def tool_path(traj: Body, part_name: str, joints: dict[str, float]) -> np.ndarray:
    """(N, 3) positions of the arm's tool frame (base_footprint) through one part."""
    arm, names = traj["arm"], traj["joint_names"]
    order = [names.index(n) for n in pr2.arm_joints(arm)]
    part = next(p for p in traj["parts"] if p["name"] == part_name)
    torso = pr2.torso_lift(joints)
    return np.array([pr2.tool_pose(arm, q[order], torso)[:3, 3] for q in part["positions"]])


def push_problems(traj: Body, joints: dict[str, float], start: np.ndarray, direction: np.ndarray) -> list[str]:
    """The push part moves the gripper along the proposal's direction, from near its start."""
    path = tool_path(traj, "push", joints)
    d = np.array([direction[0], direction[1]]) / np.linalg.norm(direction[:2])
    move = path[-1, :2] - path[0, :2]
    if np.linalg.norm(move) < 0.02:
        return [f"the gripper moves {100 * np.linalg.norm(move):.1f} cm in the push"]
    problems = []
    angle = float(np.degrees(np.arccos(np.clip(move @ d / np.linalg.norm(move), -1, 1))))
    if angle > PUSH_ANGLE:
        problems.append(f"the gripper moves at {angle:.0f} degrees from the push direction")
    offset = path[0, :2] - start[:2]
    across = abs(offset[0] * d[1] - offset[1] * d[0])
    if across > 0.05 or not -0.15 <= float(offset @ d) <= 0.02:
        problems.append(f"the push begins {100 * float(offset @ d):.1f} cm along and {100 * across:.1f} cm across "
                        "the proposal's start")
    return problems
