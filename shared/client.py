"""The caller's side of request/reply: one call, a timeout, and errors that name the service."""

from __future__ import annotations

import queue
import time
from typing import Any, Callable, Iterable

import zenoh

from shared.messages import ERROR_REPORT
from shared.wire import Schema, WireError

DEFAULT_TIMEOUT_S = 10.0
POLL_S = 0.05          # how often a waiting request looks at its abort check
_DONE = object()

# The role that serves each request key (the key's second-to-last part names its service).
_SERVICE_OF_PART = {"robot": "simrobot", "groundtruth": "simrobot"}


def service_of(key: str) -> str:
    """The role that serves a request key: ``<ns>/planner/plan`` -> planner."""
    parts = key.split("/")
    part = parts[-2] if len(parts) >= 2 else key
    return _SERVICE_OF_PART.get(part, part)


class RequestError(RuntimeError):
    """No usable answer: nobody serves the key, it timed out, or the service refused."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason, self.service = key, reason, service_of(key)
        super().__init__(f"request to {self.service} ('{key}') failed: {reason}")


class RequestAborted(RequestError):
    """The caller's abort check fired while the request was waiting (a service was lost)."""


def request(session: zenoh.Session, key: str, schema: Schema, body: dict[str, Any],
            reply_schema: Schema, timeout: float = DEFAULT_TIMEOUT_S,
            abort: Callable[[], str | None] | None = None) -> dict[str, Any]:
    """Send one query and return the first reply's decoded body. ``abort``, polled while waiting,
    returns a reason to give up early (raised as ``RequestAborted``)."""
    began = time.monotonic()
    replies: queue.SimpleQueue[Any] = queue.SimpleQueue()
    session.get(key, zenoh.handlers.Callback(replies.put, drop=lambda: replies.put(_DONE)),
                payload=schema.encode(body), timeout=timeout)
    while True:
        try:
            reply = replies.get(timeout=POLL_S if abort is not None else timeout + 5.0)
        except queue.Empty:
            why = abort() if abort is not None else "the query never ended"
            if why:
                raise RequestAborted(key, why) from None
            continue
        if reply is _DONE:
            break
        if reply.ok is not None:
            return reply_schema.decode(reply.ok.payload.to_bytes(), key)
        payload = reply.err.payload.to_bytes()
        try:
            report = ERROR_REPORT.decode(payload, key)
            reason = f"{report['role']} ({report['implementation']}) refused: {report['reason']}"
        except WireError:
            reason = f"no answer within {timeout:.1f} s (zenoh timeout)" if payload == b"Timeout" \
                else f"error reply: {payload[:500]!r}"
        raise RequestError(key, reason)
    waited = time.monotonic() - began
    if waited < timeout - 0.5:   # the query ended early: no queryable, or it went away
        raise RequestError(key, f"no reply: nothing serves this key (the query ended after {waited:.1f} s)")
    raise RequestError(key, f"no reply: it did not answer within {timeout:.1f} s")


def settings_in_use(session: zenoh.Session, keys: Any, roles: Iterable[str], timeout: float = 5.0) -> dict[str, Any]:
    """Each role's ``NS/config/ROLE`` reply: {implementation, settings}, or {error} where the role
    does not answer (a replacement service may not serve it)."""
    from shared.messages import CONFIG_REQUEST, SERVICE_CONFIG

    found: dict[str, Any] = {}
    for role in roles:
        try:
            reply = request(session, keys.config(role), CONFIG_REQUEST, {}, SERVICE_CONFIG, timeout=timeout)
            found[role] = {"implementation": reply["implementation"], "settings": dict(reply["settings"])}
            if reply.get("commit"):
                found[role]["commit"] = reply["commit"]
        except (RequestError, WireError) as exc:
            found[role] = {"error": str(exc)}
    return found
