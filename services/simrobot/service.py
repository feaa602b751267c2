"""simrobot's Zenoh adapter: frames out, reset / capture / execute / abort in, ground truth aside.

All simulation work runs on the main lane (SAPIEN is not thread-safe); abort has a lane of its
own so that it is answered while an execution runs.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Any

import numpy as np

from services.simrobot.codec import frame_body
from services.simrobot.motion import run_motion
from services.simrobot.sim import CameraConfig, Frame, Simulation
from services.simrobot.viz import SimViz
from shared.messages import (
    ABORT_REQUEST,
    ACK,
    CAPTURE_REQUEST,
    EXECUTE_REPLY,
    EXECUTE_REQUEST,
    FRAME,
    GROUND_TRUTH,
    GROUND_TRUTH_REQUEST,
    PHYSICS_STATE,
    PHYSICS_STATE_REQUEST,
    RESET_REQUEST,
)
from shared.protocol import FrameIds
from shared.robot import pr2
from shared.scene import SceneError, object_extent, validate_scene
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig
from shared.wire import Schema

STATES_KEPT = 8   # frames whose physics state the privileged key still serves


class SimRobotService(Service):
    role = "simrobot"

    def __init__(self, config: SessionConfig, camera: CameraConfig | None = None,
                 settle_time: float = 3.0):
        super().__init__(config, implementation="sapien")
        self.sim = Simulation(camera)
        self.settle_time = settle_time
        self.ids = FrameIds()
        self.abort = threading.Event()
        self.context: Body | None = None   # the orchestrator's, stamped on the frames that follow
        self.states: OrderedDict[str, Body] = OrderedDict()   # frame id -> its physics (privileged)
        self.viz = SimViz(self.sim)
        self._publish_frame = self.publisher(self.keys.frame, FRAME)
        self._publish_truth = self.publisher(self.keys.ground_truth_frame, GROUND_TRUTH)
        self.on_query(self.keys.reset, RESET_REQUEST, self.handle_reset)
        self.on_query(self.keys.capture, CAPTURE_REQUEST, self.handle_capture)
        self.on_query(self.keys.execute, EXECUTE_REQUEST, self.handle_execute)
        self.on_query(self.keys.ground_truth_query, GROUND_TRUTH_REQUEST, self.handle_ground_truth)
        self.on_query(self.keys.ground_truth_state, PHYSICS_STATE_REQUEST, self.handle_physics_state)
        self.on_query(self.keys.abort, ABORT_REQUEST, self.handle_abort, lane="control")

    # ------------------------------------------------------------ handlers

    def handle_reset(self, body: Body, key: str) -> tuple[Schema, Body]:
        try:
            scene = validate_scene(dict(body["scene"]), "reset request scene")
        except SceneError as exc:
            raise Rejected(str(exc)) from None
        self.context = body.get("context")
        self.sim.load(scene)
        self.sim.settle(self.settle_time)
        self.log.info("reset to scene %s (%d objects)", scene["name"], len(scene["objects"]))
        return ACK, {"ok": True, "frame_id": self.emit_frame()}

    def handle_capture(self, body: Body, key: str) -> tuple[Schema, Body]:
        self._require_scene()
        self.context = body.get("context") or self.context
        return ACK, {"ok": True, "frame_id": self.emit_frame()}

    def handle_ground_truth(self, body: Body, key: str) -> tuple[Schema, Body]:
        self._require_scene()
        return GROUND_TRUTH, self._truth(frame_id=None, labels=None)

    def handle_physics_state(self, body: Body, key: str) -> tuple[Schema, Body]:
        state = self.states.get(body["frame_id"])
        if state is None:
            raise Rejected(f"no physics state kept for frame {body['frame_id']} (the last {STATES_KEPT} frames are)")
        return PHYSICS_STATE, state

    def handle_abort(self, body: Body, key: str) -> tuple[Schema, Body]:
        self.abort.set()
        return ACK, {"ok": True}

    def handle_execute(self, body: Body, key: str) -> tuple[Schema, Body]:
        self._require_scene()
        arm = body["arm"]
        expected = pr2.arm_joints(arm)
        if sorted(body["joint_names"]) != sorted(expected):
            raise Rejected(f"joint_names must be the 7 joints of the {arm} arm: {expected}")
        self.context = body.get("context") or self.context
        self.viz.set_context(self.context)
        self.abort.clear()
        began = time.perf_counter()
        self.viz.begin_motion()
        reply = run_motion(self.sim, body, self.abort, observe=self.viz.log_motion)
        if not reply["ok"]:
            self.log.warning("execution stopped in part %s: %s", reply["failed_part"], reply["error"])
        touched = reply["table_contacts"]
        if touched:
            self.log.warning("the arm touched the table with %s", ", ".join(sorted(touched)))
        settle_began = time.perf_counter()
        self.sim.settle(self.settle_time)
        lag = self.viz.end_motion()
        if self.viz.viz.enabled:
            self.log.info("motion logged in %d batches, live lag at most %.2f s", len(self.viz.lags), lag)
        render_began = time.perf_counter()
        reply["frame_id"] = self.emit_frame()
        reply["timing"] = {"motion": settle_began - began, "settle": render_began - settle_began,
                           "render": time.perf_counter() - render_began}
        return EXECUTE_REPLY, reply

    # ------------------------------------------------------------ frames

    def _require_scene(self) -> None:
        if self.sim.scene_doc is None:
            raise Rejected("no scene loaded yet: send a reset first")

    def emit_frame(self) -> str:
        frame = self.sim.render()
        frame_id = self.ids.next()
        self._publish_frame(self._frame_body(frame, frame_id))
        self._publish_truth(self._truth(frame_id, frame.labels))
        self._keep_state(frame_id, frame)
        self.viz.set_context(self.context)
        self.viz.log_frame(frame)
        return frame_id

    def _keep_state(self, frame_id: str, frame: Frame) -> None:
        """The exact physics at this frame (the sim is idle between a frame and the next motion)."""
        self.states[frame_id] = {
            "frame_id": frame_id, "scene": self.sim.scene_doc,
            "physx": np.frombuffer(self.sim.scene.physx_system.pack(), np.uint8),
            "joint_names": frame.joint_names, "joint_positions": frame.joint_positions, "labels": frame.labels}
        while len(self.states) > STATES_KEPT:
            self.states.popitem(last=False)

    def _frame_body(self, frame: Frame, frame_id: str) -> Body:
        return frame_body(frame, frame_id, self.sim.scene_doc["name"], self.context)

    def _truth(self, frame_id: str | None, labels: np.ndarray | None) -> Body:
        objects: list[dict[str, Any]] = []
        for state in self.sim.object_states():
            spec = state["spec"]
            objects.append({
                "name": spec["name"], "shape": spec["shape"],
                "size": np.asarray(object_extent(spec), dtype=np.float64),
                "mesh": spec.get("mesh"), "position": state["position"], "quaternion": state["quaternion"],
            })
        return {"frame_id": frame_id, "scene": self.sim.scene_doc["name"], "stamp": self.sim.time,
                "objects": objects, "labels": labels}
