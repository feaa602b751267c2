"""An execute request carried out on the simulation (no I/O): its parts tracked in order, then
the arm sent home; shared by the Zenoh adapter and the in-process pipeline."""

from __future__ import annotations

import threading
from typing import Callable

from services.simrobot.sim import Simulation
from shared.robot import pr2
from shared.wire import Body


def run_motion(sim: Simulation, body: Body, abort: threading.Event | None = None,
               observe: Callable[[], None] | None = None) -> Body:
    """Track an execute request's parts in order, then go home (unless aborted): the reply's
    ok, failed_part, error, max_tracking_error and table_contacts. The joints are already checked."""
    arm = body["arm"]
    expected = pr2.arm_joints(arm)
    order = [body["joint_names"].index(n) for n in expected]
    reply: Body = {"ok": True, "max_tracking_error": 0.0}
    touched: set[str] = set()
    for part in body["parts"]:
        result = sim.track(expected, part["times"], part["positions"][:, order], abort, observe=observe)
        reply["max_tracking_error"] = max(reply["max_tracking_error"], result.max_tracking_error)
        touched.update(result.table_contacts)
        if not result.ok:
            reply.update(ok=False, failed_part=part["name"], error=result.error)
            break
    if reply.get("error") != "aborted":  # an aborted arm stays where it stopped
        home = sim.go_home(arm, observe=observe)
        touched.update(home.table_contacts)
        if not home.ok and reply["ok"]:
            reply.update(ok=False, failed_part="home", error=home.error)
    reply["table_contacts"] = sorted(touched)
    return reply
