"""What the planner shows in Rerun, under /planner: the chosen push and the planned tool path in
3D (base_footprint), the starts it tried and rejected, and a line on each request."""

from __future__ import annotations

import numpy as np

from services.planner.core import PlanResult
from shared.protocol import frame_sequence
from shared.viz import Viz


class PlannerViz:
    def __init__(self) -> None:
        self.viz = Viz("planner")

    def log(self, frame_id: str, stamp: float, starts: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
            result: PlanResult, context: dict | None = None) -> None:
        if not self.viz.enabled:
            return
        import rerun as rr

        v = self.viz
        v.set_time(sequence=frame_sequence(frame_id), sim_time=stamp)
        v.set_context(context)
        rejected = [a.index for a in result.attempts if not a.ok]
        v.log("world/rejected", rr.Points3D(starts[rejected] if rejected else np.zeros((0, 3)), radii=0.006,
                                            colors=[[220, 60, 60]]))
        if result.plan is None:
            v.log("world/proposal", rr.Clear(recursive=False))
            v.log("world/tool_path", rr.Clear(recursive=False))
            v.log("log", rr.TextLog(f"{frame_id}: no plan: {result.reason}", level="WARN"))
            return
        i = result.index
        v.log("world/proposal", rr.Arrows3D(origins=starts[i:i + 1], vectors=directions[i:i + 1] * lengths[i],
                                            colors=[[255, 200, 0]], radii=0.006))
        v.log("world/tool_path", rr.LineStrips3D([result.plan.tool_path], colors=[[40, 140, 255]], radii=0.004))
        v.log("log", rr.TextLog(f"{frame_id}: proposal {i} with the {result.plan.arm} arm, {result.plan.stance.name}, "
                                f"after {len(result.attempts)} tried, {result.elapsed:.2f} s", level="INFO"))
