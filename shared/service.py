"""A small base for every service: liveliness, inputs fed to worker lanes, errors, shutdown.

Zenoh callbacks only hand a sample or query to an inbox; the work runs on a worker thread (a
"lane"). Inputs that must be served while a long job runs (an abort during an execution) go on a
lane of their own. Whatever an input cannot use is rejected with a log line and an
``singulate/error_report`` on ``<ns>/errors/<role>``, and the service keeps serving.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Any, Callable

import zenoh

from shared.messages import CONFIG_REQUEST, ERROR_REPORT, SERVICE_CONFIG
from shared.records import git_commit
from shared.session import SessionConfig, open_session
from shared.wire import Body, Schema, WireError

MessageHandler = Callable[[Body, str], None]
QueryHandler = Callable[[Body, str], tuple[Schema, Body]]

INBOX_LIMIT = 64


def setup_logging(level: int = logging.INFO) -> None:
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


class StopOnSignal:
    """SIGTERM and SIGINT raise a plain flag. A handler that takes a lock (``Event.set``) can
    deadlock against itself when a second signal lands while the first holds that lock."""

    def __init__(self) -> None:
        self.raised = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._raise)

    def _raise(self, *_: object) -> None:
        self.raised = True

    def wait(self, timeout: float) -> bool:
        """Sleep up to ``timeout`` s, waking early on a signal; True once one came."""
        deadline = time.monotonic() + timeout
        while not self.raised and time.monotonic() < deadline:
            time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))
        return self.raised


class Rejected(Exception):
    """Raised by a handler for a request it cannot serve; becomes an error reply, not a crash."""


@dataclass
class _Refusal:
    """A bad input or a failed handler: its error report, already published (a query gets it too)."""
    report: bytes


@dataclass
class _Input:
    key: str
    schema: Schema
    handler: Callable[..., Any]
    newest_only: bool


class _Lane:
    """A worker thread and its bounded inbox of (input, payload, query)."""

    def __init__(self, name: str, service: "Service"):
        self.name, self.service = name, service
        self.cond = threading.Condition()
        self.items: deque[tuple[_Input, bytes, zenoh.Query | None]] = deque()
        self.thread = threading.Thread(target=self._loop, name=f"lane-{name}", daemon=True)

    def push(self, inp: _Input, payload: bytes, query: zenoh.Query | None) -> None:
        with self.cond:
            if inp.newest_only:
                self.items = deque(item for item in self.items if item[0] is not inp)
            if len(self.items) >= INBOX_LIMIT:
                dropped = self.items.popleft()
                self.service.log.warning("inbox of lane %s full: dropped one from %s", self.name, dropped[0].key)
            self.items.append((inp, payload, query))
            self.cond.notify()

    def _loop(self) -> None:
        while not self.service.stopping.is_set():
            with self.cond:
                if not self.items:
                    self.cond.wait(0.2)
                    continue
                inp, payload, query = self.items.popleft()
            try:
                self.service._dispatch(inp, payload, query)
            except Exception:  # never lose the lane: the next input must still be served
                self.service.log.exception("lane %s: dispatch of %s failed", self.name, inp.key)


class Service:
    """Subclass, register inputs in ``__init__`` with ``on_message`` / ``on_query``, call ``run``."""

    role = "service"

    def __init__(self, config: SessionConfig, implementation: str):
        if config.identity is None:   # a service shows the certificate of its role
            config = replace(config, identity=self.role)
        self.config = config
        self.implementation = implementation
        self.keys = config.keys
        self.log = logging.getLogger(self.role)
        self.stopping = threading.Event()
        self.session = open_session(config)
        self._lanes: dict[str, _Lane] = {}
        self._declared: list[Any] = []
        self._errors = self.session.declare_publisher(self.keys.errors(self.role))

    # ------------------------------------------------------------ inputs and outputs

    def on_message(self, key: str, schema: Schema, handler: MessageHandler,
                   newest_only: bool = True, lane: str = "main") -> None:
        inp = _Input(key, schema, handler, newest_only=newest_only)
        target = self._lane(lane)
        self._declared.append(self.session.declare_subscriber(
            key, lambda sample: target.push(inp, sample.payload.to_bytes(), None)))

    def serve_settings(self, settings: Body) -> None:
        """Answer ``NS/config/ROLE`` with the settings in use, on a lane of its own (never behind work)."""
        reply = {"role": self.role, "implementation": self.implementation, "settings": settings,
                 "commit": git_commit()}   # once, at start: a lane on other code is refused by it
        self.on_query(self.keys.config(self.role), CONFIG_REQUEST, lambda body, key: (SERVICE_CONFIG, reply),
                      lane="config")

    def on_query(self, key: str, schema: Schema, handler: QueryHandler, lane: str = "main") -> None:
        inp = _Input(key, schema, handler, newest_only=False)
        target = self._lane(lane)

        def enqueue(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            target.push(inp, payload, query)

        self._declared.append(self.session.declare_queryable(key, enqueue))

    def publisher(self, key: str, schema: Schema) -> Callable[[Body], None]:
        pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._declared.append(pub)
        return lambda body: pub.put(schema.encode(body))

    def report_error(self, key: str, schema: str, reason: str) -> bytes:
        """Log what was rejected and publish it on the errors key; returns the encoded report."""
        self.log.error("rejected on %s (schema %s): %s", key, schema, reason)
        report = ERROR_REPORT.encode({
            "role": self.role, "implementation": self.implementation,
            "key": key, "schema": schema, "reason": reason[:16000], "time": time.time(),
        })
        self._errors.put(report)
        return report

    # ------------------------------------------------------------ running

    def run(self) -> None:
        """Serve until SIGTERM / SIGINT (or ``stop()``), then close everything."""
        signals = StopOnSignal() if threading.current_thread() is threading.main_thread() else None
        token = self.session.liveliness().declare_token(self.keys.alive(self.role, self.implementation))
        for lane in self._lanes.values():
            lane.thread.start()
        self.log.info("%s (%s) up on namespace %s", self.role, self.implementation, self.keys.namespace)
        try:
            while not self.stopping.wait(0.2):
                if signals is not None and signals.raised:
                    self.stop()
        finally:
            token.undeclare()
            for lane in self._lanes.values():
                lane.thread.join(timeout=5.0)
            self.close()
            self.log.info("stopped")

    def stop(self) -> None:
        self.stopping.set()

    def close(self) -> None:
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared.clear()
        self.session.close()

    # ------------------------------------------------------------ internals

    def _lane(self, name: str) -> _Lane:
        if name not in self._lanes:
            self._lanes[name] = _Lane(name, self)
        return self._lanes[name]

    def _dispatch(self, inp: _Input, payload: bytes, query: zenoh.Query | None) -> None:
        try:
            outcome = self._handle(inp, payload)
            if query is None:
                return
            if isinstance(outcome, _Refusal):
                query.reply_err(outcome.report)
            else:
                schema, reply = outcome
                query.reply(inp.key, schema.encode(reply))
        finally:
            if query is not None:
                query.drop()

    def _handle(self, inp: _Input, payload: bytes) -> "tuple | _Refusal":
        """The handler's result, or the refusal reported (and answered) for a bad input or a failure."""
        try:
            body = inp.schema.decode(payload, inp.key)
        except WireError as exc:
            return _Refusal(self.report_error(exc.key, exc.schema, exc.reason))
        except Exception as exc:  # a validation bug must still end in a rejection, not a dead lane
            self.log.exception("decoding on %s failed", inp.key)
            return _Refusal(self.report_error(inp.key, inp.schema.name,
                                              f"could not be decoded: {type(exc).__name__}: {exc}"))
        try:
            return inp.handler(body, inp.key)
        except Rejected as exc:
            return _Refusal(self.report_error(inp.key, inp.schema.name, str(exc)))
        except Exception as exc:  # a bug or a failed dependency: report, keep serving
            self.log.exception("handler for %s failed", inp.key)
            return _Refusal(self.report_error(inp.key, inp.schema.name, f"{type(exc).__name__}: {exc}"))
