"""What every role's checks share: the Check result, raw queries, hand-made envelopes (a wrong
schema, another major, a newer minor), the refusal checks (an error reply carrying a
``singulate/error_report``, and that report on ``NS/errors/ROLE``), taps on published keys and
the liveliness check. Nothing of ``services/`` is used: the checker must work against any
implementation."""

from __future__ import annotations

import queue
import sys
import time
from dataclasses import dataclass
from typing import Callable

import msgpack
import numpy as np
import zenoh

from shared.client import RequestError
from shared.keys import Keys
from shared.liveliness import implementations_alive
from shared.messages import ACK, ERROR_REPORT
from shared.wire import Body, Schema, WireError

UNKNOWN_FIELD = "conformance_unknown_field"


@dataclass
class Limits:
    """How long the checks wait (the tests shorten them for fakes that never answer)."""
    answer_s: float = 30.0   # s for a small request's answer, or for what an input makes a service publish
    report_s: float = 5.0    # s for an error report to arrive on NS/errors/ROLE after a bad input


LIMITS = Limits()


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str = ""
    skipped: bool = False   # not run (a motion without --allow-motion); counts as passed


def verdict(name: str, problems: list[str], passed: str = "") -> Check:
    """One check from the problems found: it passes when there are none."""
    return Check(name, not problems, "; ".join(problems) if problems else passed)


def skipped(name: str, why: str) -> Check:
    return Check(name, True, why, skipped=True)


def warn(text: str) -> None:
    print(f"WARNING: {text}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------- liveliness


def liveliness(session: zenoh.Session, keys: Keys, role: str, name: str = "") -> Check:
    """The role's token ``NS/alive/ROLE/IMPLEMENTATION`` is up."""
    impls = sorted(impl for r, impl in implementations_alive(session, keys) if r == role)
    name = name or f"liveliness token {keys.alive(role, '<implementation>')}"
    return Check(name, bool(impls), ", ".join(impls) if impls else f"no token under {keys.all_alive}")


# ---------------------------------------------------------------- envelopes


def envelope(schema: Schema, body: Body, version: tuple[int, int] | None = None,
             extra: Body | None = None) -> bytes:
    """A valid message of ``schema``, re-enveloped with another version and extra body fields."""
    message = msgpack.unpackb(schema.encode(body), raw=False)
    if version is not None:
        message["version"] = list(version)
    message["body"].update(extra or {})
    return msgpack.packb(message, use_bin_type=True)


def wire_array(values: np.ndarray) -> Body:
    """An array as it goes on the wire, unvalidated (to put a value a schema forbids into a message)."""
    little = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("<"))
    return {"dtype": little.dtype.str, "shape": list(little.shape), "data": little.tobytes()}


def other_major(schema: Schema, body: Body) -> bytes:
    """The same message under a major version nobody speaks yet (must be refused)."""
    return envelope(schema, body, (schema.version[0] + 1, 0))


def newer_minor(schema: Schema, body: Body) -> bytes:
    """The same message under a later minor with a field the receiver does not know (must be used)."""
    return envelope(schema, body, (schema.version[0], schema.version[1] + 1), {UNKNOWN_FIELD: [1, "x"]})


def wrong_schema() -> bytes:
    """A well-formed message of a schema no input takes."""
    return ACK.encode({"ok": True})


# ---------------------------------------------------------------- queries


@dataclass(frozen=True)
class Answer:
    reply: bytes | None = None    # the payload of a reply
    error: bytes | None = None    # the payload of an error reply
    problem: str = ""             # no answer, a timeout, more than one answer


def ask(session: zenoh.Session, key: str, payload: bytes, timeout: float | None = None) -> Answer:
    """One query with a raw payload; the single answer it got."""
    timeout = LIMITS.answer_s if timeout is None else timeout
    answers = []
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            answers.append(Answer(reply=reply.ok.payload.to_bytes()))
        else:
            answers.append(Answer(error=reply.err.payload.to_bytes()))
    if not answers:
        return Answer(problem=f"no answer on {key}: nothing serves it, or it went away")
    if answers[0].error == b"Timeout":
        return Answer(problem=f"no answer on {key} within {timeout:.0f} s")
    if len(answers) > 1:
        return Answer(problem=f"{len(answers)} answers on {key} (is more than one service serving it?)")
    return answers[0]


def call(session: zenoh.Session, key: str, payload: bytes, reply: Schema, timeout: float | None = None) -> Body:
    """``shared.client.request`` for a payload made by hand: the decoded reply, or RequestError
    (no answer, an error reply) or WireError (a reply that is not a valid ``reply``)."""
    answer = ask(session, key, payload, timeout)
    if answer.problem:
        raise RequestError(key, answer.problem)
    if answer.error is not None:
        report, _ = decode(ERROR_REPORT, answer.error, key)
        raise RequestError(key, f"refused: {report['reason']}" if report else f"error reply {answer.error[:200]!r}")
    return reply.decode(answer.reply or b"", key)


def decode(schema: Schema, payload: bytes, key: str) -> tuple[Body | None, str]:
    """(body, "") or (None, why the payload is not a valid message of ``schema``)."""
    try:
        return schema.decode(payload, key), ""
    except WireError as exc:
        return None, str(exc)


class Tap:
    """Every message on a key from now on, decoded with a schema (what does not decode is kept too)."""

    def __init__(self, session: zenoh.Session, key: str, schema: Schema):
        self.key, self.schema = key, schema
        self.seen: list[Body] = []
        self.invalid: list[str] = []
        self._inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._sub = session.declare_subscriber(key, lambda s: self._inbox.put(s.payload.to_bytes()))

    def wait(self, match: Callable[[Body], bool], timeout: float | None = None) -> Body | None:
        """The first message (since the tap opened) that ``match``es, waiting up to ``timeout`` s."""
        deadline = time.monotonic() + (LIMITS.answer_s if timeout is None else timeout)
        while True:
            found = next((m for m in self.seen if match(m)), None)
            left = deadline - time.monotonic()
            if found is not None or left <= 0:
                return found
            try:
                payload = self._inbox.get(timeout=min(left, 0.1))
            except queue.Empty:
                continue
            body, problem = decode(self.schema, payload, self.key)
            self.seen.append(body) if body is not None else self.invalid.append(problem)

    def by_frame(self, frame_id: str, timeout: float | None = None) -> Body | None:
        return self.wait(lambda m: m.get("frame_id") == frame_id, timeout)

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> "Tap":
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def errors_tap(session: zenoh.Session, keys: Keys, role: str) -> Tap:
    return Tap(session, keys.errors(role), ERROR_REPORT)


# ---------------------------------------------------------------- refusals


def refused(session: zenoh.Session, keys: Keys, role: str, key: str, payload: bytes, name: str,
            mention: str = "") -> Check:
    """A query the role must refuse: an error reply whose payload is a ``singulate/error_report``
    of the role (its reason naming ``mention``, when given), and that report on NS/errors/ROLE."""
    with errors_tap(session, keys, role) as errors:
        answer = ask(session, key, payload)
        problems, reason = reply_refusal(answer, role, mention)
        if not answer.problem:   # it answered: its report should be on its way
            problems += report_problems(errors, role, key, mention)
    return verdict(name, problems, reason[:160])


def rejected(session: zenoh.Session, keys: Keys, role: str, key: str, payload: bytes, name: str,
             mention: str = "") -> Check:
    """A published message the role must reject: a ``singulate/error_report`` on NS/errors/ROLE."""
    with errors_tap(session, keys, role) as errors:
        session.put(key, payload)
        problems = report_problems(errors, role, key, mention)
        reason = errors.seen[-1]["reason"] if errors.seen else ""
    return verdict(name, problems, reason[:160])


def reply_refusal(answer: Answer, role: str, mention: str = "") -> tuple[list[str], str]:
    """(problems, the refusal's reason) of an answer that should be an error reply."""
    if answer.problem:
        return [answer.problem], ""
    if answer.reply is not None:
        return ["it was answered with an ok reply, as if the request were valid"], ""
    report, problem = decode(ERROR_REPORT, answer.error or b"", "error reply")
    if report is None:
        return [f"the error reply is not a singulate/error_report ({problem})"], ""
    problems = [] if report["role"] == role else [f"the error reply's report names role {report['role']!r}"]
    if mention and mention.lower() not in report["reason"].lower():
        problems.append(f"its reason does not name {mention!r}: {report['reason'][:200]}")
    return problems, report["reason"]


def report_problems(errors: Tap, role: str, key: str, mention: str = "") -> list[str]:
    """What is wrong with the error report that should have arrived on ``errors`` for ``key``."""
    report = errors.wait(lambda m: m["key"] == key, LIMITS.report_s)
    if report is None:
        bad = f" ({len(errors.invalid)} messages there did not decode)" if errors.invalid else ""
        return [f"no singulate/error_report naming {key} on {errors.key} within {LIMITS.report_s:.0f} s{bad}"]
    problems = [] if report["role"] == role else [f"the report on {errors.key} names role {report['role']!r}"]
    if mention and mention.lower() not in report["reason"].lower():
        problems.append(f"the report's reason does not name {mention!r}: {report['reason'][:200]}")
    return problems


def bad_input_checks(session: zenoh.Session, keys: Keys, role: str, key: str, schema: Schema,
                     body: Body) -> list[Check]:
    """A wrong schema and the next major of a valid ``body`` sent to a queryable: both refused."""
    return [
        refused(session, keys, role, key, wrong_schema(), f"a message of another schema on {key} is refused"),
        refused(session, keys, role, key, other_major(schema, body),
                f"{schema.name} {schema.version[0] + 1}.0 (an unknown major) on {key} is refused"),
    ]
