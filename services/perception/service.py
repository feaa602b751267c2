"""perception's Zenoh adapter: frames in (newest only), one proposals message out per frame."""

from __future__ import annotations

import time

from services.perception.codec import proposals_body
from services.perception.config import PerceptionConfig
from services.perception.core import perceive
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
        robot = pr2.reported_arm_capsules(joints)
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
