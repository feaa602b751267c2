"""Rerun logging for services: one recording per run, entity paths rooted at the service's role.

Environment (set by ``singulate up``):
  SINGULATE_RERUN_URL        gRPC proxy of the run's sink, e.g. rerun+http://127.0.0.1:9876/proxy;
                             unset: nothing is logged
  SINGULATE_RERUN_APP        application id (default "singulate")
  SINGULATE_RERUN_RECORDING  recording id (default: the run id), shared by all services of a run
Losing the sink loses only visualisation: the SDK drops what it cannot send, and a watcher
thread connects again once the sink's port accepts connections (``singulate up`` restarts it).

One clock: every service logs on the ``trial_time`` timeline (a duration), where each push of a
run has a block of ``BLOCK_S`` seconds with a fixed slot per phase (``PHASES``). A block belongs to
a ``context.step``: the motion that led to that state (simulated time inside the slot), the frame
of it, the referee's check, then the ranking and plan of the next push. So a motion plays with
the scores and plan that chose it in view, and a phase's slot holds only what that phase knew.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from typing import Any, Callable
from urllib.parse import urlsplit

from shared.protocol import run_id

log = logging.getLogger("viz")

ARROW_PIXELS = 28.0   # drawn length of a push proposal's arrow in the image, wherever it is drawn


ARROW_LENGTH = 0.2     # m of push drawn ARROW_PIXELS long


def arrow_vectors(angle: Any, length: Any = None) -> Any:
    """(N, 2) float32 image vectors of proposal arrows at ``angle`` (rad, image x toward image y),
    as long as each push ``length`` (m) relative to ARROW_LENGTH when given (a 5 cm push's arrow
    is a quarter of a 20 cm one's)."""
    import numpy as np

    angle = np.asarray(angle, np.float64)
    scale = 1.0 if length is None else np.clip(np.asarray(length, np.float64) / ARROW_LENGTH, 0.1, 2.0)[:, None]
    return (ARROW_PIXELS * scale * np.column_stack([np.cos(angle), np.sin(angle)])).astype(np.float32)

CHECK_S = 2.0   # how often the watcher flushes (which is how a severed connection shows)

TIMELINE = "trial_time"
EXECUTE_S = 30.0   # the execute slot: a push's motion, home and settling take 10-20 s simulated
PHASES = {"execute": 0.0, "perceive": EXECUTE_S, "check": EXECUTE_S + 1, "rank": EXECUTE_S + 2,
          "plan": EXECUTE_S + 3}
BLOCK_S = EXECUTE_S + 5
TRIAL_BLOCKS = 100  # blocks kept per trial (context.step is 1000 x trial + push): about an hour each
RANKERS_WITH_INPUTS = ("cnn",)   # rankers that log their network inputs (/ranker/inputs/top<k>)


def trial_time(step: int, phase: str, within: float = 0.0) -> float:
    """Seconds on ``trial_time`` of a phase of the block of ``step``; ``within`` only for execute,
    clamped to its slot (a longer motion ends at the slot's end)."""
    if phase not in PHASES:
        raise ValueError(f"unknown phase {phase!r}: one of {sorted(PHASES)}")
    trial, push = divmod(int(step), 1000)
    block = trial * TRIAL_BLOCKS + min(push, TRIAL_BLOCKS - 1)
    inside = min(max(within, 0.0), EXECUTE_S - 0.05) if phase == "execute" else 0.0
    return block * BLOCK_S + PHASES[phase] + inside


class Viz:
    """``on_connect(rec)`` runs after each connection (the first and every reconnect): what a new
    sink must be sent again, such as a blueprint. ``connections`` counts them, so a logger that
    sends something once per sink (static meshes) can tell a new sink."""

    def __init__(self, role: str, on_connect: Callable[[Any], None] | None = None):
        self.role = role
        self.rec: Any = None
        self.connections = 0
        self._on_connect = on_connect
        self._url = os.environ.get("SINGULATE_RERUN_URL", "")
        self._closed = threading.Event()
        if not self._url:
            return
        try:
            import rerun as rr

            self.rec = rr.RecordingStream(
                os.environ.get("SINGULATE_RERUN_APP", "singulate"),
                recording_id=os.environ.get("SINGULATE_RERUN_RECORDING") or run_id(),
            )
            self.rec.set_log_time_enabled(False)   # one clock: trial_time only
            self.rec.set_log_tick_enabled(False)
            self._connect()
        except Exception as exc:  # visualisation must never take a service down
            log.warning("rerun disabled (%s): %s", self._url, exc)
            self.rec = None
            return
        threading.Thread(target=self._keep_connected, name=f"viz-{role}", daemon=True).start()

    def _connect(self) -> None:
        self.rec.connect_grpc(self._url)
        self.connections += 1
        if self._on_connect is not None:
            self._on_connect(self.rec)

    def _keep_connected(self) -> None:
        """The SDK never reconnects a severed gRPC sink by itself: find out, wait for the port, connect."""
        lost = False
        while not self._closed.wait(CHECK_S):
            if not lost:
                try:
                    self.rec.flush(timeout_sec=CHECK_S)
                except Exception as exc:
                    if "severed" in str(exc):
                        lost = True
                        log.warning("rerun sink %s lost: visualisation is dropped until it is back", self._url)
            elif _accepts(self._url):
                try:
                    self._connect()
                    lost = False
                    log.info("rerun sink %s is back: logging to it again", self._url)
                except Exception as exc:
                    log.warning("reconnecting to rerun sink %s failed: %s", self._url, exc)

    def close(self) -> None:
        self._closed.set()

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

    def send_columns(self, entity: str, times: Any, columns: Any) -> None:
        """Many rows of one entity in one chunk, at ``times`` (s) on trial_time."""
        if self.rec is not None:
            import rerun as rr

            try:
                rr.send_columns(self.path(entity), indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                                columns=columns, recording=self.rec)
            except Exception as exc:
                log.warning("rerun send_columns of %s failed: %s", entity, exc)

    def at(self, context: dict | None, phase: str, within: float = 0.0) -> bool:
        """Log what follows (on this thread) at a phase of the context's block; without a context
        (a frame of ``singulate snapshot``) at the start of the timeline. False when disabled."""
        if self.rec is None:
            return False
        step = int(context["step"]) if context is not None and context.get("step") is not None else 0
        self.rec.set_time(TIMELINE, duration=trial_time(step, phase, within))
        return True


def _accepts(url: str) -> bool:
    """Whether something listens at the URL's host and port."""
    parts = urlsplit(url.removeprefix("rerun+"))
    try:
        with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 9876), timeout=1.0):
            return True
    except OSError:
        return False


def score_colors(scores: Any) -> Any:
    """Red (0) through yellow to green (1), as uint8 RGB."""
    import numpy as np

    s = np.clip(np.asarray(scores, dtype=np.float64), 0.0, 1.0)[:, None]
    return (np.hstack([np.minimum(1.0, 2 - 2 * s), np.minimum(1.0, 2 * s), np.zeros_like(s)]) * 255).astype(np.uint8)


def has_inputs(ranker: str | None) -> bool:
    """Whether a ranker implementation logs its network inputs (a panel for each is then shown)."""
    return ranker in RANKERS_WITH_INPUTS


EYE_POSITION = [-0.45, -0.85, 1.75]   # m, base_footprint: the 3D view's eye, behind the robot's right shoulder
EYE_TARGET = [0.62, 0.0, 0.74]        # m: the table top's middle, where the piles stand


def blueprint(ranker: str | None = None) -> Any:
    """The layout for a person watching a trial: the camera with segments and the "why this push"
    layer beside the 3D scene with the plan; below, depth (and a learned ranker's best four
    inputs, only for a ranker that logs them), the minimum pairwise distance with its 3 cm
    threshold, and one wide log of the trial, the planner and the robot. One timeline, trial_time."""
    import rerun.blueprint as rrb

    depth = rrb.Spatial2DView(name="depth (m)", origin="/simrobot/world/camera",
                              contents=["$origin/depth", "$origin/depth_legend"])
    if has_inputs(ranker):
        depth = rrb.Vertical(depth, rrb.Grid(*[rrb.Spatial2DView(name=f"cnn input {k + 1}",
                                                                  origin=f"/ranker/inputs/top{k}")
                                               for k in range(4)]), row_shares=[1, 1])
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(name="why this push", origin="/",
                                  contents=["/perception/image/rgb", "/perception/image/segments",
                                            "/orchestrator/image/**"]),
                rrb.Spatial3DView(name="robot, objects and plan", origin="/",
                                  contents=["/simrobot/world/**", "/perception/world/**", "/planner/world/**",
                                            "/orchestrator/world/**",
                                            "- /simrobot/world/camera/rgb", "- /simrobot/world/camera/depth",
                                            "- /simrobot/world/camera/depth_legend"],
                                  # framed on the table, where the objects are: from behind and above the robot
                                  eye_controls=rrb.EyeControls3D(position=EYE_POSITION, look_target=EYE_TARGET,
                                                                 eye_up=[0.0, 0.0, 1.0])),
                column_shares=[1, 1],
            ),
            rrb.Horizontal(
                depth,
                rrb.TimeSeriesView(name="min pairwise distance (m)", origin="/orchestrator/min_distance"),
                rrb.TextLogView(name="trial, planner and robot log",
                                contents=["/orchestrator/log", "/planner/log", "/simrobot/log"]),
                column_shares=[1, 1, 3],
            ),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, expanded=True),
        rrb.BlueprintPanel(expanded=False),   # the views get the room; a click opens either panel
        rrb.SelectionPanel(expanded=False),
    )
