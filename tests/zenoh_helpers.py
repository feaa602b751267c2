"""Small helpers the end-to-end tests share."""

import time

from shared.wire import Schema


def receive(subscriber, schema: Schema, count: int, timeout: float = 10.0) -> list[dict]:
    """Up to ``count`` decoded messages from a FIFO subscriber, waiting at most ``timeout`` seconds."""
    deadline, seen = time.monotonic() + timeout, []
    while len(seen) < count and time.monotonic() < deadline:
        sample = subscriber.try_recv()
        if sample is None:
            time.sleep(0.05)
            continue
        seen.append(schema.decode(sample.payload.to_bytes()))
    return seen
