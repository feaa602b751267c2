"""``collect --lanes auto``: one collection's scenes spread over every lane alive on the router.

Each scene is one job, run on the first lane free; a lane with a labeller alive
(``singulate up --lanes N --labeller``) labels its own frames, others are labelled by this
process's workers. Scenes finish out of order and are stored in scene order, each taking the next
interaction indices, so the data are those of the same collection on one stack. The scenes are
handed out in rounds, each of as many scenes as can still be stored whole: no scene holds more
interactions than its push limit, so no scene of a round runs for nothing.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

from privileged.pool import LabelPool
from services.orchestrator.ports import Latest, ZenohPorts
from shared.keys import Keys
from shared.messages import GROUND_TRUTH
from shared.session import SessionConfig, open_session
from shared.singulation import push_budget
from shared.wire import Body
from singulate.collect import (
    NEED,
    CollectOptions,
    DenseLabels,
    LocalLabels,
    RemoteLabels,
    SceneStore,
    collect_differences,
    collect_scene,
    new_labeller,
    objects_for,
    scene_for,
)
from singulate.lane_runs import LaneAdmission, lanes_manifest
from singulate.lanes import DONE, LOST, Job, LaneDispatcher

log = logging.getLogger("singulate")
TOKENS_S = 10.0   # s a new lane's watch may take to see the tokens alive


def most_interactions(options: CollectOptions) -> int:
    """The most interactions one scene can give: its push limit, else the largest pile's budget."""
    return options.max_pushes or push_budget(objects_for(options.family, options.objects)[1])


class _Lane:
    """What one lane's scenes use: its ports, its ground truth, who labels its frames."""

    def __init__(self, session: Any, namespace: str, watch: Any, pool: LabelPool | None):
        keys = Keys(namespace)
        self.keys, self.watch = keys, watch
        watch.wait_up(NEED, timeout=TOKENS_S)   # the watch is new: the tokens it already has are on their way
        labeller = pool is not None and watch.wait_up(("labeller",), timeout=TOKENS_S / 5)
        self.ports = ZenohPorts(session, keys, watch=watch)
        self.truth = Latest(session, keys.ground_truth_frame, GROUND_TRUTH)
        local = LocalLabels(session, keys, pool) if pool is not None else None
        self.remote = RemoteLabels(session, keys, local) if local is not None and labeller else None
        self.labels = self.remote or local
        if pool is not None:
            log.info("lane %s: frames labelled %s", namespace, "by its labeller" if self.remote else "here")

    def close(self) -> None:
        self.truth.close()
        self.ports.close()
        if self.remote is not None:
            self.remote.close()


class LaneCollection:
    """The scenes of one collection over lanes, stored in scene order as they finish."""

    def __init__(self, session: Any, config: SessionConfig, options: CollectOptions, store: SceneStore,
                 pool: LabelPool | None):
        self.session, self.options, self.store, self.pool = session, options, store, pool
        self.admission = LaneAdmission(session, config.namespace, lambda s: collect_differences(s, options),
                                       self._note_lanes)
        self.lanes: dict[str, _Lane] = {}
        self.lock = threading.Lock()
        self.finished: dict[int, tuple[Any, Body]] = {}
        self.next_stored = 0

    def _note_lanes(self, admitted: dict[str, dict[str, Any]], reference: dict[str, Any]) -> None:
        self.store.sitting["lanes"] = lanes_manifest(admitted)

    def _lane(self, namespace: str) -> _Lane:
        with self.lock:
            if namespace not in self.lanes:
                self.lanes[namespace] = _Lane(self.session, namespace, self.admission.watches[namespace], self.pool)
            return self.lanes[namespace]

    def work(self, namespace: str, job: Job) -> str:
        lane = self._lane(namespace)
        if lane.watch.missing(NEED):
            return LOST
        scene = scene_for(job.index, self.options.seed, self.options.family, self.options.objects)
        dense = DenseLabels(self.session, lane.keys, scene, lane.labels, self.options.verdicts) \
            if lane.labels is not None else None
        labeller = new_labeller(lane.truth, scene, job.index, self.options, dense)
        record = collect_scene(lane.ports, scene, job.index, self.options, labeller)
        if record["termination"] == "aborted" and lane.watch.missing(NEED):
            return LOST   # the lane went away mid-scene: the scene runs again, whole, elsewhere
        job.record = (labeller, record | {"lane": namespace})
        return DONE

    def done(self, job: Job) -> None:
        """Under the dispatcher's lock: store every scene whose turn has come."""
        self.finished[job.index] = job.record
        while self.next_stored in self.finished:
            labeller, record = self.finished.pop(self.next_stored)
            self.store.after(labeller, record)
            self.next_stored += 1

    def run(self, index: int) -> None:
        """Rounds of scenes from ``index`` on until the store holds what was asked."""
        self.next_stored = index
        try:
            while (left := self.options.interactions - self.store.have - self.store.collected) > 0:
                count = max(1, math.ceil(left / most_interactions(self.options)))
                jobs = [Job(i, None) for i in range(self.next_stored, self.next_stored + count)]
                LaneDispatcher(self.admission.find, self.work, done=self.done).run(jobs)
        finally:
            self.store.join()   # the last scene's labels, while the lanes' session is open
            for lane in self.lanes.values():
                lane.close()
            self.admission.close()


def collect_on_lanes(config: SessionConfig, options: CollectOptions, store: SceneStore, pool: LabelPool | None,
                     index: int) -> None:
    """The collection from scene ``index`` on, over the lanes of ``config``'s namespace."""
    with open_session(config) as session:
        LaneCollection(session, config, options, store, pool).run(index)
