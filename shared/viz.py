"""Rerun logging for services: one recording per run, entity paths rooted at the service's role.

Environment (set by ``singulate up``):
  SINGULATE_RERUN_URL        gRPC proxy of the run's sink, e.g. rerun+http://127.0.0.1:9876/proxy;
                             unset: nothing is logged
  SINGULATE_RERUN_APP        application id (default "singulate")
  SINGULATE_RERUN_RECORDING  recording id (default: the run id), shared by all services of a run
Losing the sink loses only visualisation: the SDK drops what it cannot send.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from shared.protocol import run_id

log = logging.getLogger("viz")


class Viz:
    def __init__(self, role: str):
        self.role = role
        self.rec: Any = None
        url = os.environ.get("SINGULATE_RERUN_URL")
        if not url:
            return
        try:
            import rerun as rr

            self.rec = rr.RecordingStream(
                os.environ.get("SINGULATE_RERUN_APP", "singulate"),
                recording_id=os.environ.get("SINGULATE_RERUN_RECORDING") or run_id(),
            )
            self.rec.connect_grpc(url)
        except Exception as exc:  # visualisation must never take a service down
            log.warning("rerun disabled (%s): %s", url, exc)
            self.rec = None

    @property
    def enabled(self) -> bool:
        return self.rec is not None

    def path(self, *parts: str) -> str:
        return "/" + "/".join((self.role, *parts))

    def log(self, entity: str, archetype: Any, static: bool = False) -> None:
        if self.rec is not None:
            try:
                self.rec.log(self.path(entity), archetype, static=static)
            except Exception as exc:
                log.warning("rerun log of %s failed: %s", entity, exc)

    def set_context(self, context: dict | None) -> None:
        """The shared ``push`` timeline of a trial: the context's run-wide step."""
        if self.rec is not None and context is not None:
            self.rec.set_time("push", sequence=int(context["step"]))

    def set_time(self, sequence: int | None = None, sim_time: float | None = None) -> None:
        if self.rec is None:
            return
        if sequence is not None:
            self.rec.set_time("frame", sequence=sequence)
        if sim_time is not None:
            self.rec.set_time("sim_time", duration=sim_time)


def blueprint() -> Any:
    """The layout for a person watching a trial: the camera with segments and scored proposals,
    depth, a learned ranker's best four inputs, the 3D scene with the planned motion, and the
    minimum pairwise distance per push."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="segments and scored proposals", origin="/",
                                  contents=["/perception/image/rgb", "/perception/image/segments",
                                            "/ranker/image/**", "/orchestrator/image/**"]),
                rrb.Horizontal(
                    rrb.Spatial2DView(name="depth", origin="/simrobot/world/camera", contents=["$origin/depth"]),
                    rrb.Grid(*[rrb.Spatial2DView(name=f"cnn input {k + 1}", origin=f"/ranker/inputs/top{k}")
                               for k in range(4)]),
                    column_shares=[2, 1],
                ),
                row_shares=[2, 1],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(name="robot, objects and plan", origin="/",
                                  contents=["/simrobot/world/**", "/perception/world/**", "/ranker/world/**",
                                            "/planner/world/**", "/orchestrator/world/**",
                                            "- /simrobot/world/camera/rgb", "- /simrobot/world/camera/depth"]),
                rrb.Horizontal(
                    rrb.TimeSeriesView(name="min pairwise distance (m)", origin="/orchestrator/min_distance"),
                    rrb.TextLogView(name="trial", origin="/orchestrator/log"),
                ),
                row_shares=[3, 1],
            ),
            column_shares=[1, 1],
        ),
    )
