"""Rerun logging for services: one recording per run, entity paths rooted at the service's role.

Environment (set by ``singulate up``):
  SINGULATE_RERUN_URL        gRPC proxy of the run's sink, e.g. rerun+http://127.0.0.1:9876/proxy;
                             unset: nothing is logged
  SINGULATE_RERUN_APP        application id (default "singulate")
  SINGULATE_RERUN_RECORDING  recording id (default: the run id), shared by all services of a run
Losing the sink loses only visualisation: the SDK drops what it cannot send, and a watcher
thread connects again once the sink's port accepts connections (``singulate up`` restarts it).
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

CHECK_S = 2.0   # how often the watcher flushes (which is how a severed connection shows)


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


def _accepts(url: str) -> bool:
    """Whether something listens at the URL's host and port."""
    parts = urlsplit(url.removeprefix("rerun+"))
    try:
        with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 9876), timeout=1.0):
            return True
    except OSError:
        return False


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
