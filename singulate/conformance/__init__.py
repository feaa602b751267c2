"""``singulate conformance --role ROLE``: checks a running implementation of a role against
docs/protocol.md. Any implementation, ours or a user's, should pass every check.

One ``check_ROLE(session, keys, allow_motion=False) -> list[Check]`` per role. Checks that move an
arm (simrobot's execute and abort, the orchestrator's trial) run only with ``allow_motion`` and
are reported as skipped otherwise: the same checks may face a real robot."""

from __future__ import annotations

from typing import Callable

import zenoh

from shared.keys import Keys
from singulate.conformance.common import Check
from singulate.conformance.orchestrator import check_orchestrator
from singulate.conformance.perception import check_perception
from singulate.conformance.planner import check_planner
from singulate.conformance.ranker import check_ranker
from singulate.conformance.simrobot import check_simrobot
from singulate.conformance.synthetic import synthetic_request

CheckRole = Callable[..., list[Check]]
CHECKS: dict[str, CheckRole] = {
    "simrobot": check_simrobot,
    "perception": check_perception,
    "planner": check_planner,
    "ranker": check_ranker,
    "orchestrator": check_orchestrator,
}
ROLES = tuple(CHECKS)


def check_role(role: str, session: zenoh.Session, keys: Keys, allow_motion: bool = False) -> list[Check]:
    return CHECKS[role](session, keys, allow_motion=allow_motion)


# what a check of a role sends that the rest of a running stack sees too (docs/protocol.md, Conformance)
SIDE_EFFECTS = {"perception": "the perception checks publish synthetic and deliberately malformed frames on "
                              "NS/robot/frame: the stack's planner and orchestrator see them too, and the ERROR "
                              "lines they log for the malformed ones are expected"}


def report(checks: list[Check], role: str | None = None) -> str:
    def line(c: Check) -> str:
        word = "SKIP" if c.skipped else "PASS" if c.ok else "FAIL"
        return f"{word}  {c.name}" + (f"  ({c.detail})" if c.detail else "")

    passed = sum(c.ok and not c.skipped for c in checks)
    skipped = sum(c.skipped for c in checks)
    run = len(checks) - skipped
    total = f"{passed}/{run} checks passed" + (f", {skipped} skipped" if skipped else "")
    note = [f"note: {SIDE_EFFECTS[role]}"] if role in SIDE_EFFECTS else []
    return "\n".join([line(c) for c in checks] + [total] + note)


__all__ = ["CHECKS", "ROLES", "Check", "check_orchestrator", "check_perception", "check_planner", "check_ranker",
           "check_role", "check_simrobot", "report", "synthetic_request"]
