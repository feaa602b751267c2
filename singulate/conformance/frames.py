"""Requests that make the robot publish a frame (reset, capture, execute), and what a frame from
the robot must be (docs/protocol.md, ``singulate/frame``)."""

from __future__ import annotations

import numpy as np
import zenoh

from shared.client import RequestError
from shared.keys import Keys
from shared.messages import ACK, FRAME
from shared.robot import pr2
from shared.wire import Schema, WireError
from singulate.conformance.common import LIMITS, Body, Tap, call

DEPTH_RANGE = (0.5, 4.5)   # m: valid depth; every other pixel is 0 (or NaN)
HOME_TOL = 0.05            # rad an arm joint may be off its home pose in a frame


def framed(session: zenoh.Session, keys: Keys, key: str, payload: bytes, reply: Schema = ACK,
           timeout: float | None = None) -> tuple[Body | None, Body | None, str]:
    """(reply to the request, the frame it names as published on NS/robot/frame, what went wrong)."""
    with Tap(session, keys.frame, FRAME) as frames:
        try:
            answer = call(session, key, payload, reply, timeout)
        except (RequestError, WireError) as exc:
            return None, None, str(exc)
        if reply is ACK and not answer["ok"]:
            return answer, None, f"the ack is not ok: {answer.get('error')}"
        if not answer.get("frame_id"):
            return answer, None, "the reply names no frame"
        frame = frames.by_frame(answer["frame_id"])
        if frame is None:
            bad = f" ({len(frames.invalid)} invalid: {frames.invalid[0][:200]})" if frames.invalid else ""
            return answer, None, f"no frame {answer['frame_id']} on {keys.frame} in {LIMITS.answer_s:.0f} s{bad}"
        return answer, frame, ""


def arm_state(frame: Body, arm: str) -> np.ndarray | None:
    """The arm's 7 joint positions (chain order) in a frame, or None if the frame lacks one."""
    joints = dict(zip(frame["joint_names"], frame["joint_positions"].tolist()))
    names = pr2.arm_joints(arm)
    return np.array([joints[n] for n in names]) if set(names) <= set(joints) else None


def off_home(frame: Body) -> float:
    """The largest distance (rad) of an arm joint from its home pose; inf if one is missing."""
    worst = 0.0
    for arm in pr2.ARMS:
        q = arm_state(frame, arm)
        if q is None:
            return float("inf")
        worst = max(worst, float(np.abs(np.angle(np.exp(1j * (q - pr2.home_pose(arm))))).max()))
    return worst


def _camera_problems(frame: Body) -> list[str]:
    K, T = frame["K"], frame["T_base_camera"]
    problems = []
    if not (np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 0] > 0 and K[1, 1] > 0):
        problems.append(f"K {np.round(K, 2).tolist()} is not a pinhole matrix")
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0 and np.allclose(T[3], [0, 0, 0, 1])):
        problems.append("T_base_camera is not a rigid transform")
    return problems


def frame_problems(frame: Body, scene: str, context: Body | None = None) -> list[str]:
    """What is wrong with a robot's frame of ``scene`` taken after a request with ``context``."""
    problems = [] if frame["scene"] == scene else [f"scene {frame['scene']!r}, not {scene!r}"]
    got = frame.get("context") or {}
    if context and any(got.get(k) != v for k, v in context.items()):
        problems.append(f"context {got} is not the request's {context}")
    problems += _camera_problems(frame)
    depth = frame["depth"]
    finite = np.isfinite(depth)
    valid = finite & (depth != 0)
    stray = valid & ((depth < DEPTH_RANGE[0]) | (depth > DEPTH_RANGE[1]))
    if stray.any():
        problems.append(f"{int(stray.sum())} depth pixels outside {DEPTH_RANGE} m that are not 0")
    if valid.mean() < 0.1:
        problems.append(f"only {100 * valid.mean():.0f} % of the depth is valid")
    if off_home(frame) > HOME_TOL:
        problems.append(f"the arms are not at home (an arm joint {off_home(frame):.3f} rad off, or missing)")
    return problems
