"""The oracle ranker (privileged: ground truth), for measurement only.

    python -m privileged.oracle [--workers N] [zenoh session flags]

It serves ``NS/ranker/rank`` like any ranker, but scores each proposal by its counterfactual
outcome: it asks simrobot for the frame's exact physics (``NS/groundtruth/state``), pushes every
proposal in physics copies (privileged/counterfactual.py) and ranks what singulates first. It is
the ceiling of our proposals, executor and budget together. It lives outside ``services/`` (which
never read ground truth); the default stack never starts it: ``--ranker oracle`` asks for it.

Scores (p >= 0.5 is positive) rank what brings the trial nearer its end, one push ahead: a push
that leaves every object singulated 1.0; one that singulates more objects than before, or whose
own object comes out singulated (the counterfactual label), 0.75-0.99 (more objects gained and
more room score higher); one that gains clearance (the sum of each object's distance to its
nearest other, up to 3 cm each) by at least 1 mm 0.6-0.7; one that changes nothing for the
worse 0.5, so the robot goes on trying while the budget lasts (stopping would fail the trial
anyway). Below 0.5: a push that leaves fewer objects singulated, closes clearance, or puts an
object off the table (also after 7 s more of settling: what still rolls when the robot would
look may fall later), so the robot stops only when every push would do harm; 0.4 too for a push
no gripper could make, whose way down to its pre-push pose passes through an object
(``blocked``: the probe, a kinematic body, would shove it aside as nothing real does).
A frame whose
physics simrobot cannot give (one it never rendered) gets scores of 0, and the oracle says so on
``NS/errors/ranker``: it never ranks without the truth.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass

import numpy as np

from privileged.counterfactual import Proposal, targets
from privileged.pool import LabelPool, proposals_of
from shared.client import RequestError, request
from shared.messages import PHYSICS_STATE, PHYSICS_STATE_REQUEST, RANK_REPLY, RANK_REQUEST
from shared.runner import ServiceEntry, run_service
from shared.service import Body, Service
from shared.session import SessionConfig
from shared.singulation import SUCCESS_DISTANCE
from shared.wire import WireError

IMPLEMENTATION = "oracle-privileged-ground-truth"   # singulate.bench.implementation_of("oracle")
MIN_OPENING = 0.001   # m of clearance a push must gain to be worth making when none singulates
BLOCKED_SCORE = 0.4   # a push whose gripper would have to pass through an object: none can be made
STATE_TIMEOUT = 5.0   # s: simrobot keeps the last frames' states and answers at once


def oracle_score(outcome: Body, n_objects: int | None = None) -> float:
    """A proposal's score from its counterfactual outcome (see the module's docstring)."""
    if outcome.get("blocked"):
        return BLOCKED_SCORE
    if outcome.get("off_table") or outcome.get("off_table_later"):
        return 0.1
    after, gained = outcome.get("singulated_after", 0), outcome.get("singulated_after", 0) - outcome.get(
        "singulated_before", 0)
    if n_objects and after >= n_objects:
        return 1.0
    opened = outcome.get("clearance_after", 0.0) - outcome.get("clearance_before", 0.0)
    room = min(max(opened, 0.0) / SUCCESS_DISTANCE, 1.0)
    if gained < 0:
        return 0.45 if outcome.get("label") else 0.3
    if gained > 0 or outcome.get("label"):
        return min(0.75 + 0.06 * min(gained, 3) + 0.05 * room + (0.02 if outcome.get("label") else 0.0), 0.99)
    if opened >= MIN_OPENING:
        return 0.6 + 0.1 * room
    return 0.5 if opened > -MIN_OPENING else 0.4


class GroundTruthRanker(Service):
    """A ranker that scores a frame's proposals from its exact physics (``NS/groundtruth/state``),
    by counterfactual pushes in ``workers`` processes; ``score`` says how."""

    role = "ranker"

    def __init__(self, config: SessionConfig, implementation: str, workers: int | None = None):
        super().__init__(config, implementation=implementation)
        self.pool = LabelPool(workers)
        self.on_query(self.keys.rank, RANK_REQUEST, self.handle_rank)

    def handle_rank(self, body: Body, key: str) -> tuple:
        began = time.perf_counter()
        proposals = proposals_of(body["proposals"])
        try:
            state = request(self.session, self.keys.ground_truth_state, PHYSICS_STATE_REQUEST,
                            {"frame_id": body["frame_id"]}, PHYSICS_STATE, timeout=STATE_TIMEOUT)
        except (RequestError, WireError) as exc:
            self.report_error(key, RANK_REQUEST.name, f"frame {body['frame_id']}: no physics state from simrobot "
                                                      f"({exc}); every proposal scored 0")
            return RANK_REPLY, {"frame_id": body["frame_id"], "scores": np.zeros(len(proposals)),
                                "elapsed": time.perf_counter() - began, "implementation": self.implementation}
        aims = targets(proposals, body["segments"], state["labels"])
        scores = self.score(body, state, proposals, aims) if proposals else np.zeros(0)
        return RANK_REPLY, {"frame_id": body["frame_id"], "scores": scores, "elapsed": time.perf_counter() - began,
                            "implementation": self.implementation, "weights_sha256": None}

    def score(self, body: Body, state: Body, proposals: list[Proposal], aims: list[int | None]) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        self.pool.close()
        super().close()


class OracleRanker(GroundTruthRanker):
    """The one-push oracle: each proposal by the outcome of pushing it (``oracle_score``)."""

    def __init__(self, config: SessionConfig, workers: int | None = None):
        super().__init__(config, IMPLEMENTATION, workers)

    def score(self, body: Body, state: Body, proposals: list[Proposal], aims: list[int | None]) -> np.ndarray:
        began, scene = time.perf_counter(), state["scene"]
        outcomes = self.pool.label(scene_key(scene), scene, state["physx"].tobytes(), proposals, aims)
        scores = np.array([oracle_score(o, len(scene["objects"])) for o in outcomes], np.float64)
        self.log.info("trial %s push %d: %d proposals, %d would singulate, %d positive; %d singulated now, "
                      "clearance %.3f m; %.1f s", body["trial"]["trial_id"], body["trial"]["push"], len(proposals),
                      sum(bool(o.get("label")) for o in outcomes), int((scores >= 0.5).sum()),
                      outcomes[0]["singulated_before"], outcomes[0]["clearance_before"], time.perf_counter() - began)
        return scores


def scene_key(scene: Body) -> str:
    return hashlib.sha256(json.dumps(scene, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class OracleSettings:
    workers: int = 0   # counterfactual processes (0: the CPU count)


def _flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=int, help="counterfactual processes (default: CPU count)")


ENTRY = ServiceEntry("ranker", OracleSettings, lambda config, settings: OracleRanker(config, settings.workers or None),
                     description=__doc__, flags=_flags)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())

