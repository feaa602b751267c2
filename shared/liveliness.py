"""Who is up: every service's liveliness token, watched as it comes and goes.

A service declares ``<ns>/alive/<role>/<implementation>`` while it runs. The token vanishes the
moment its session ends (a crash, a kill, a lost router), so a watcher learns of a lost service
within milliseconds instead of waiting for a request to time out. The one place to ask who is
up: ``implementations_alive`` / ``roles_alive`` query once; ``AliveWatch`` keeps the roles that
are up and a log of every loss, so a caller can ask "was one of these lost since t?" even when the
service has already come back.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable

import zenoh

from shared.keys import Keys

log = logging.getLogger("liveliness")

LOSSES_KEPT = 256
# after a failed request, how long to look for the loss that explains it: a query to a dead
# service can fail just before its token's deletion arrives
LOSS_GRACE_S = 1.0


@dataclass(frozen=True)
class RerunPolicy:
    """One rule for a trial whose attempt was lost with a service, wherever it runs again (the
    orchestrator for the services it calls, the bench for the orchestrator itself)."""
    wait_s: float = 900.0      # how long a trial waits for the lost service to come back
    max_reruns: int = 5        # attempts run again after lost services, before the trial ends aborted


RERUNS = RerunPolicy()


def implementations_alive(session: zenoh.Session, keys: Keys, timeout: float = 2.0) -> set[tuple[str, str]]:
    """(role, implementation) of every service whose liveliness token is up now: one query, for a
    tool that asks once (a service that follows losses keeps an ``AliveWatch``)."""
    alive = set()
    for reply in session.liveliness().get(keys.all_alive, timeout=timeout):
        if reply.ok is not None:
            parsed = keys.parse_alive(str(reply.ok.key_expr))
            if parsed:
                alive.add(parsed)
    return alive


def roles_alive(session: zenoh.Session, keys: Keys, timeout: float = 2.0) -> set[str]:
    return {role for role, _ in implementations_alive(session, keys, timeout)}


@dataclass(frozen=True)
class Loss:
    role: str
    implementation: str
    at: float          # time.time() when the token's deletion arrived
    monotonic: float


class AliveWatch:
    def __init__(self, session: zenoh.Session, keys: Keys,
                 on_change: Callable[[str, str, bool], None] | None = None):
        self.keys = keys
        self._up: dict[tuple[str, str], int] = {}
        self._losses: list[Loss] = []
        self._changed = threading.Condition()
        self._on_change = on_change
        self._sub = session.liveliness().declare_subscriber(keys.all_alive, self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        parsed = self.keys.parse_alive(str(sample.key_expr))
        if parsed is None:
            return
        up = sample.kind == zenoh.SampleKind.PUT
        with self._changed:
            if up:
                self._up[parsed] = self._up.get(parsed, 0) + 1
            elif parsed in self._up:
                self._up[parsed] -= 1
                if not self._up[parsed]:
                    del self._up[parsed]
                # one instance of the pair is gone: a loss, even if a twin stays up
                self._losses.append(Loss(*parsed, at=time.time(), monotonic=time.monotonic()))
                del self._losses[:-LOSSES_KEPT]
            self._changed.notify_all()
        if self._on_change is not None:
            self._on_change(*parsed, up)

    # ------------------------------------------------------------ queries

    def roles(self) -> set[str]:
        with self._changed:
            return {role for role, _ in self._up}

    def implementations(self) -> set[tuple[str, str]]:
        with self._changed:
            return set(self._up)

    def missing(self, roles: Iterable[str]) -> list[str]:
        up = self.roles()
        return sorted(set(roles) - up)

    def lost_since(self, roles: Iterable[str], since: float, wait: float = 0.0) -> Loss | None:
        """The first loss of one of ``roles`` after ``since`` (a ``time.monotonic()`` value),
        waiting up to ``wait`` s for one to arrive (``LOSS_GRACE_S`` after a failed request)."""
        wanted = set(roles)
        deadline = time.monotonic() + wait
        with self._changed:
            while True:
                loss = next((x for x in self._losses if x.monotonic >= since and x.role in wanted), None)
                left = deadline - time.monotonic()
                if loss is not None or left <= 0:
                    return loss
                self._changed.wait(left)

    # ------------------------------------------------------------ waiting

    def wait_up(self, roles: Iterable[str], timeout: float, every: float = 10.0,
                stop: threading.Event | None = None, who: str = "") -> bool:
        """Block until every role is up; logs who is awaited every ``every`` s. False on timeout
        (or when ``stop`` is set)."""
        wanted = set(roles)
        deadline = time.monotonic() + timeout
        next_log = time.monotonic() + min(every, 2.0)   # a token on its way is not worth a warning
        with self._changed:
            while True:
                missing = wanted - {role for role, _ in self._up}
                if not missing:
                    return True
                now = time.monotonic()
                if now >= deadline or (stop is not None and stop.is_set()):
                    return False
                if now >= next_log:
                    lost = {x.role for x in self._losses}
                    log.warning("%swaiting for %s to %s (%.0f s left)", f"{who}: " if who else "",
                                ", ".join(sorted(missing)), "come back" if missing & lost else "come up",
                                deadline - now)
                    next_log = now + every
                self._changed.wait(min(0.5, deadline - now))

    def wait_change(self, timeout: float) -> None:
        with self._changed:
            self._changed.wait(timeout)

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # the session is already closed
            pass
