"""The trial's ports over Zenoh: requests to simrobot, ranker and planner, frames and proposals
read off their keys, ground truth from the referee's prefix. Any failure is a ``PortError``; the
loss of a service the trial needs (its liveliness token gone) is a ``ServiceLost`` at once, so a
killed planner aborts the trial in milliseconds, not at the end of a request's timeout."""

from __future__ import annotations

import logging
import time
from typing import Callable

import numpy as np
import zenoh

from services.orchestrator.trial import Observation, PortError, plan_request, rank_request
from shared.client import RequestAborted, RequestError, request
from shared.frames import FrameSubscription
from shared.keys import Keys
from shared.liveliness import LOSS_GRACE_S, AliveWatch, Loss
from shared.messages import (
    ACK,
    EXECUTE_REPLY,
    EXECUTE_REQUEST,
    FRAME,
    GROUND_TRUTH,
    GROUND_TRUTH_REQUEST,
    PLAN_REPLY,
    PLAN_REQUEST,
    PROGRESS,
    PROPOSALS,
    RANK_REPLY,
    RANK_REQUEST,
    RESET_REQUEST,
)
from shared.wire import Body, Schema, WireError

log = logging.getLogger("orchestrator")

KEPT = 8          # proposals kept by frame id
FRAMES_KEPT = 2   # 3.6 MB each; a trial only ever waits for the frame its last reset or push made
TRIAL_ROLES = ("simrobot", "perception", "ranker", "planner")   # what a trial cannot go on without


class ServiceLost(PortError):
    """A service the trial needs went away during it."""

    def __init__(self, loss: Loss, during: str):
        self.loss = loss
        super().__init__(f"{loss.role} ({loss.implementation}) lost during {during}: its liveliness token "
                         f"went away at {time.strftime('%H:%M:%S', time.localtime(loss.at))}")


class Latest(FrameSubscription):
    """Messages of one key kept by frame id (shared/frames); a wait that runs out is a PortError."""

    def __init__(self, session: zenoh.Session, key: str, schema: Schema,
                 on_reject: Callable[[WireError], None] | None = None, kept: int = KEPT):
        super().__init__(session, key, schema, kept, on_reject)

    def wait(self, frame_id: str, timeout: float = 30.0, lost: Callable[[str], None] | None = None) -> Body:
        """The message of ``frame_id``; ``lost`` is called while waiting and raises to give up."""
        during = f"the wait for {self.schema.name} of frame {frame_id}"
        try:
            return super().wait(frame_id, timeout, None if lost is None else lambda: lost(during))
        except TimeoutError as exc:
            raise PortError(str(exc)) from None


class ZenohPorts:
    def __init__(self, session: zenoh.Session, keys: Keys, timeouts: dict[str, float] | None = None,
                 on_progress: Callable[[Body], None] | None = None,
                 on_reject: Callable[[WireError], None] | None = None, watch: AliveWatch | None = None):
        self.session, self.keys = session, keys
        self.timeouts = {"reset": 180.0, "rank": 60.0, "plan": 120.0, "execute": 600.0, "perceive": 60.0,
                         "ground_truth": 30.0} | (timeouts or {})
        self.frames = Latest(session, keys.frame, FRAME, on_reject, kept=FRAMES_KEPT)
        self.proposals = Latest(session, keys.proposals, PROPOSALS, on_reject)
        self.on_reject = on_reject   # a reply the trial refuses is reported like a frame it cannot read
        self.watch = watch
        self.armed_at = time.monotonic()   # losses after this abort the trial (``arm`` at its start)
        self._progress = session.declare_publisher(keys.progress)
        self.on_progress = on_progress
        self.ranker: dict[str, str | None] = {}   # who answered the last rank request

    def close(self) -> None:
        self.frames.close()
        self.proposals.close()
        self._progress.undeclare()

    def arm(self) -> None:
        """From now on, the loss of a trial's service aborts what is waiting."""
        self.armed_at = time.monotonic()

    def loss(self, wait: float = 0.0) -> Loss | None:
        """The first loss of a trial's service since ``arm`` (waiting up to ``wait`` s for one)."""
        return None if self.watch is None else self.watch.lost_since(TRIAL_ROLES, self.armed_at, wait)

    def _check_lost(self, during: str) -> None:
        loss = self.loss()
        if loss is not None:
            raise ServiceLost(loss, during)

    def _call(self, what: str, key: str, schema: Schema, body: Body, reply: Schema) -> tuple[Body, float]:
        began = time.perf_counter()
        self._check_lost(what)
        try:
            answer = request(self.session, key, schema, body, reply, timeout=self.timeouts[what],
                             abort=lambda: "lost" if self.loss() is not None else None)
        except RequestAborted:
            self._check_lost(what)
            raise PortError(f"{what}: aborted") from None
        except (RequestError, WireError) as exc:
            if isinstance(exc, WireError):   # a reply that cannot be read: refused, and said so
                self._report(exc)
            # a query can end unanswered a moment before the liveliness token's deletion arrives
            loss = self.loss(wait=LOSS_GRACE_S if isinstance(exc, RequestError) else 0.0)
            if loss is not None:
                raise ServiceLost(loss, what) from None
            raise PortError(f"{what}: {exc}") from None
        return answer, time.perf_counter() - began

    def _report(self, exc: WireError) -> None:
        if self.on_reject is not None:
            self.on_reject(exc)
        else:
            log.warning("%s", exc)

    def _refuse(self, what: str, key: str, schema: Schema, reason: str) -> PortError:
        """A reply that reads but cannot be used (another frame, a wrong count): reported as
        refused on its request's key, and the error that aborts the trial."""
        self._report(WireError(key, schema.name, reason))
        return PortError(f"{what}: {reason}")

    def _observe(self, frame_id: str) -> Observation:
        began = time.perf_counter()
        frame = self.frames.wait(frame_id, self.timeouts["perceive"], self._check_lost)
        proposals = self.proposals.wait(frame_id, self.timeouts["perceive"], self._check_lost)
        wall = time.perf_counter() - began
        perception = float(proposals.get("elapsed") or 0.0)
        return Observation(frame, proposals, {"perception": perception, "transport": max(0.0, wall - perception)})

    def reset(self, scene: Body, context: Body) -> Observation:
        ack, wall = self._call("reset", self.keys.reset, RESET_REQUEST, {"scene": scene, "context": context}, ACK)
        if not ack["ok"]:
            raise PortError(f"reset: {ack.get('error')}")
        observation = self._observe(ack["frame_id"])
        observation.timing["reset"] = wall
        return observation

    def rank(self, observation: Observation, trial: Body) -> tuple[np.ndarray, dict[str, float]]:
        f, p = observation.frame, observation.proposals
        reply, wall = self._call("rank", self.keys.rank, RANK_REQUEST, rank_request(observation, trial), RANK_REPLY)
        scores = reply["scores"]
        if reply["frame_id"] != f["frame_id"] or scores.shape != (len(p["proposals"]["angle"]),):
            raise self._refuse("rank", self.keys.rank, RANK_REPLY,
                               f"the reply is for frame {reply['frame_id']} with {len(scores)} scores; asked for "
                               f"frame {f['frame_id']} with {len(p['proposals']['angle'])} proposals")
        self.ranker = {name: reply.get(name) for name in ("implementation", "weights_sha256", "decision_threshold",
                                                       "clearance_check")}
        return scores, {"ranking": reply["elapsed"], "transport": max(0.0, wall - reply["elapsed"])}

    def plan(self, observation: Observation, scores: np.ndarray, threshold: float | None = None
             ) -> tuple[Body, dict[str, float]]:
        reply, wall = self._call("plan", self.keys.plan, PLAN_REQUEST, plan_request(observation, scores, threshold),
                                 PLAN_REPLY)
        m, k = len(scores), reply.get("proposal")
        if reply["ok"] and (reply.get("trajectory") is None or k is None or not 0 <= k < m):
            raise self._refuse("plan", self.keys.plan, PLAN_REPLY,
                               f"a plan without a trajectory, or for proposal {reply.get('proposal')} of {m}")
        return reply, {"planning": reply["elapsed"], "transport": max(0.0, wall - reply["elapsed"])}

    def execute(self, trajectory: Body, context: Body) -> tuple[Body, Observation, dict[str, float]]:
        reply, wall = self._call("execute", self.keys.execute, EXECUTE_REQUEST, trajectory | {"context": context},
                                 EXECUTE_REPLY)
        if not reply.get("frame_id"):
            raise self._refuse("execute", self.keys.execute, EXECUTE_REPLY,
                               f"the reply names no new frame ({reply.get('error')})")
        timing = reply.get("timing") or {}
        spent = {"execution": timing.get("motion", wall) + timing.get("settle", 0.0),
                 "render": timing.get("render", 0.0)}
        spent["transport"] = max(0.0, wall - sum(spent.values()))
        return reply, self._observe(reply["frame_id"]), spent

    def ground_truth(self) -> tuple[list[Body], dict[str, float]]:
        truth, wall = self._call("ground_truth", self.keys.ground_truth_query, GROUND_TRUTH_REQUEST, {},
                                 GROUND_TRUTH)
        return truth["objects"], {"referee": wall}

    def progress(self, event: Body) -> None:
        try:
            self._progress.put(PROGRESS.encode(event))
        except WireError as exc:
            log.warning("progress not sent: %s", exc)
        if self.on_progress is not None:
            self.on_progress(event)
