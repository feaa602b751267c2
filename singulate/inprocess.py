"""The trial's ports in one process, without Zenoh: the services' own cores called directly, for
the benchmark that measures what the service split costs. Same messages, same rules, no wire."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from services.orchestrator.trial import Observation, plan_request, rank_request
from services.perception.codec import proposals_body
from services.perception.config import PerceptionConfig
from services.perception.core import Perception, perceive
from services.planner.codec import reply_body
from services.planner.config import PlannerConfig
from services.planner.core import plan_ranked
from services.planner.world import build_world
from services.ranker.rankers import Ranker
from services.simrobot.codec import frame_body
from services.simrobot.motion import run_motion
from services.simrobot.sim import Simulation
from shared.protocol import FrameIds
from shared.robot import pr2
from shared.seeding import frame_seed
from shared.wire import Body


class InProcessPorts:
    def __init__(self, ranker: Ranker, sim: Simulation | None = None, planner: PlannerConfig | None = None,
                 settle_time: float = 3.0):
        self.sim = sim or Simulation()
        self.ranker = ranker
        self.planner = planner or PlannerConfig()
        self.settle_time = settle_time
        self.ids = FrameIds()
        self._world: tuple[str, Any] | None = None
        self.perceived: Perception | None = None

    def _observe(self, context: Body) -> Observation:
        began = time.perf_counter()
        frame = self.sim.render()
        body = frame_body(frame, self.ids.next(), self.sim.scene_doc["name"], context)
        rendered = time.perf_counter()
        joints = dict(zip(frame.joint_names, frame.joint_positions.tolist()))
        seed = frame_seed(PerceptionConfig().seed, context, frame.depth, joints, "perception")
        seen = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera, robot=pr2.arm_capsules(joints), seed=seed)
        self.perceived = seen   # the last frame's whole result, for analyses that need more than the message
        perceived = time.perf_counter()
        body["joints"] = joints
        return Observation(body, proposals_body(body, seen, perceived - rendered),
                           {"render": rendered - began, "perception": perceived - rendered})

    def reset(self, scene: Body, context: Body) -> Observation:
        began = time.perf_counter()
        self.sim.load(scene)
        self.sim.settle(self.settle_time)
        observation = self._observe(context)
        observation.timing["reset"] = time.perf_counter() - began - sum(observation.timing.values())
        return observation

    def rank(self, observation: Observation, trial: Body) -> tuple[np.ndarray, dict[str, float]]:
        began = time.perf_counter()
        scores = np.clip(np.asarray(self.ranker.rank(rank_request(observation, trial)), dtype=np.float64), 0, 1)
        return scores, {"ranking": time.perf_counter() - began}

    def plan(self, observation: Observation, scores: np.ndarray, threshold: float | None = None
             ) -> tuple[Body, dict[str, float]]:
        began = time.perf_counter()
        request = plan_request(observation, scores, threshold)
        f, table = observation.frame, request["table"]
        if self._world is None or self._world[0] != f["frame_id"]:
            world = build_world(f["depth"], f["K"], f["T_base_camera"], table["normal"], float(table["offset"]),
                                table["hull"], pr2.arm_capsules(f["joints"]), self.planner)
            self._world = (f["frame_id"], world)
        p = request["proposals"]
        seed = frame_seed(self.planner.seed, f.get("context"), f["depth"], f["joints"])
        result = plan_ranked(p["start"], p["direction"], p["length"], scores, self._world[1], f["joints"],
                             self.planner, threshold=threshold, seed=seed)
        return reply_body(f["frame_id"], result), {"planning": time.perf_counter() - began}

    def execute(self, trajectory: Body, context: Body) -> tuple[Body, Observation, dict[str, float]]:
        began = time.perf_counter()
        reply = run_motion(self.sim, trajectory)
        moved = time.perf_counter()
        self.sim.settle(self.settle_time)
        spent = {"execution": time.perf_counter() - began}
        observation = self._observe(context)
        reply["frame_id"] = observation.frame["frame_id"]
        reply["timing"] = {"motion": moved - began, "settle": spent["execution"] - (moved - began),
                           "render": observation.timing["render"]}
        return reply, observation, spent

    def ground_truth(self) -> tuple[list[Body], dict[str, float]]:
        objects = [{"name": s["spec"]["name"], "position": s["position"], "quaternion": s["quaternion"]}
                   for s in self.sim.object_states()]
        return objects, {}

    def progress(self, event: Body) -> None:
        pass
