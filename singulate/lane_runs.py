"""``bench --lanes auto``: one run's trials spread over every lane alive on the router.

Each scene is one job, its timeline step 1000 x its index in the run (not the order lanes finish
in). The lanes are checked against the first one found before they get work: a lane whose
services run other settings, another implementation or another commit is refused, by name, and
never used. Records are those of a one-stack run with ``lane`` added (the namespace that ran it).
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any, Callable

import zenoh

from shared.client import settings_in_use
from shared.keys import Keys
from shared.liveliness import AliveWatch
from shared.messages import TRIAL_RECORD
from shared.scene import load_scene, perturb_scene
from shared.session import SessionConfig, open_session
from shared.wire import WireError
from singulate import runs
from singulate.lanes import AGAIN, DONE, LOST, ROLES, Job, LaneDispatcher, lanes_alive

log = logging.getLogger("singulate")

ADMIT_WAIT_S = 2.0   # s a newly admitted lane's watch waits for the tokens it was found by


def lane_differences(reference: dict[str, Any], other: dict[str, Any]) -> list[str]:
    """What a lane's services run differently from the reference lane's (settings_in_use maps):
    role.field names, the commit and the implementation included; none for the namespace."""
    found = []
    for role in ROLES:
        a, b = reference.get(role, {}), other.get(role, {})
        for name in ("implementation", "commit"):
            if a.get(name) != b.get(name):
                found.append(f"{role}.{name} {b.get(name)!r} (not {a.get(name)!r})")
        sa, sb = a.get("settings", {}), b.get("settings", {})
        found += [f"{role}.settings.{k} {sb.get(k)!r} (not {sa.get(k)!r})"
                  for k in sorted(set(sa) | set(sb)) if sa.get(k) != sb.get(k)]
    return found


class LaneAdmission:
    """The lanes of a run: found alive on the router, each checked once before it gets work
    against what the run asks (``against``: its differences from the options) and against the
    first lane admitted (``lane_differences``); ``on_admit`` sees every admitted lane's settings."""

    def __init__(self, session: zenoh.Session, base: str, against: Callable[[dict[str, Any]], list[str]],
                 on_admit: Callable[[dict[str, dict[str, Any]], dict[str, Any]], None] | None = None):
        self.session, self.base, self.against, self.on_admit = session, base, against, on_admit
        self.reference: dict[str, Any] | None = None
        self.admitted: dict[str, dict[str, Any]] = {}
        self.refused: set[str] = set()
        self.watches: dict[str, AliveWatch] = {}

    def find(self) -> list[str]:
        """The lanes alive now that match the reference (the first lane admitted)."""
        usable = []
        for namespace in lanes_alive(self.session, self.base):
            if namespace in self.refused:
                continue
            if namespace not in self.admitted and not self._admit(namespace):
                continue
            usable.append(namespace)
        return usable

    def _admit(self, namespace: str) -> bool:
        settings = settings_in_use(self.session, Keys(namespace), ROLES)
        differences = self.against(settings)
        if self.reference is None and not differences:   # the first lane that runs what was asked
            self.reference = settings
        differences += lane_differences(self.reference or settings, settings)
        if differences:
            self.refused.add(namespace)
            log.error("lane %s refused: it runs %s", namespace, "; ".join(differences[:8]))
            return False
        self.admitted[namespace] = settings
        self.watches[namespace] = watch = AliveWatch(self.session, Keys(namespace))
        watch.wait_up(ROLES, ADMIT_WAIT_S)   # its history comes in a moment: not a lane lost at once
        if self.on_admit is not None:
            self.on_admit(self.admitted, self.reference or settings)
        return True

    def close(self) -> None:
        for watch in self.watches.values():
            watch.close()


def lanes_manifest(admitted: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each admitted lane's commit, role by role, for a run's manifest."""
    return {ns: {role: s.get("commit") for role, s in found.items()} for ns, found in admitted.items()}


class LaneRun:
    """The state of one run over lanes: its logs, the lanes admitted and refused, each trial's tries."""

    def __init__(self, session: zenoh.Session, config: SessionConfig, options: Any, run_dir: Path):
        self.session, self.config, self.options, self.run_dir = session, config, options, run_dir
        self.results = runs.ResultsLog(run_dir / runs.RESULTS)
        self.aborted = runs.ResultsLog(run_dir / runs.ABORTED)
        self.lock = threading.Lock()
        self.lanes = LaneAdmission(session, config.namespace, self._against_options, self._manifest)
        self.find, self.watches = self.lanes.find, self.lanes.watches
        self.tries: dict[int, list[dict[str, Any]]] = {}   # job index -> its aborted attempts

    def _manifest(self, admitted: dict[str, dict[str, Any]], reference: dict[str, Any]) -> None:
        runs.update_manifest(self.run_dir, {"lanes": lanes_manifest(admitted), "settings": reference})

    def _against_options(self, settings: dict[str, Any]) -> list[str]:
        """What a lane runs otherwise than the run asks for (its ranker, push lengths, stop rule)."""
        from singulate.bench import implementation_of, stack_differences

        found = stack_differences(settings, self.options.lengths, self.options.stop_rule)
        ranker = settings.get("ranker", {}).get("implementation")
        if ranker != implementation_of(self.options.ranker):
            found.append(f"ranker {ranker!r} (not {self.options.ranker!r})")
        return found

    def work(self, namespace: str, job: Job) -> str:
        from singulate.bench import _rerun, _trial  # bench imports this module: no cycle at load

        keys, watch, (scene, scene_file) = Keys(namespace), self.watches[namespace], job.item
        if watch.missing(ROLES):
            return LOST
        record = _trial(self.session, keys, self.options, scene, 1000 * job.index, watch)
        earlier = self.tries.setdefault(job.index, [])
        record |= {"scene_file": scene_file, "attempt": len(earlier) + 1, "reruns": list(earlier), "lane": namespace}
        lost = bool(watch.missing(ROLES))
        final = record["termination"] != "aborted" or (not lost and len(earlier) >= self.options.retries)
        with self.lock:
            if record["termination"] == "aborted":
                self.aborted.append(record)
                earlier.append(_rerun(record))
            if final:
                self.results.append(record)
                job.record = record
        if final:
            return DONE
        return LOST if lost else AGAIN


def run_on_lanes(config: SessionConfig, options: Any, run_dir: Path, progress: Any) -> list[dict[str, Any]]:
    """Every scene of the run not finished yet, over the lanes; returns the finished records."""
    from singulate.bench import _scene_file

    done = runs.finished_trials(run_dir)
    jobs = []
    for index, path in enumerate(options.scenes):
        scene = perturb_scene(load_scene(path), options.seed)
        if scene["name"] not in done:
            jobs.append(Job(index, (scene, _scene_file(path))))
    if done:
        print(f"resuming {run_dir}: {len(done)} trials done, {len(jobs)} to run", flush=True)
    with open_session(config) as session:
        lane_run = LaneRun(session, config, options, run_dir)

        def on_attempt(sample: zenoh.Sample) -> None:   # an attempt a lane's orchestrator aborted and reran
            try:
                record = TRIAL_RECORD.decode(sample.payload.to_bytes(), str(sample.key_expr))
            except WireError as exc:
                log.warning("%s", exc)
                return
            with lane_run.lock:
                lane_run.aborted.append(record | {"lane": str(sample.key_expr).rsplit("/orchestrator/", 1)[0]})

        sub = session.declare_subscriber("**/orchestrator/attempt", on_attempt)
        try:
            LaneDispatcher(lane_run.find, lane_run.work, done=lambda job: progress.finished(job.record)).run(jobs)
        finally:
            sub.undeclare()
            lane_run.lanes.close()
    return runs.final_records(run_dir)
