"""Small helpers the end-to-end tests share."""

import os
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


def processes_of(namespace: str) -> list[int]:
    """Pids whose environment names this namespace (a stack's router, sink and services)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as f:
                    if f"SINGULATE_NAMESPACE={namespace}".encode() in f.read().split(b"\0"):
                        found.append(int(entry))
            except OSError:
                pass
    return found
