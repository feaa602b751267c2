"""The robot's checks that move an arm (only with ``--allow-motion``): small motions of the left
arm near its home pose, each starting from the arm's state in a fresh frame and only when that
is home. The same checks may face a real robot: nothing here goes far from home."""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh

from shared.client import RequestError, request
from shared.keys import Keys
from shared.messages import ABORT_REQUEST, ACK, CAPTURE_REQUEST, EXECUTE_REPLY, EXECUTE_REQUEST
from shared.robot import pr2
from shared.wire import WireError
from singulate.conformance.common import Body, Check, verdict, warn
from singulate.conformance.frames import HOME_TOL, arm_state, framed, off_home

ARM = "left"
LIFT = np.array([0.0, -0.08, 0.0, 0.0, 0.0, 0.0, 0.0])   # rad: the shoulder lifts the arm up, away from the table
OFFSET = LIFT + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2])   # and the wrist rolls
EXECUTE_S = 120.0
HOLD_S = 120.0        # s of the held part an abort cuts short
ABORT_AFTER_S = 1.5   # s after the execute request the aborts begin (the first part lasts 1 s)
STAY_TOL = 0.02       # rad: an arm that "did not move"
# s an abort may take to be answered. simrobot once took 3.6-7.1 s: its physics loop kept the GIL
# from the abort's thread (services/simrobot/sim.py, _let_others_run); since, well under 0.1 s
ABORT_ANSWER_S = 2.0
MOTION_CHECKS = (
    "execute a small motion near home (left shoulder 0.08 rad up, wrist roll 0.2 rad, and back): ok, "
    "a frame after it, the arm home",
    "a point beyond a joint's limit: the part fails before it starts, the arm stays",
    "a segment over the PR2's velocity limits: the part fails before it starts, the arm stays",
    "abort during an execution: answered at once, the execution ends aborted, the arm holds where it stopped",
)


def _part(name: str, times: list[float], *positions: np.ndarray) -> Body:
    return {"name": name, "times": np.array(times, dtype=float), "positions": np.stack(positions)}


def _body(*parts: Body) -> Body:
    return {"arm": ARM, "joint_names": pr2.arm_joints(ARM), "parts": list(parts)}


def _execute(session: zenoh.Session, keys: Keys, body: Body) -> tuple[Body | None, Body | None, str]:
    return framed(session, keys, keys.execute, EXECUTE_REQUEST.encode(body), EXECUTE_REPLY, timeout=EXECUTE_S)


def _at_home(session: zenoh.Session, keys: Keys) -> tuple[np.ndarray | None, str]:
    """The arm's state in a fresh frame, if both arms are home (else no motion is sent)."""
    _, frame, why = framed(session, keys, keys.capture, CAPTURE_REQUEST.encode({}))
    if frame is None:
        return None, f"no frame to start from: {why}"
    if off_home(frame) > HOME_TOL:
        return None, f"the arms are not at home ({off_home(frame):.3f} rad off): no motion sent"
    return arm_state(frame, ARM), ""


def _moved(frame: Body | None, state: np.ndarray) -> float:
    return float(np.abs(arm_state(frame, ARM) - state).max()) if frame is not None else float("nan")


def _small_motion(session: zenoh.Session, keys: Keys, state: np.ndarray) -> Check:
    reply, frame, why = _execute(session, keys, _body(_part("conformance", [0.0, 1.5, 3.0], state, state + OFFSET,
                                                            state)))
    if reply is None:
        return Check(MOTION_CHECKS[0], False, why)
    problems = [] if reply["ok"] else [f"not ok: part {reply.get('failed_part')}: {reply.get('error')}"]
    if frame is None:
        problems.append(why)
    elif off_home(frame) > HOME_TOL:
        problems.append(f"the arm is not back home in the frame after ({off_home(frame):.3f} rad off)")
    return verdict(MOTION_CHECKS[0], problems, f"max tracking error {reply['max_tracking_error']:.3f} rad")


def _refused_part(session: zenoh.Session, keys: Keys, name: str, part: Body, state: np.ndarray) -> Check:
    reply, frame, why = _execute(session, keys, _body(part))
    if reply is None:
        return Check(name, False, why)
    problems = ["it was executed"] if reply["ok"] else []
    if not reply["ok"] and (reply.get("failed_part") != part["name"] or not reply.get("error")):
        problems.append(f"failed_part {reply.get('failed_part')!r} (not {part['name']!r}), "
                        f"error {reply.get('error')!r}")
    if frame is None:
        problems.append(why)
    elif not _moved(frame, state) <= STAY_TOL:
        problems.append(f"the arm moved {_moved(frame, state):.3f} rad")
    return verdict(name, problems, reply.get("error") or "")


def _abort_while(session: zenoh.Session, keys: Keys, running: threading.Thread) -> tuple[list[float], str]:
    """Abort every 0.25 s from ``ABORT_AFTER_S`` until the execution ends: the acks' wall times."""
    running.join(ABORT_AFTER_S)
    waits: list[float] = []
    while running.is_alive() and len(waits) * 0.25 < HOLD_S:
        began = time.perf_counter()
        try:
            ack = request(session, keys.abort, ABORT_REQUEST, {}, ACK, timeout=10.0)
        except (RequestError, WireError) as exc:
            return waits, str(exc)
        if not ack["ok"]:
            return waits, f"abort not ok: {ack.get('error')}"
        waits.append(time.perf_counter() - began)
        running.join(0.25)
    running.join(EXECUTE_S)
    return waits, ""


def _abort_during(session: zenoh.Session, keys: Keys, state: np.ndarray) -> Check:
    name, out = MOTION_CHECKS[3], state + LIFT
    body = _body(_part("out", [0.0, 1.0], state, out), _part("hold", [0.0, HOLD_S], out, out))
    result: dict[str, object] = {}
    running = threading.Thread(target=lambda: result.update(zip(("reply", "frame", "why"),
                                                                _execute(session, keys, body))), daemon=True)
    running.start()
    waits, problem = _abort_while(session, keys, running)
    reply, frame = result.get("reply"), result.get("frame")
    problems = [problem] if problem else []
    if not isinstance(reply, dict):
        return Check(name, False, "; ".join(problems + [str(result.get("why", "the execution never answered"))]))
    if reply["ok"] or reply.get("error") != "aborted":
        problems.append(f"the execution ended ok {reply['ok']}, error {reply.get('error')!r}, not 'aborted'")
    if not waits or max(waits) > ABORT_ANSWER_S:
        problems.append(f"abort answered in {max(waits, default=float('nan')):.1f} s")
    if frame is None:
        _, frame, _ = framed(session, keys, keys.capture, CAPTURE_REQUEST.encode({}))
    held = arm_state(frame, ARM) if isinstance(frame, dict) else None
    if held is not None and np.abs(held - state).max() <= STAY_TOL:
        problems.append("the arm went home: after an abort it must hold where it stopped")
    problems += _back_home(session, keys, held, state)
    return verdict(name, problems, f"aborted; abort answered in {1000 * max(waits, default=0):.0f} ms")


def _back_home(session: zenoh.Session, keys: Keys, held: np.ndarray | None, state: np.ndarray) -> list[str]:
    """Bring the arm from where an abort left it back to ``state`` (no farther than LIFT away)."""
    if held is None or np.abs(held - state).max() > np.abs(LIFT).max() + STAY_TOL:
        return ["the arm's state after the abort is unknown or too far from home: not moved back"]
    reply, frame, why = _execute(session, keys, _body(_part("back", [0.0, 2.0], held, state)))
    if reply is None or not reply["ok"] or frame is None or off_home(frame) > HOME_TOL:
        return [f"the way back home failed: {why or reply}"]
    return []


def motion_checks(session: zenoh.Session, keys: Keys) -> list[Check]:
    """The motion checks, each from a fresh frame whose arms are home."""
    warn(f"conformance --allow-motion: the {ARM} arm of the robot on {keys.namespace} moves now, a little, near "
         "its home pose (shoulder up to 0.08 rad, wrist roll 0.2 rad); if this is a real robot, keep clear")
    limit = pr2.JOINT_LIMITS[pr2.arm_joints(ARM)[1]].lower
    runs = [
        lambda q: _small_motion(session, keys, q),
        lambda q: _refused_part(session, keys, MOTION_CHECKS[1],
                                _part("beyond_limit", [0.0, 3.0], q, q + np.eye(7)[1] * (limit - 0.05 - q[1])), q),
        lambda q: _refused_part(session, keys, MOTION_CHECKS[2],
                                _part("too_fast", [0.0, 0.01], q, q + OFFSET - LIFT), q),
        lambda q: _abort_during(session, keys, q),
    ]
    checks = []
    for name, run in zip(MOTION_CHECKS, runs):
        state, why = _at_home(session, keys)
        checks.append(Check(name, False, why) if state is None else run(state))
    return checks
