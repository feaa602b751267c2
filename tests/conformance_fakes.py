"""Deliberately wrong implementations of each role, tiny services over Zenoh in the test's process,
for showing that the conformance checks fail on them. Each is wrong in a few stated ways."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Callable

import msgpack
import numpy as np
import zenoh

from shared.messages import ACK, FRAME, PLAN_REPLY, PROGRESS, PROPOSALS, TRIAL_RECORD
from shared.robot import pr2
from shared.session import SessionConfig, open_session
from shared.wire import WireError

Answer = Callable[[bytes], bytes]   # a request's payload -> the (ok) reply's payload


class Fake:
    """A session of its own on the stack's router, under its own namespace; answers every query
    on its keys with an ok reply (never an error reply) and publishes no error report."""

    def __init__(self, config: SessionConfig, namespace: str):
        self.config = replace(config, namespace=namespace)
        self.keys = self.config.keys
        self.session = open_session(self.config)
        self._held: list[object] = []   # declared entities live as long as they are referenced

    def serve(self, key: str, answer: Answer) -> "Fake":
        def on_query(query: zenoh.Query) -> None:
            query.reply(key, answer(query.payload.to_bytes() if query.payload is not None else b""))

        self._held.append(self.session.declare_queryable(key, on_query))
        return self

    def listen(self, key: str, handler: Callable[[bytes], None]) -> "Fake":
        self._held.append(self.session.declare_subscriber(key, lambda s: handler(s.payload.to_bytes())))
        return self

    def alive(self, role: str) -> "Fake":
        """The liveliness token, declared after what the fake serves."""
        self._held.append(self.session.liveliness().declare_token(self.keys.alive(role, "fake")))
        return self

    def close(self) -> None:
        self.session.close()


def _body(payload: bytes) -> dict:
    """The raw body of a request (no validation: the fakes never refuse)."""
    try:
        message = msgpack.unpackb(payload, raw=False)
        return message["body"] if isinstance(message, dict) and isinstance(message.get("body"), dict) else {}
    except Exception:
        return {}


def _raw(schema: str, version: list[int], body: dict) -> bytes:
    return msgpack.packb({"schema": schema, "version": version, "body": body}, use_bin_type=True)


def ranker(config: SessionConfig) -> Fake:
    """Scores 1.5 (outside [0, 1]) for any request, a wrong one included."""
    def answer(payload: bytes) -> bytes:
        body = _body(payload)
        angle = body.get("proposals", {}).get("angle")
        m = angle["shape"][0] if isinstance(angle, dict) and angle.get("shape") else 0
        scores = {"dtype": "<f8", "shape": [m], "data": np.full(m, 1.5).tobytes()}
        return _raw("singulate/rank_reply", [1, 0], {"frame_id": body.get("frame_id", "?"), "elapsed": 0.0,
                                                     "scores": scores})

    fake = Fake(config, "fake-ranker")
    return fake.serve(fake.keys.rank, answer).alive("ranker")


def perception(config: SessionConfig) -> Fake:
    """Answers each frame with proposals naming another frame id (and never reports an error)."""
    fake = Fake(config, "fake-perception")
    publisher = fake.session.declare_publisher(fake.keys.proposals)

    def on_frame(payload: bytes) -> None:
        try:
            frame = FRAME.decode(payload)
        except WireError:
            return
        publisher.put(PROPOSALS.encode({
            "frame_id": frame["frame_id"] + ".other", "stamp": frame["stamp"], "width": frame["width"],
            "height": frame["height"], "K": frame["K"], "T_base_camera": frame["T_base_camera"], "elapsed": 0.0,
            "error": "fake", "proposals": {"pixel": np.zeros((0, 2), np.int32), "angle": np.zeros(0),
                                           "start": np.zeros((0, 3)), "direction": np.zeros((0, 3)),
                                           "length": np.zeros(0), "segment": np.zeros(0, np.int32)}}))

    return fake.listen(fake.keys.frame, on_frame).alive("perception")


def planner(config: SessionConfig) -> Fake:
    """Plans proposal 0 of every request, even with no positive score, with the left elbow bent
    past its limit (0 rad), faster than its velocity limit."""
    home = pr2.home_pose("left")
    bent = home + np.array([0.0, 0.0, 0.0, 2.4, 0.0, 0.0, 0.0])   # elbow -1.9 -> 0.5, at 4.8 rad/s
    parts = [{"name": name, "times": np.array([0.0, 0.5]), "positions": np.stack([a, b])}
             for name, a, b in (("reach", home, bent), ("push", bent, bent), ("retract", bent, home))]

    def answer(payload: bytes) -> bytes:
        return PLAN_REPLY.encode({
            "ok": True, "frame_id": _body(payload).get("frame_id", "?"), "proposal": 0, "elapsed": 0.0,
            "trajectory": {"arm": "left", "joint_names": pr2.arm_joints("left"), "parts": parts},
            "attempts": [{"proposal": 0, "score": 0.9, "ok": True, "arm": "left", "reason": "", "elapsed": 0.0}]})

    fake = Fake(config, "fake-planner")
    return fake.serve(fake.keys.plan, answer).alive("planner")


def simrobot(config: SessionConfig) -> Fake:
    """No liveliness token; acks every reset and capture (a bad scene too) without naming a frame,
    and publishes none."""
    fake = Fake(config, "fake-simrobot")
    for key in (fake.keys.reset, fake.keys.capture, fake.keys.abort):
        fake.serve(key, lambda payload: ACK.encode({"ok": True}))
    return fake


def orchestrator(config: SessionConfig) -> Fake:
    """Answers any trial request at once with a record of 3 pushes over a budget of 1, an unknown
    termination and no final poses; publishes only the trial's end as progress."""
    fake = Fake(config, "fake-orchestrator")
    progress = fake.session.declare_publisher(fake.keys.progress)

    def answer(payload: bytes) -> bytes:
        body = _body(payload)
        trial_id = str(body.get("trial_id", "?"))
        progress.put(PROGRESS.encode({"trial_id": trial_id, "push": 3, "budget": 1, "event": "ended", "text": "x"}))
        record = {"format": "singulate/trial_record", "version": "1.0", "trial_id": trial_id, "pushes": 3,
                  "budget": 1, "termination": "done", "time": {}, "started": time.time()}
        # by hand: the schema would refuse to encode it
        return msgpack.packb({"schema": TRIAL_RECORD.name, "version": list(TRIAL_RECORD.version), "body": record})

    return fake.serve(fake.keys.trial, answer).alive("orchestrator")
