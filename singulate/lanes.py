"""Lanes: whole stacks under their own namespaces on one router, and a run spread over them.

A lane is one stack (simrobot, perception, ranker, planner, orchestrator) under the namespace
``<base>-lane<i>`` (``singulate up --lanes N`` starts N of them on this host). ``bench --lanes
auto`` finds every lane alive on the router by liveliness and runs each scene on the first lane
free, one trial per lane at a time; a lane that comes up mid-run is used, and the trial of a
lane that goes away runs again on another. Trials depend on nothing before them, so the records
are those of the same run on one stack.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import zenoh

log = logging.getLogger("singulate")

LANE_TAG = "-lane"
ROLES = ("simrobot", "perception", "ranker", "planner", "orchestrator")
DISCOVERY_S = 5.0    # how often a run looks for lanes that came up


def lane_namespace(base: str, index: int) -> str:
    return f"{base}{LANE_TAG}{index}"


def lane_index(base: str, namespace: str) -> int | None:
    """``i`` of ``<base>-lane<i>``, else None."""
    found = re.fullmatch(re.escape(base + LANE_TAG) + r"(\d+)", namespace)
    return int(found.group(1)) if found else None


def lane_roles(session: zenoh.Session, base: str, timeout: float = 2.0) -> dict[str, set[str]]:
    """The roles with a liveliness token up in each lane namespace of ``base`` (one liveliness
    query over every namespace; a claim of ``singulate lane`` counts as the role ``lane``)."""
    roles: dict[str, set[str]] = {}
    for reply in session.liveliness().get("**/alive/*/*", timeout=timeout):
        if reply.ok is None:
            continue
        parts = str(reply.ok.key_expr).split("/")   # NS (one or more words)/alive/ROLE/IMPLEMENTATION
        namespace = "/".join(parts[:-3])
        if len(parts) >= 4 and parts[-3] == "alive" and lane_index(base, namespace) is not None:
            roles.setdefault(namespace, set()).add(parts[-2])
    return roles


def lanes_alive(session: zenoh.Session, base: str, timeout: float = 2.0) -> list[str]:
    """The namespaces of the lanes of ``base`` whose every role has its liveliness token up, in
    lane order."""
    alive = [ns for ns, found in lane_roles(session, base, timeout).items() if set(ROLES) <= found]
    return sorted(alive, key=lambda ns: lane_index(base, ns) or 0)


CLAIM_ROLE = "lane"   # NS-lane<i>/alive/lane/<session id>: who holds lane i (``singulate lane``)
CLAIM_SETTLE_S = 1.5  # s a claim waits for rival claims of the same index to show


def claim_lane(session: zenoh.Session, base: str, settle_s: float = CLAIM_SETTLE_S, tries: int = 64
               ) -> tuple[int, Any]:
    """The lowest lane index no one holds, and the liveliness token that holds it for as long as
    it is kept. Lanes started at once (compose's replicas) may claim the same index: after
    ``settle_s`` the claim of the smallest session id keeps it, the others try the next one."""
    me = str(session.zid())
    for _ in range(tries):
        taken = {lane_index(base, namespace) for namespace in lane_roles(session, base)}
        index = next(i for i in range(len(taken) + 1) if i not in taken)
        prefix = f"{lane_namespace(base, index)}/alive/{CLAIM_ROLE}"
        token = session.liveliness().declare_token(f"{prefix}/{me}")
        time.sleep(settle_s)
        rivals = sorted(str(r.ok.key_expr).rsplit("/", 1)[1]
                        for r in session.liveliness().get(f"{prefix}/*", timeout=2.0) if r.ok is not None)
        if not rivals or rivals[0] == me:
            return index, token
        token.undeclare()
        time.sleep(settle_s * (rivals.index(me) if me in rivals else 1) / 4)   # lose in turn, not all at once
    raise RuntimeError(f"no lane of {base} could be claimed in {tries} tries")


@dataclass
class Job:
    index: int                 # the scene's place in the run: its timeline step is 1000 * index
    item: Any                  # what the worker needs (the scene)
    record: Any = None         # what it gave, once done


DONE, AGAIN, LOST = "done", "again", "lost"   # what ``work`` says of a job


class LaneDispatcher:
    """Runs ``work(namespace, job)`` for every job, one job per lane at a time, over the lanes
    ``find()`` returns (asked again every ``DISCOVERY_S``). ``work`` returns DONE; AGAIN (the job
    is to run once more, anywhere); or LOST (its lane went away: the job goes back for another
    lane and that lane is left until it is found again). ``done`` sees each finished job under
    one lock, in finishing order."""

    def __init__(self, find: Callable[[], list[str]], work: Callable[[str, Job], str],
                 done: Callable[[Job], None] | None = None, discovery_s: float = DISCOVERY_S):
        self.find, self.work, self.done, self.discovery_s = find, work, done, discovery_s
        self.jobs: queue.Queue[Job] = queue.Queue()
        self.lock = threading.Lock()
        self.busy: set[str] = set()
        self.left = 0
        self.failed: BaseException | None = None

    def run(self, jobs: list[Job], wait_s: float = 900.0) -> None:
        """Until every job is done; raises RuntimeError when no lane has been alive for ``wait_s``."""
        for job in jobs:
            self.jobs.put(job)
        self.left = len(jobs)
        threads: list[threading.Thread] = []
        idle_since = time.monotonic()
        while self.left and self.failed is None:
            for namespace in self.find():
                with self.lock:
                    if namespace in self.busy:
                        continue
                    self.busy.add(namespace)
                log.info("lane %s joins the run", namespace)
                thread = threading.Thread(target=self._lane, args=(namespace,), name=namespace, daemon=True)
                thread.start()
                threads.append(thread)
            with self.lock:
                if self.busy:
                    idle_since = time.monotonic()
                elif time.monotonic() - idle_since > wait_s:
                    raise RuntimeError(f"no lane alive for {wait_s:.0f} s, {self.left} trials left")
            time.sleep(self.discovery_s if self.busy else min(self.discovery_s, 1.0))
        for thread in threads:
            thread.join()
        if self.failed is not None:
            raise self.failed

    def _lane(self, namespace: str) -> None:
        try:
            while True:
                try:
                    job = self.jobs.get_nowait()
                except queue.Empty:
                    return
                outcome = self.work(namespace, job)
                if outcome != DONE:
                    self.jobs.put(job)
                    if outcome == LOST:
                        log.warning("lane %s went away: trial %d runs again on another lane", namespace, job.index)
                        return
                    continue
                with self.lock:
                    self.left -= 1
                    if self.done is not None:
                        self.done(job)
        except BaseException as exc:   # the run stops and says why, not a silent lane
            self.failed = exc
        finally:
            with self.lock:
                self.busy.discard(namespace)
