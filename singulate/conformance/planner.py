"""The planner's checks (docs/protocol.md, ``singulate/plan_request``): on a synthetic frame it
published itself, the planner tries only the positive proposals, by decreasing score, and answers
with a trajectory within the PR2's limits or a refusal with the documented codes; the same request
gets the same answer; bad requests are refused.

The checks publish a synthetic frame on NS/robot/frame: run them on a stack that is not in a trial."""

from __future__ import annotations

import numpy as np
import zenoh

from shared.client import RequestError, request
from shared.keys import Keys
from shared.messages import FRAME, PLAN_REPLY, PLAN_REQUEST
from shared.protocol import FrameIds, positive_threshold, rank_order
from shared.wire import WireError
from singulate.conformance.common import (
    Body,
    Check,
    ask,
    bad_input_checks,
    decode,
    envelope,
    liveliness,
    newer_minor,
    refused,
    verdict,
    wire_array,
)
from singulate.conformance.synthetic import TABLE_HULL, TABLE_Z, synthetic_frame
from singulate.conformance.trajectory import push_problems, trajectory_problems

ROLE = "planner"
PLAN_S = 60.0   # s a planner may take for a request of 4 proposals
# docs/protocol.md, "Refusal codes"
REFUSAL_CODES = ("object_collision", "table_collision", "self_collision", "out_of_reach", "push_blocked",
                 "leaves_workspace", "effort_cap", "time_cap", "arm_not_free", "invalid_proposal")
# proposals on the synthetic frame: two pushes of the tall box (away from the robot, to the left),
# one far beyond the arms' reach, one more
PROPOSALS = {
    "start": np.array([[0.47, 0.12, TABLE_Z + 0.04], [0.50, 0.09, TABLE_Z + 0.04], [1.6, 0.0, TABLE_Z + 0.04],
                       [0.52, -0.13, TABLE_Z + 0.025]]),
    "direction": np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "length": np.array([0.15, 0.15, 0.15, 0.15]),
}
TABLE = {"normal": np.array([0.0, 0.0, 1.0]), "offset": -TABLE_Z, "hull": TABLE_HULL}


def plan_body(frame_id: str, scores: list[float], **extra: object) -> Body:
    return {"frame_id": frame_id, "table": TABLE, "proposals": PROPOSALS, "scores": np.array(scores), **extra}


def _plan(session: zenoh.Session, keys: Keys, body: Body) -> tuple[Body | None, str]:
    try:
        return request(session, keys.plan, PLAN_REQUEST, body, PLAN_REPLY, timeout=PLAN_S), ""
    except (RequestError, WireError) as exc:
        return None, str(exc)


def _attempt_problems(body: Body, reply: Body, max_attempts: int | None = None) -> list[str]:
    """Only positive proposals, by decreasing score (ties by the longer push, then in order), the
    planned one last."""
    scores, attempts = body["scores"], reply["attempts"]
    lengths = body["proposals"]["length"]
    order = [int(i) for i in rank_order(scores, lengths) if scores[i] >= positive_threshold()]
    tried = [a["proposal"] for a in attempts]
    problems = [] if reply["frame_id"] == body["frame_id"] else [f"frame_id {reply['frame_id']!r}"]
    if tried != order[:len(tried)]:
        problems.append(f"tried proposals {tried}; the positive ones by decreasing score (ties: the longer push, "
                        f"then in order) are {order}")
    if max_attempts is not None and len(tried) > max_attempts:
        problems.append(f"{len(tried)} tried with max_attempts {max_attempts}")
    problems += [f"attempt at proposal {a['proposal']}: code {a.get('code')!r} is not a documented refusal code"
                 for a in attempts if not a["ok"] and a.get("code") not in REFUSAL_CODES]
    problems += [f"attempt at proposal {a['proposal']}: no reason" for a in attempts if not a["ok"] and not a["reason"]]
    if reply["ok"] and (not attempts or not attempts[-1]["ok"] or attempts[-1]["proposal"] != reply["proposal"]):
        problems.append(f"planned proposal {reply['proposal']} is not the last attempt, the only one ok")
    if reply["ok"] and any(a["ok"] for a in attempts[:-1]):
        problems.append("an attempt before the planned one is ok")
    if not reply["ok"] and (any(a["ok"] for a in attempts) or not reply.get("reason")):
        problems.append("no plan, yet an attempt is ok or the reply gives no reason")
    return problems


def _plan_problems(body: Body, reply: Body, joints: dict[str, float]) -> list[str]:
    if not reply["ok"]:
        return []
    k = reply["proposal"]
    problems = trajectory_problems(reply["trajectory"], joints)
    length = reply.get("push_length")
    if length is not None and not 0 < length <= PROPOSALS["length"][k] + 1e-6:
        problems.append(f"push_length {length:.3f} m for a proposal of {PROPOSALS['length'][k]} m")
    if not problems:
        problems += push_problems(reply["trajectory"], joints, PROPOSALS["start"][k], PROPOSALS["direction"][k])
    return problems


def _same(a: Body, b: Body) -> list[str]:
    if (a["ok"], a.get("proposal")) != (b["ok"], b.get("proposal")):
        return [f"first ok {a['ok']} proposal {a.get('proposal')}, now ok {b['ok']} proposal {b.get('proposal')}"]
    if a["ok"] and any(p["positions"].shape != q["positions"].shape or not np.allclose(p["positions"], q["positions"],
                                                                                      rtol=0, atol=1e-9)
                       for p, q in zip(a["trajectory"]["parts"], b["trajectory"]["parts"])):
        return ["the trajectory differs"]
    return []


def _planned(session: zenoh.Session, keys: Keys, body: Body,
             joints: dict[str, float]) -> tuple[list[Check], Body | None]:
    names = ("a plan request on a frame it received gets a singulate/plan_reply for that frame",
             "it tries only the positive proposals, by decreasing score; each refusal has a documented code",
             "its trajectory: the arm's 7 joints; parts reach, push, retract within the PR2's joint and velocity "
             "limits, from the frame's joint state back home; the push moves the gripper along the proposal")
    reply, why = _plan(session, keys, body)
    if reply is None:
        return [Check(name, False, why if i == 0 else "no reply") for i, name in enumerate(names)], None
    done = f"proposal {reply['proposal']} planned for the {reply['trajectory']['arm']} arm" if reply["ok"] \
        else f"no plan: {reply.get('reason')}"
    checks = [Check(names[0], True, done), verdict(names[1], _attempt_problems(body, reply))]
    if reply["ok"]:
        checks.append(verdict(names[2], _plan_problems(body, reply, joints)))
    else:
        checks.append(Check(names[2], True, "no plan for this frame: no trajectory to check", skipped=True))
    return checks, reply


def _refusal(session: zenoh.Session, keys: Keys, name: str, body: Body, tried: list[int]) -> Check:
    reply, why = _plan(session, keys, body)
    if reply is None:
        return Check(name, False, why)
    problems = _attempt_problems(body, reply, body.get("max_attempts"))
    if reply["ok"]:
        problems.append(f"proposal {reply['proposal']} was planned")
    if [a["proposal"] for a in reply["attempts"]] != tried:
        problems.append(f"tried {[a['proposal'] for a in reply['attempts']]}, not {tried}")
    codes = ", ".join(a.get("code") or "?" for a in reply["attempts"])
    return verdict(name, problems, f"{reply.get('reason')}" + (f" ({codes})" if codes else ""))


def _answered(session: zenoh.Session, keys: Keys, name: str, payload: bytes) -> Check:
    answer = ask(session, keys.plan, payload, PLAN_S)
    if answer.reply is None:
        return Check(name, False, answer.problem or f"refused: {answer.error[:200]!r}")
    reply, problem = decode(PLAN_REPLY, answer.reply, keys.plan)
    return Check(name, reply is not None, problem or ("a plan" if reply["ok"] else "no plan"))


def _bad_requests(session: zenoh.Session, keys: Keys, frame_id: str, scores: list[float]) -> list[Check]:
    body = plan_body(frame_id, scores)
    down = plan_body(frame_id, scores, table={**TABLE, "normal": np.array([0.0, 0.0, -1.0]), "offset": TABLE_Z})
    outside = envelope(PLAN_REQUEST, body, extra={"scores": wire_array(np.array([1.5, 0.2, 0.1, 0.0]))})
    return [
        refused(session, keys, ROLE, keys.plan, PLAN_REQUEST.encode(plan_body("conformance.never.000001", scores)),
                "a request naming a frame it never received is refused"),
        *bad_input_checks(session, keys, ROLE, keys.plan, PLAN_REQUEST, body),
        refused(session, keys, ROLE, keys.plan, outside, "scores outside [0, 1] are refused"),
        refused(session, keys, ROLE, keys.plan, PLAN_REQUEST.encode(down), "a table normal pointing down is refused"),
    ]


def check_planner(session: zenoh.Session, keys: Keys, allow_motion: bool = False) -> list[Check]:
    """Every check of a running planner (it never moves anything: ``allow_motion`` is unused)."""
    frame = synthetic_frame(FrameIds("conformance").next(), context={"trial_id": "conformance", "push": 0, "step": 0})
    session.put(keys.frame, FRAME.encode(frame))     # the planner waits up to 2 s for a frame on its way
    joints = dict(zip(frame["joint_names"], frame["joint_positions"].tolist()))
    fid, scores = frame["frame_id"], [0.9, 0.8, 0.7, 0.2]
    checks = [liveliness(session, keys, ROLE)]
    planned, first = _planned(session, keys, plan_body(fid, scores), joints)
    checks += planned
    checks.append(_refusal(session, keys, "no positive score: no plan and no attempt",
                           plan_body(fid, [0.3, 0.2, 0.1, 0.0]), []))
    checks.append(_refusal(session, keys, "a push far beyond the arms' reach is refused with a documented code",
                           plan_body(fid, [0.0, 0.0, 0.9, 0.0]), [2]))
    checks.append(_refusal(session, keys, "max_attempts 1: only the best positive proposal is tried",
                           plan_body(fid, [0.8, 0.0, 0.9, 0.0], max_attempts=1), [2]))
    checks.append(_answered(session, keys, "a plan request of a newer minor, with a field it does not know, "
                                           "is answered", newer_minor(PLAN_REQUEST, plan_body(fid, scores))))
    checks += _bad_requests(session, keys, fid, scores)
    again, why = _plan(session, keys, plan_body(fid, scores))
    name = "after bad requests it still plans, and the same request gets the same answer"
    checks.append(Check(name, False, why) if again is None else
                  verdict(name, ["no first answer to compare"] if first is None else _same(first, again), "the same"))
    return checks
