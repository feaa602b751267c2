"""perception's Zenoh adapter: frames in (newest only), one proposals message out per frame."""

from __future__ import annotations

import time

import numpy as np

from services.perception.config import PerceptionConfig
from services.perception.core import Perception, perceive
from services.perception.proposals import Proposals
from services.perception.table import PerceptionError
from services.perception.viz import PerceptionViz
from shared.messages import FRAME, PROPOSALS
from shared.robot import pr2
from shared.seeding import frame_seed
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig


class PerceptionService(Service):
    role = "perception"

    def __init__(self, config: SessionConfig, settings: PerceptionConfig | None = None):
        super().__init__(config, implementation="surface-patches")
        self.settings = settings or PerceptionConfig()
        self.viz = PerceptionViz()
        self._publish = self.publisher(self.keys.proposals, PROPOSALS)
        self.on_message(self.keys.frame, FRAME, self.handle_frame, newest_only=True)

    def handle_frame(self, frame: Body, key: str) -> None:
        began = time.perf_counter()
        joints = dict(zip(frame["joint_names"], frame["joint_positions"].tolist()))
        # a robot that reports its arm joints gets them masked out; one that does not, nothing
        robot = pr2.arm_capsules(joints) if set(pr2.arm_joints("left") + pr2.arm_joints("right")) <= set(joints) else []
        try:
            seed = frame_seed(self.settings.seed, frame.get("context"), frame["depth"], joints, "perception")
            result = perceive(frame["rgb"], frame["depth"], frame["K"], frame["T_base_camera"],
                              self.settings, robot, seed)
        except PerceptionError as exc:
            self._publish(proposals_body(frame, None, time.perf_counter() - began, str(exc)))
            raise Rejected(f"frame {frame['frame_id']}: {exc}") from None
        elapsed = time.perf_counter() - began
        self._publish(proposals_body(frame, result, elapsed))
        self.log.info("frame %s: %d segments, %d proposals in %.0f ms", frame["frame_id"],
                      len(result.segment_ids), len(result.proposals), 1000 * elapsed)
        self.viz.log(frame, result)


def proposals_body(frame: Body, result: Perception | None, elapsed: float, error: str | None = None) -> Body:
    """The singulate/proposals body of a frame: perception's result, or the error that stopped it."""
    proposals = result.proposals if result is not None else Proposals.empty()
    body: Body = {
        "frame_id": frame["frame_id"], "stamp": frame["stamp"],
        "width": frame["width"], "height": frame["height"],
        "K": frame["K"], "T_base_camera": frame["T_base_camera"],
        "proposals": {"pixel": proposals.pixel, "angle": proposals.angle, "start": proposals.start,
                      "direction": proposals.direction, "length": proposals.length,
                      "segment": proposals.segment},
        "elapsed": elapsed, "error": error, "context": frame.get("context"),
    }
    if result is not None:
        t = result.table
        body["table"] = {"normal": t.normal, "offset": t.offset, "hull": t.hull}
        body["segments"] = result.segments.astype(np.int32, copy=False)
    return body
