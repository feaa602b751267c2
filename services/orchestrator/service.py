"""orchestrator's Zenoh adapter: trial requests in, one trial record out per request (trials run
one at a time), progress on ``<ns>/orchestrator/progress`` as each push ends."""

from __future__ import annotations

import numpy as np

from services.orchestrator.ports import ZenohPorts
from services.orchestrator.trial import TrialSpec, run_trial
from shared.messages import TRIAL_RECORD, TRIAL_REQUEST
from shared.scene import SceneError, validate_scene
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig
from shared.viz import Viz, blueprint


class OrchestratorService(Service):
    role = "orchestrator"

    def __init__(self, config: SessionConfig):
        super().__init__(config, implementation="paper-protocol")
        self.viz = Viz("orchestrator")
        if self.viz.enabled:
            self.viz.rec.send_blueprint(blueprint())
        self.ports = ZenohPorts(self.session, self.keys, on_progress=self._on_progress)
        self.on_query(self.keys.trial, TRIAL_REQUEST, self.handle_trial)

    def close(self) -> None:
        self.ports.close()
        super().close()

    def handle_trial(self, body: Body, key: str) -> tuple:
        try:
            scene = validate_scene(dict(body["scene"]), f"trial {body['trial_id']} scene")
        except SceneError as exc:
            raise Rejected(str(exc)) from None
        spec = TrialSpec(trial_id=body["trial_id"], scene=scene, experiment=body["experiment"],
                         method=body["method"], referee_stop=body["referee_stop"], max_pushes=body.get("max_pushes"),
                         step=body.get("step") or 0)
        self.ports.ranker = {}
        record = run_trial(self.ports, spec)
        record["ranker"] = self.ports.ranker
        self.log.info("trial %s (%s, ranker %s): %s after %d pushes, success %s", spec.trial_id, scene["name"],
                      self.ports.ranker.get("implementation"), record["termination"], record["pushes"],
                      record["success"])
        if record["termination"] == "aborted":
            self.log.error("trial %s aborted: %s", spec.trial_id, record["reason"])
        return TRIAL_RECORD, record

    def _on_progress(self, event: Body) -> None:
        if not self.viz.enabled:
            return
        import rerun as rr

        self.viz.set_context(event)
        self.viz.log("log", rr.TextLog(f"{event['trial_id']}: {event['text']}"))
        if event.get("min_distance") is not None:
            self.viz.log("min_distance", rr.Scalars(event["min_distance"]))
        chosen = event.get("chosen")
        if chosen:
            start, direction = np.asarray(chosen["start"]), np.asarray(chosen["direction"])
            self.viz.log("world/chosen_push", rr.Arrows3D(origins=[start], vectors=[direction * (chosen.get("push_length") or chosen["length"])],
                                                          colors=[[255, 255, 255]], radii=0.006))
