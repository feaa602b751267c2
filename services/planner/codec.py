"""planner's messages from its domain results (no I/O): the singulate/plan_reply body of a plan
result, for the Zenoh adapter and the in-process pipeline alike."""

from __future__ import annotations

from services.planner.core import PlanResult
from shared.wire import Body


def reply_body(frame_id: str, result: PlanResult) -> Body:
    body: Body = {
        "ok": result.plan is not None, "frame_id": frame_id, "elapsed": result.elapsed,
        "attempts": [{"proposal": a.index, "score": a.score, "ok": a.ok, "arm": a.arm, "reason": a.reason[:4000],
                      "code": a.code, "stance": a.stance, "elapsed": a.elapsed} for a in result.attempts],
        "safety_stop": result.safety_stop,
    }
    if result.plan is None:
        body["reason"] = result.reason[:4000]
        return body
    plan = result.plan
    body["proposal"] = result.index
    body["push_length"] = plan.length
    body["trajectory"] = {
        "arm": plan.arm, "joint_names": plan.joint_names,
        "parts": [{"name": part.name, "times": part.times, "positions": part.positions} for part in plan.parts],
    }
    return body
