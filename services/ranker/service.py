"""ranker's Zenoh adapter: rank requests in, one score per proposal out."""

from __future__ import annotations

import time

import numpy as np

from services.ranker.rankers import Ranker
from shared.messages import RANK_REPLY, RANK_REQUEST
from shared.protocol import DEFAULT_POSITIVE_THRESHOLD
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig
from shared.viz import Viz, arrow_vectors, score_colors


class RankerService(Service):
    role = "ranker"

    def __init__(self, config: SessionConfig, ranker: Ranker, threshold: float = DEFAULT_POSITIVE_THRESHOLD):
        super().__init__(config, implementation=ranker.name)
        self.ranker = ranker
        self.threshold = threshold   # counted as positive in the log
        self.viz = Viz("ranker")
        self.on_query(self.keys.rank, RANK_REQUEST, self.handle_rank)

    def handle_rank(self, body: Body, key: str) -> tuple:
        began = time.perf_counter()
        scores = np.asarray(self.ranker.rank(body), dtype=np.float64)
        m = len(body["proposals"]["angle"])
        if scores.shape != (m,) or not np.isfinite(scores).all():
            raise Rejected(f"{self.ranker.name} gave {scores.shape} scores for {m} proposals (or non-finite ones)")
        scores = np.clip(scores, 0.0, 1.0)
        elapsed = time.perf_counter() - began
        trial = body["trial"]
        positives = int((scores >= self.threshold).sum())
        self.log.info("trial %s push %d, frame %s: %d proposals, best %.2f, %d positive, %.0f ms", trial["trial_id"],
                      trial["push"], body["frame_id"], m, scores.max(initial=0.0), positives, 1000 * elapsed)
        self._log(body, scores)
        reply = {"frame_id": body["frame_id"], "scores": scores, "elapsed": elapsed,
                 "implementation": self.ranker.name, "weights_sha256": self.ranker.weights_sha256}
        if self.ranker.decision_threshold is not None:
            reply["decision_threshold"] = self.ranker.decision_threshold
        if self.ranker.clearance_check is not None:
            reply["clearance_check"] = self.ranker.clearance_check
        return RANK_REPLY, reply

    def _log(self, body: Body, scores: np.ndarray) -> None:
        if not self.viz.at(body["trial"], "rank"):
            return
        import rerun as rr

        p = body["proposals"]
        colors = score_colors(scores)
        self.viz.log("image/scores", rr.Arrows2D(origins=p["pixel"].astype(np.float32),
                                                 vectors=arrow_vectors(p["angle"], p["length"]), colors=colors))
        self.viz.log("world/scores", rr.Arrows3D(origins=p["start"], vectors=p["direction"] * p["length"][:, None],
                                                 colors=colors))
        inputs = getattr(self.ranker, "last_inputs", None)
        if inputs is not None:   # a learned ranker's best inputs, push pointing right
            for rank, (image, score) in enumerate(zip(*inputs)):
                self.viz.log(f"inputs/top{rank}", rr.Image(image))
                self.viz.log(f"inputs/top{rank}/score", rr.Points2D([[4.0, 4.0]], radii=0.5,
                                                                    labels=[f"score {score:.3f}"]))

