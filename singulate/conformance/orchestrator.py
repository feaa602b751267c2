"""The orchestrator's checks (docs/protocol.md, ``singulate/trial_request``): bad trial requests
refused; with ``allow_motion``, a trial of at most one push on two touching boxes ends in a valid
``singulate/trial_record``, with progress published along the way. A trial moves the robot."""

from __future__ import annotations

import json
import math

import zenoh

from shared.client import RequestError
from shared.keys import Keys
from shared.messages import PROGRESS, TRIAL_RECORD, TRIAL_REQUEST
from shared.wire import Schema, WireError, struct
from singulate.conformance.common import (
    Body,
    Check,
    Tap,
    bad_input_checks,
    call,
    liveliness,
    newer_minor,
    refused,
    skipped,
    verdict,
    warn,
)
from singulate.conformance.synthetic import bad_scene, two_boxes_scene

ROLE = "orchestrator"
# the reply read as any map, so that every problem of a record is named, not only its first
ANY_RECORD = Schema(TRIAL_RECORD.name, TRIAL_RECORD.version, struct(open=True))
TRIAL_S = 900.0   # s a one-push trial may take (the bench waits 3600 s for a whole one)
TERMINATIONS = ("success", "budget", "no_positive_proposal", "seen_singulated", "no_plan", "aborted")   # protocol.md
TRIAL_CHECKS = ("a trial request (of a newer minor, with a field it does not know) for at most one push on two "
                "touching boxes ends in a valid singulate/trial_record",
                "its progress on NS/orchestrator/progress: reset first, ended last")
PUSH_FIELDS = ("push", "frame_id", "proposal", "score", "start", "direction", "length", "arm", "executed",
               "success", "min_distance")


def trial_body(scene: Body, trial_id: str = "conformance/trial") -> Body:
    return {"trial_id": trial_id, "experiment": "conformance", "method": "conformance", "scene": scene,
            "referee_stop": True, "max_pushes": 1}


def _count_problems(record: Body, body: Body) -> list[str]:
    pushes, problems = record.get("pushes"), []
    if not isinstance(pushes, int) or not 0 <= pushes <= body["max_pushes"]:
        return [f"pushes {pushes!r} with a budget of {body['max_pushes']}"]
    for name in ("after_push", "success_after_push", "min_distance_after_push"):
        if not isinstance(record.get(name), list) or len(record[name]) != pushes:
            problems.append(f"{name} does not hold one entry per push")
    for i, entry in enumerate(record.get("after_push") or []):
        missing = [f for f in PUSH_FIELDS if f not in entry]
        if missing or entry.get("push") != i + 1:
            problems.append(f"after_push[{i}]: push {entry.get('push')!r}, missing {missing}")
    if pushes and record.get("success") != (record.get("success_after_push") or [None])[-1]:
        problems.append("success is not the last push's check")
    return problems


def record_problems(record: Body, body: Body) -> list[str]:
    """What is wrong with the record of the trial requested by ``body`` (docs/protocol.md)."""
    scene = body["scene"]
    want = {"format": "singulate/trial_record", "trial_id": body["trial_id"], "scene": scene["name"],
            "experiment": body["experiment"], "method": body["method"], "n_objects": len(scene["objects"]),
            "budget": body["max_pushes"], "stopping_rule": "referee"}
    problems = [f"{k} {record.get(k)!r}, not {v!r}" for k, v in want.items() if record.get(k) != v]
    try:   # the declared fields, as the bench reads them
        TRIAL_RECORD.encode(record)
    except ValueError as exc:
        problems.append(str(exc))
    if str(record.get("version", "")).split(".")[0] != "1":
        problems.append(f"version {record.get('version')!r}, not 1.x")
    if record.get("termination") not in TERMINATIONS or record.get("termination") == "aborted":
        problems.append(f"termination {record.get('termination')!r}: {record.get('reason')}")
    if record.get("termination") == "success" and record.get("success") is not True:
        problems.append("termination success without success")
    distance = record.get("initial_min_distance")
    if not isinstance(distance, (int, float)) or abs(distance - 0.001) > 0.005:
        problems.append(f"initial_min_distance {distance!r}: the boxes start 1 mm apart")
    if set(record.get("final_poses") or {}) != {o["name"] for o in scene["objects"]}:
        problems.append(f"final_poses for {sorted(record.get('final_poses') or {})}")
    times = record.get("time") or {}
    started, finished = record.get("started", math.inf), record.get("finished", 0)
    if not isinstance(times.get("total"), (int, float)) or not started <= finished:
        problems.append("no time.total, or started after finished")
    try:
        json.dumps(record, allow_nan=False)
    except (TypeError, ValueError) as exc:
        problems.append(f"not a JSON line: {exc}")
    return problems + _count_problems(record, body)


def _progress_problems(events: list[Body], trial_id: str) -> list[str]:
    mine = [e["event"] for e in events if e["trial_id"] == trial_id]
    if not mine or mine[0] != "reset" or mine[-1] != "ended":
        return [f"events {mine}: not reset first and ended last"]
    return []


def _trial(session: zenoh.Session, keys: Keys) -> list[Check]:
    warn(f"conformance --allow-motion: the orchestrator on {keys.namespace} runs a trial of one push: "
         "the robot's arm reaches into the scene and pushes; if this is a real robot, keep clear")
    body = trial_body(two_boxes_scene())
    with Tap(session, keys.progress, PROGRESS) as progress:
        try:
            record = call(session, keys.trial, newer_minor(TRIAL_REQUEST, body), ANY_RECORD, TRIAL_S)
        except (RequestError, WireError) as exc:
            return [Check(TRIAL_CHECKS[0], False, str(exc)), Check(TRIAL_CHECKS[1], False, "no trial")]
        progress.wait(lambda e: e["trial_id"] == body["trial_id"] and e["event"] == "ended", 5.0)
        events = progress.seen
    done = f"{record.get('termination')} after {record.get('pushes')} pushes"
    return [verdict(TRIAL_CHECKS[0], record_problems(record, body), done),
            verdict(TRIAL_CHECKS[1], _progress_problems(events, body["trial_id"]), f"{len(events)} events")]


def check_orchestrator(session: zenoh.Session, keys: Keys, allow_motion: bool = False) -> list[Check]:
    """Every check of a running orchestrator; a trial (which moves the robot) only with ``allow_motion``."""
    checks = [liveliness(session, keys, ROLE)]
    checks.append(refused(session, keys, ROLE, keys.trial, TRIAL_REQUEST.encode(trial_body(bad_scene())),
                          "a trial request whose scene fails validation is refused, naming the field", mention="shape"))
    # a budget of 0 pushes: even an orchestrator that wrongly took the unknown major would not move the arm
    checks += bad_input_checks(session, keys, ROLE, keys.trial, TRIAL_REQUEST,
                               {**trial_body(two_boxes_scene()), "max_pushes": 0})
    checks.append(liveliness(session, keys, ROLE, name="after bad requests its liveliness token is still up"))
    if allow_motion:
        checks += _trial(session, keys)
    else:
        checks += [skipped(name, "moves the robot: run with --allow-motion") for name in TRIAL_CHECKS]
    return checks
