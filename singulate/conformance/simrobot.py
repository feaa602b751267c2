"""simrobot's checks (docs/protocol.md, ``NS/robot/*``): a reset to a small scene is acked with a
frame that is published; capture publishes a fresh frame; abort is answered; a bad scene and bad
requests are refused. The motions (execute, abort during an execution) run only with
``allow_motion``: a real robot's driver takes the same role and faces the same checks."""

from __future__ import annotations

import zenoh

from shared.client import RequestError, request
from shared.keys import Keys
from shared.messages import (
    ABORT_REQUEST,
    ACK,
    CAPTURE_REQUEST,
    GROUND_TRUTH,
    GROUND_TRUTH_REQUEST,
    RESET_REQUEST,
)
from shared.wire import WireError
from singulate.conformance.common import (
    Body,
    Check,
    bad_input_checks,
    liveliness,
    newer_minor,
    other_major,
    refused,
    skipped,
    verdict,
    wrong_schema,
)
from singulate.conformance.frames import frame_problems, framed
from singulate.conformance.motion import MOTION_CHECKS, motion_checks
from singulate.conformance.synthetic import bad_scene, one_box_scene

ROLE = "simrobot"
RESET_S = 180.0   # s, as the orchestrator allows a reset
CONTEXT = {"trial_id": "conformance", "push": 0, "step": 0, "seed": 0}


def _reset(session: zenoh.Session, keys: Keys, scene: Body) -> tuple[list[Check], Body | None]:
    name = f"a reset to a one-box scene: an ack naming a frame, published on {keys.frame}"
    ack, frame, why = framed(session, keys, keys.reset, RESET_REQUEST.encode({"scene": scene, "context": CONTEXT}),
                             timeout=RESET_S)
    content = "the frame: the scene's name, the reset's context, a pinhole K, a rigid camera pose, " \
              "depth 0 or within 0.5 .. 4.5 m, the arms at home"
    if frame is None:
        return [Check(name, False, why), Check(content, False, "no frame to check")], None
    checks = [Check(name, True, frame["frame_id"]), verdict(content, frame_problems(frame, scene["name"], CONTEXT))]
    return checks, frame


def _capture(session: zenoh.Session, keys: Keys, name: str, scene: Body, seen: set[str],
             payload: bytes | None = None) -> Check:
    ack, frame, why = framed(session, keys, keys.capture, payload or CAPTURE_REQUEST.encode({}))
    if frame is None:
        return Check(name, False, why)
    problems = frame_problems(frame, scene["name"])
    if frame["frame_id"] in seen:
        problems.append(f"frame id {frame['frame_id']} was used before")
    seen.add(frame["frame_id"])
    return verdict(name, problems, frame["frame_id"])


def _ground_truth(session: zenoh.Session, keys: Keys, scene: Body) -> Check:
    name = f"ground truth ({keys.ground_truth_query}): the scene's objects, in order, where it put them"
    try:
        truth = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH, timeout=30.0)
    except RequestError as exc:
        if "nothing serves" in exc.reason:
            return skipped(name, "nothing serves it (a real robot has no ground truth)")
        return Check(name, False, str(exc))
    except WireError as exc:
        return Check(name, False, str(exc))
    want = [(o["name"], o["shape"]) for o in scene["objects"]]
    got = [(o["name"], o["shape"]) for o in truth["objects"]]
    problems = [] if got == want else [f"objects {got}, not {want}"]
    for o, spec in zip(truth["objects"], scene["objects"]):
        moved = float(((o["position"] - spec["pose"]["position"]) ** 2).sum() ** 0.5)
        if moved > 0.05:
            problems.append(f"{o['name']} is {100 * moved:.0f} cm from where the scene put it")
    return verdict(name, problems, f"{len(got)} objects")


def _abort_idle(session: zenoh.Session, keys: Keys) -> Check:
    name = "abort with no motion running: an ack"
    try:
        ack = request(session, keys.abort, ABORT_REQUEST, {}, ACK, timeout=10.0)
    except (RequestError, WireError) as exc:
        return Check(name, False, str(exc))
    return Check(name, ack["ok"], ack.get("error") or "")


def _bad_requests(session: zenoh.Session, keys: Keys, scene: Body) -> list[Check]:
    return [
        refused(session, keys, ROLE, keys.reset, RESET_REQUEST.encode({"scene": bad_scene()}),
                "a reset to a scene that fails validation is refused, naming the field", mention="shape"),
        *bad_input_checks(session, keys, ROLE, keys.reset, RESET_REQUEST, {"scene": scene}),
        refused(session, keys, ROLE, keys.capture, other_major(CAPTURE_REQUEST, {}),
                f"{CAPTURE_REQUEST.name} {CAPTURE_REQUEST.version[0] + 1}.0 on {keys.capture} is refused"),
        refused(session, keys, ROLE, keys.execute, wrong_schema(),
                f"a message of another schema on {keys.execute} is refused (it holds no motion)"),
    ]


def check_simrobot(session: zenoh.Session, keys: Keys, allow_motion: bool = False) -> list[Check]:
    """Every check of a running robot; the arm moves only with ``allow_motion``."""
    scene = one_box_scene()
    checks = [liveliness(session, keys, ROLE)]
    reset, frame = _reset(session, keys, scene)
    checks += reset
    seen = {frame["frame_id"]} if frame else set()
    checks.append(_capture(session, keys, "capture: an ack naming a new frame, published", scene, seen))
    checks.append(_capture(session, keys, "a capture request of a newer minor, with a field it does not know, "
                           "is served", scene, seen, newer_minor(CAPTURE_REQUEST, {})))
    checks.append(_ground_truth(session, keys, scene))
    checks.append(_abort_idle(session, keys))
    checks += _bad_requests(session, keys, scene)
    checks.append(_capture(session, keys, "after bad requests it still captures", scene, seen))
    if allow_motion:
        checks += motion_checks(session, keys)
    else:
        checks += [skipped(name, "moves the arm: run with --allow-motion") for name in MOTION_CHECKS]
    return checks
