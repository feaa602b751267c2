"""The ranker's checks (docs/protocol.md, ``singulate/rank_request``): one score in [0, 1] per
proposal for the request's frame, a history it never saw is no error, bad requests refused."""

from __future__ import annotations

import time

import zenoh

from shared.client import RequestError, request
from shared.keys import Keys
from shared.messages import RANK_REPLY, RANK_REQUEST
from shared.wire import WireError
from singulate.conformance.common import (
    Body,
    Check,
    ask,
    bad_input_checks,
    decode,
    liveliness,
    newer_minor,
    verdict,
)
from singulate.conformance.synthetic import synthetic_request

ROLE = "ranker"
ANSWER_LIMIT = 10.0   # s a ranker may take for a small request


def _score_problems(body: Body, reply: Body) -> list[str]:
    m, scores = len(body["proposals"]["angle"]), reply["scores"]
    problems = []
    if reply["frame_id"] != body["frame_id"]:
        problems.append(f"frame_id {reply['frame_id']!r} is not the request's {body['frame_id']!r}")
    if scores.shape != (m,):
        problems.append(f"{len(scores)} scores for {m} proposals")
    elif m and (scores.min() < 0 or scores.max() > 1):
        problems.append("a score outside [0, 1]")
    return problems


def _scored(session: zenoh.Session, keys: Keys, name: str, body: Body) -> Check:
    began = time.perf_counter()
    try:
        reply = request(session, keys.rank, RANK_REQUEST, body, RANK_REPLY, timeout=ANSWER_LIMIT)
    except (RequestError, WireError) as exc:
        return Check(name, False, str(exc))
    wall = time.perf_counter() - began
    m = len(body["proposals"]["angle"])
    return verdict(name, _score_problems(body, reply), f"{m} scores in {1000 * wall:.0f} ms")


def _newer_minor(session: zenoh.Session, keys: Keys) -> Check:
    name = "a rank request of a newer minor, with a field it does not know, is ranked"
    body = synthetic_request(frame_id="conformance.0000.000006", seed=3)
    answer = ask(session, keys.rank, newer_minor(RANK_REQUEST, body), ANSWER_LIMIT)
    if answer.reply is None:
        return Check(name, False, answer.problem or f"refused: {answer.error[:200]!r}")
    reply, problem = decode(RANK_REPLY, answer.reply, keys.rank)
    return verdict(name, [problem] if reply is None else _score_problems(body, reply), "ranked")


def check_ranker(session: zenoh.Session, keys: Keys, allow_motion: bool = False) -> list[Check]:
    """Every check of a running ranker (it never moves anything: ``allow_motion`` is unused)."""
    checks = [liveliness(session, keys, ROLE)]
    checks.append(_scored(session, keys, "a valid request gets one score in [0, 1] per proposal, for its frame",
                          synthetic_request()))
    checks.append(_scored(session, keys, "no proposals: no scores",
                          synthetic_request(m=0, frame_id="conformance.0000.000002")))
    checks.append(_scored(session, keys, "the next push of the trial, naming the last one", synthetic_request(
        frame_id="conformance.0000.000003", push=1,
        previous={"frame_id": "conformance.0000.000001", "proposal": 0}, seed=1)))
    checks.append(_scored(session, keys, "a previous frame it never saw is no error", synthetic_request(
        frame_id="conformance.0000.000004", push=2, previous={"frame_id": "never.seen.000001", "proposal": 3})))
    checks.append(_newer_minor(session, keys))
    checks += bad_input_checks(session, keys, ROLE, keys.rank, RANK_REQUEST, synthetic_request())
    checks.append(_scored(session, keys, "it still ranks after bad requests",
                          synthetic_request(frame_id="conformance.0000.000005", seed=2)))
    return checks

