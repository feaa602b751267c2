"""The caller's side of request/reply: one call, a timeout, and errors that name the service."""

from __future__ import annotations

from typing import Any

import zenoh

from shared.messages import ERROR_REPORT
from shared.wire import Schema, WireError

DEFAULT_TIMEOUT_S = 10.0


class RequestError(RuntimeError):
    """No usable answer: nobody serves the key, it timed out, or the service refused."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason = key, reason
        super().__init__(f"request to '{key}' failed: {reason}")


def request(session: zenoh.Session, key: str, schema: Schema, body: dict[str, Any],
            reply_schema: Schema, timeout: float = DEFAULT_TIMEOUT_S) -> dict[str, Any]:
    replies = session.get(key, payload=schema.encode(body), timeout=timeout)
    for reply in replies:
        if reply.ok is not None:
            return reply_schema.decode(reply.ok.payload.to_bytes(), key)
        payload = reply.err.payload.to_bytes()
        try:
            report = ERROR_REPORT.decode(payload, key)
            reason = f"{report['role']} ({report['implementation']}) refused: {report['reason']}"
        except WireError:
            reason = f"error reply: {payload[:500]!r}"
        raise RequestError(key, reason)
    raise RequestError(key, f"no reply: nothing serves this key, or it did not answer within {timeout:.1f} s")
