"""Messages kept by frame id: the one buffer behind every "wait for the message of frame X".

``FrameBuffer`` holds the last ``kept`` items by frame id (oldest dropped first) and lets a reader
wait for one; ``FrameSubscription`` fills one from a Zenoh key, decoding each message on arrival.
The orchestrator's ports, the planner's frames and the tools' waits all use them.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from typing import Callable, Generic, TypeVar

import zenoh

from shared.wire import Body, Schema, WireError

log = logging.getLogger("frames")

T = TypeVar("T")
POLL_S = 0.05   # how often a waiter's ``lost`` check runs


class FrameBuffer(Generic[T]):
    def __init__(self, kept: int):
        self.kept = kept
        self._items: OrderedDict[str, T] = OrderedDict()
        self._changed = threading.Condition()

    def put(self, frame_id: str, item: T) -> None:
        with self._changed:
            self._items[frame_id] = item
            while len(self._items) > self.kept:
                self._items.popitem(last=False)
            self._changed.notify_all()

    def wait(self, frame_id: str, timeout: float, lost: Callable[[], None] | None = None) -> T | None:
        """The item of ``frame_id``, or None after ``timeout`` s; ``lost`` runs while waiting and
        raises to give up early."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while frame_id not in self._items:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                if lost is not None:
                    lost()
                self._changed.wait(min(POLL_S, left) if lost is not None else left)
            return self._items[frame_id]


class FrameSubscription:
    """A key's messages (each with a ``frame_id``) decoded on arrival and kept by frame id. Declare
    it before the request that makes the message, so none is missed."""

    def __init__(self, session: zenoh.Session, key: str, schema: Schema, kept: int = 8,
                 on_reject: Callable[[WireError], None] | None = None):
        self.key, self.schema, self.on_reject = key, schema, on_reject
        self.buffer: FrameBuffer[Body] = FrameBuffer(kept)
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            body = self.schema.decode(sample.payload.to_bytes(), self.key)
        except WireError as exc:
            (self.on_reject or (lambda e: log.warning("%s", e)))(exc)
            return
        self.buffer.put(body["frame_id"], body)

    def wait(self, frame_id: str, timeout: float = 30.0, lost: Callable[[], None] | None = None) -> Body:
        """The message of ``frame_id``; TimeoutError after ``timeout`` s."""
        body = self.buffer.wait(frame_id, timeout, lost)
        if body is None:
            raise TimeoutError(f"no {self.schema.name} for frame {frame_id} on {self.key} within {timeout:.0f} s")
        return body

    def close(self) -> None:
        self._sub.undeclare()
