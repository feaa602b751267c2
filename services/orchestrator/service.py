"""orchestrator's Zenoh adapter: trial requests in, one trial record out per request (trials run
one at a time), progress on ``<ns>/orchestrator/progress`` as each push ends.

A trial whose service is lost (its liveliness token gone) is aborted at once; the aborted
attempt is published on ``<ns>/orchestrator/attempt``; the orchestrator waits for every service
to be back and runs the trial again from its starting scene. The reply is the one final record.
"""

from __future__ import annotations

from services.orchestrator.config import OrchestratorSettings
from services.orchestrator.ports import TRIAL_ROLES, ZenohPorts
from services.orchestrator.trial import TrialSpec, aborted_record, run_trial
from services.orchestrator.viz import TrialViz, VizPorts
from shared.client import RequestError, request
from shared.liveliness import RERUNS, AliveWatch
from shared.messages import ABORT_REQUEST, ACK, TRIAL_RECORD, TRIAL_REQUEST
from shared.scene import SceneError, validate_scene
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig
from shared.wire import WireError


class OrchestratorService(Service):
    role = "orchestrator"

    def __init__(self, config: SessionConfig, settings: OrchestratorSettings | None = None):
        super().__init__(config, implementation="paper-protocol")
        self.settings = settings or OrchestratorSettings()
        self.viz = TrialViz(threshold=self.settings.positive_threshold)
        self.watch = AliveWatch(self.session, self.keys, on_change=self._on_alive_change)
        self.ports = ZenohPorts(self.session, self.keys, {"rank": self.settings.rank_timeout_s},
                                on_progress=self.viz.progress, watch=self.watch,
                                on_reject=lambda exc: self.report_error(exc.key, exc.schema, exc.reason))
        self._publish_attempt = self.publisher(self.keys.attempt, TRIAL_RECORD)
        self.on_query(self.keys.trial, TRIAL_REQUEST, self.handle_trial)

    def close(self) -> None:
        self.ports.close()
        self.watch.close()
        super().close()

    def _on_alive_change(self, role: str, implementation: str, up: bool) -> None:
        if role in TRIAL_ROLES:
            (self.log.info if up else self.log.warning)("%s (%s) %s", role, implementation,
                                                        "is up" if up else "went away")

    def handle_trial(self, body: Body, key: str) -> tuple:
        try:
            scene = validate_scene(dict(body["scene"]), f"trial {body['trial_id']} scene")
        except SceneError as exc:
            raise Rejected(str(exc)) from None
        spec = TrialSpec(trial_id=body["trial_id"], scene=scene, experiment=body["experiment"],
                         method=body["method"], referee_stop=body["referee_stop"], max_pushes=body.get("max_pushes"),
                         step=body.get("step") or 0, seed=body.get("seed") or 0,
                         positive_threshold=self.settings.positive_threshold, stop_rule=self.settings.stop_rule,
                         separation_gap=self.settings.separation_gap)
        reruns: list[Body] = []
        while True:
            if not self.watch.wait_up(TRIAL_ROLES, RERUNS.wait_s, stop=self.stopping, who=f"trial {spec.trial_id}"):
                missing = self.watch.missing(TRIAL_ROLES)
                record = aborted_record(spec, f"{', '.join(missing)} did not come back within {RERUNS.wait_s:.0f} s")
                record["missing"] = missing[0] if missing else ""
                break
            self.ports.ranker = {}
            self.ports.arm()
            record = run_trial(VizPorts(self.ports, self.viz), spec)
            loss = self.ports.loss() if record["termination"] == "aborted" else None
            if loss is None:
                break
            record |= {"missing": loss.role, "lost_at": round(loss.at, 4)}
            attempt, given_up = len(reruns) + 1, len(reruns) >= RERUNS.max_reruns
            self.log.error("trial %s attempt %d aborted: %s", spec.trial_id, attempt, record["reason"])
            if not given_up:   # the last aborted attempt is the reply itself, not one of its reruns
                self._publish_attempt(record | {"attempt": attempt})
                reruns.append({"attempt": attempt, "termination": "aborted", "reason": record["reason"],
                               "missing": loss.role, "lost_at": record["lost_at"]})
            if loss.role != "simrobot":
                self._abort_robot()
            if given_up:
                break
        record["ranker"] = self.ports.ranker
        record["reruns"] = reruns
        self.log.info("trial %s (%s, ranker %s): %s after %d pushes, success %s", spec.trial_id, scene["name"],
                      self.ports.ranker.get("implementation"), record["termination"], record["pushes"],
                      record["success"])
        if record["termination"] == "aborted":
            self.log.error("trial %s aborted: %s", spec.trial_id, record["reason"])
        return TRIAL_RECORD, record

    def _abort_robot(self) -> None:
        """Stop a motion of the aborted attempt now rather than after it ends (best effort)."""
        try:
            request(self.session, self.keys.abort, ABORT_REQUEST, {}, ACK, timeout=2.0)
        except (RequestError, WireError) as exc:
            self.log.info("abort of the robot's motion not answered: %s", exc)
