"""What the planner shows in Rerun, under /planner: the chosen push and the planned tool path in
3D (base_footprint), the starts it tried and refused, and a line on each request (which arm and
stance, how many were tried, the refusal codes). All at the plan slot of the frame's block on
``trial_time``; the next frame clears the plan, so a plan is in view from its slot through the
motion it leads to, and never beside the next push's scores."""

from __future__ import annotations

from collections import Counter

import numpy as np

from services.planner.core import PlanResult
from shared.viz import Viz


def refusals(result: PlanResult) -> str:
    """The refused attempts' codes, commonest first ("3 x object_collision, 1 x out_of_reach")."""
    counts = Counter(a.code or "refused" for a in result.attempts if not a.ok)
    return ", ".join(f"{n} x {code}" for code, n in counts.most_common()) or "none refused"


class PlannerViz:
    def __init__(self) -> None:
        self.viz = Viz("planner")

    def new_frame(self, context: dict | None) -> None:
        """A new frame: the last plan belongs to the push that made it, not to the next one."""
        if self.viz.at(context, "perceive"):
            import rerun as rr

            for entity in ("world/proposal", "world/tool_path", "world/rejected"):
                self.viz.log(entity, rr.Clear(recursive=False))

    def log(self, frame_id: str, starts: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
            result: PlanResult, context: dict | None = None) -> None:
        if not self.viz.at(context, "plan"):
            return
        import rerun as rr

        v = self.viz
        if context is not None and context.get("push") is not None:   # the frame id is long: say which push
            frame_id = f"push {int(context['push']) + 1} (frame {frame_id.rsplit('.', 1)[-1]})"
        rejected = [a.index for a in result.attempts if not a.ok]
        v.log("world/rejected", rr.Points3D(starts[rejected] if rejected else np.zeros((0, 3)), radii=0.006,
                                            colors=[[220, 60, 200]]))
        tried = f"{len(result.attempts)} tried ({refusals(result)})"
        if result.plan is None:
            v.log("world/proposal", rr.Clear(recursive=False))
            v.log("world/tool_path", rr.Clear(recursive=False))
            v.log("log", rr.TextLog(f"{frame_id}: no plan after {tried}: {result.reason}", level="WARN"))
            return
        i = result.index
        v.log("world/proposal", rr.Arrows3D(origins=starts[i:i + 1], vectors=directions[i:i + 1] * lengths[i],
                                            colors=[[255, 200, 0]], radii=0.006))
        v.log("world/tool_path", rr.LineStrips3D([result.plan.tool_path], colors=[[40, 140, 255]], radii=0.004))
        v.log("log", rr.TextLog(f"{frame_id}: proposal {i} with the {result.plan.arm} arm, {result.plan.stance.name}, "
                                f"after {tried}, {result.elapsed:.2f} s", level="INFO"))
