"""planner's Zenoh adapter: frames in (the last few kept), plan requests answered with one
reach-push-retract trajectory or the reason each proposal tried has none."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from services.planner.codec import reply_body
from services.planner.config import PlannerConfig
from services.planner.core import PlanResult, plan_ranked
from services.planner.viz import PlannerViz
from services.planner.world import PlanningError, World, build_world
from shared.frames import FrameBuffer
from shared.messages import FRAME, PLAN_REPLY, PLAN_REQUEST
from shared.robot import pr2
from shared.seeding import frame_seed
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig

FRAMES_KEPT = 8


@dataclass(frozen=True)
class SensedFrame:
    frame_id: str
    stamp: float
    depth: np.ndarray
    K: np.ndarray
    T_base_camera: np.ndarray
    joints: dict[str, float]
    context: dict | None = None   # the orchestrator's, for the push timeline


class PlannerService(Service):
    role = "planner"

    def __init__(self, config: SessionConfig, settings: PlannerConfig | None = None, frame_wait: float = 2.0):
        super().__init__(config, implementation="ompl-lbkpiece1")
        self.settings = settings or PlannerConfig()
        self.frame_wait = frame_wait
        self.viz = PlannerViz()
        self._frames: FrameBuffer[SensedFrame] = FrameBuffer(FRAMES_KEPT)
        self._world: tuple[tuple, World] | None = None
        # frames decode on their own lane, so a long plan never delays the next frame
        self.on_message(self.keys.frame, FRAME, self.handle_frame, newest_only=True, lane="frames")
        self.on_query(self.keys.plan, PLAN_REQUEST, self.handle_plan)

    def handle_frame(self, frame: Body, key: str) -> None:
        joints = dict(zip(frame["joint_names"], frame["joint_positions"].tolist()))
        sensed = SensedFrame(frame["frame_id"], frame["stamp"], frame["depth"], frame["K"],
                             frame["T_base_camera"], joints, frame.get("context"))
        self._frames.put(sensed.frame_id, sensed)
        self.viz.new_frame(sensed.context)

    def frame(self, frame_id: str) -> SensedFrame:
        """The frame of that id, waiting ``frame_wait`` for one that is still on its way."""
        sensed = self._frames.wait(frame_id, self.frame_wait)
        if sensed is None:
            raise Rejected(f"frame {frame_id!r} was not received on {self.keys.frame} "
                           f"(the planner keeps the last {FRAMES_KEPT} frames)")
        return sensed

    def handle_plan(self, body: Body, key: str) -> tuple:
        frame = self.frame(body["frame_id"])
        settings = self.settings
        if body.get("max_attempts") is not None:
            settings = replace(settings, max_attempts=body["max_attempts"])
        p = body["proposals"]
        try:
            world = self._world_of(frame, body["table"])
            result = plan_ranked(p["start"], p["direction"], p["length"], body["scores"], world, frame.joints,
                                 settings, threshold=body.get("threshold"), seed=self._seed_of(frame))
        except PlanningError as exc:
            raise Rejected(f"frame {frame.frame_id}: {exc}") from None
        self._log_result(frame, result)
        self.viz.log(frame.frame_id, p["start"], p["direction"], p["length"], result, frame.context)
        return PLAN_REPLY, reply_body(frame.frame_id, result)

    def _world_of(self, frame: SensedFrame, table: Body) -> World:
        """The collision world of a frame and table (the last one is kept: plans often repeat)."""
        key = (frame.frame_id, float(table["offset"]), table["normal"].tobytes(), table["hull"].tobytes())
        if self._world is None or self._world[0] != key:
            robot = pr2.reported_arm_capsules(frame.joints)
            world = build_world(frame.depth, frame.K, frame.T_base_camera, table["normal"], float(table["offset"]),
                                table["hull"], robot, self.settings)
            self._world = (key, world)
        return self._world[1]

    def _seed_of(self, frame: SensedFrame) -> int:
        return frame_seed(self.settings.seed, frame.context, frame.depth, frame.joints)

    def _log_result(self, frame: SensedFrame, result: PlanResult) -> None:
        if result.plan is not None:
            self.log.info("frame %s: proposal %d planned for the %s arm, %s (%d tried, %.2f s, %.1f s of motion)",
                          frame.frame_id, result.index, result.plan.arm, result.plan.stance.name, len(result.attempts),
                          result.elapsed, result.plan.duration)
        else:
            self.log.info("frame %s: no plan (%s; %d tried, %.2f s)", frame.frame_id, result.reason,
                          len(result.attempts), result.elapsed)
