"""``singulate conformance --role ranker``: checks whatever ranker answers on a running stack
against docs/protocol.md. Any implementation, ours or a user's, should pass every check."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from shared.client import RequestError, request
from shared.keys import Keys
from shared.messages import ACK, RANK_REPLY, RANK_REQUEST
from shared.wire import WireError
from singulate.client import implementations_alive

ANSWER_LIMIT = 10.0   # s a ranker may take for a small request


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str = ""


def synthetic_request(m: int = 12, frame_id: str = "conformance.0000.000001", push: int = 0,
                      previous: dict[str, Any] | None = None, seed: int = 0) -> dict[str, Any]:
    """A small, valid rank request: a 96 x 64 top-down view of two box segments on a table."""
    rng = np.random.default_rng(seed)
    h, w, f = 64, 96, 80.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], dtype=float).T
    T[:3, 3] = [0.6, 0.0, 1.5]
    depth = np.full((h, w), 0.78, np.float32)
    segments = np.zeros((h, w), np.int32)
    segments[20:40, 20:40], segments[25:45, 55:75] = 1, 2
    depth[segments > 0] = 0.72
    rgb = np.full((h, w, 3), 150, np.uint8)
    angle = rng.uniform(-np.pi, np.pi, m)
    direction = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(m)])
    trial: dict[str, Any] = {"trial_id": "conformance", "push": push}
    if previous:
        trial["previous"] = previous
    return {
        "frame_id": frame_id, "trial": trial, "width": w, "height": h, "rgb": rgb, "depth": depth, "K": K,
        "T_base_camera": T,
        "table": {"normal": np.array([0.0, 0.0, 1.0]), "offset": -0.72,
                  "hull": np.array([[0.3, -0.4, 0.72], [0.9, -0.4, 0.72], [0.9, 0.4, 0.72], [0.3, 0.4, 0.72]])},
        "segments": segments,
        "proposals": {"pixel": rng.integers(0, [w, h], (m, 2)).astype(np.int32), "angle": angle,
                      "start": np.column_stack([rng.uniform(0.5, 0.7, m), rng.uniform(-0.1, 0.1, m),
                                                np.full(m, 0.75)]),
                      "direction": direction, "length": np.full(m, 0.2),
                      "segment": rng.integers(1, 3, m).astype(np.int32)},
    }


def _rank(session: zenoh.Session, keys: Keys, body: dict[str, Any]) -> tuple[dict[str, Any], float]:
    began = time.perf_counter()
    reply = request(session, keys.rank, RANK_REQUEST, body, RANK_REPLY, timeout=ANSWER_LIMIT)
    return reply, time.perf_counter() - began


def check_ranker(session: zenoh.Session, keys: Keys) -> list[Check]:
    checks = []
    impls = sorted(impl for role, impl in implementations_alive(session, keys) if role == "ranker")
    checks.append(Check("liveliness token alive/ranker/<implementation>", bool(impls), ", ".join(impls)))

    def scored(name: str, body: dict[str, Any]) -> dict[str, Any] | None:
        m = len(body["proposals"]["angle"])
        try:
            reply, wall = _rank(session, keys, body)
        except (RequestError, WireError) as exc:
            checks.append(Check(name, False, str(exc)))
            return None
        scores = reply["scores"]
        problems = []
        if reply["frame_id"] != body["frame_id"]:
            problems.append(f"frame_id {reply['frame_id']!r} is not the request's {body['frame_id']!r}")
        if scores.shape != (m,):
            problems.append(f"{len(scores)} scores for {m} proposals")
        elif m and (scores.min() < 0 or scores.max() > 1):
            problems.append("a score outside [0, 1]")
        checks.append(Check(name, not problems, "; ".join(problems) or f"{m} scores in {1000 * wall:.0f} ms"))
        return reply

    scored("a valid request gets one score in [0, 1] per proposal, for its frame", synthetic_request())
    scored("no proposals: no scores", synthetic_request(m=0, frame_id="conformance.0000.000002"))
    scored("the next push of the trial, naming the last one", synthetic_request(
        frame_id="conformance.0000.000003", push=1,
        previous={"frame_id": "conformance.0000.000001", "proposal": 0}, seed=1))
    scored("a previous frame it never saw is no error", synthetic_request(
        frame_id="conformance.0000.000004", push=2, previous={"frame_id": "never.seen.000001", "proposal": 3}))
    try:  # a message of the wrong schema must get an error reply, not silence or a crash
        request(session, keys.rank, ACK, {"ok": True}, RANK_REPLY, timeout=ANSWER_LIMIT)
        checks.append(Check("a wrong message is refused with an error reply", False, "it was answered"))
    except RequestError as exc:
        refused = "refused" in exc.reason or "error reply" in exc.reason
        checks.append(Check("a wrong message is refused with an error reply", refused, exc.reason[:200]))
    except WireError as exc:
        checks.append(Check("a wrong message is refused with an error reply", False, str(exc)))
    scored("it still ranks after a bad request", synthetic_request(frame_id="conformance.0000.000005", seed=2))
    return checks


def report(checks: list[Check]) -> str:
    lines = [f"{'PASS' if c.ok else 'FAIL'}  {c.name}" + (f"  ({c.detail})" if c.detail else "") for c in checks]
    passed = sum(c.ok for c in checks)
    return "\n".join(lines + [f"{passed}/{len(checks)} checks passed"])
