"""What simrobot shows in Rerun: the robot, table and objects as their collision shapes in 3D,
and each frame's camera (pose, intrinsics, RGB, depth) under /simrobot."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import sapien

from services.simrobot.sim import Frame, Simulation
from shared.viz import Viz, trial_time

_Z_TO_X = sapien.Pose(q=[math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])


def _xyzw(q: Any) -> list[float]:
    w, x, y, z = (float(v) for v in q)
    return [x, y, z, w]


def _transform(pose: sapien.Pose, rr: Any) -> Any:
    return rr.Transform3D(translation=pose.p, quaternion=rr.Quaternion(xyzw=_xyzw(pose.q)))


BATCH_SIM_S = 0.5    # a batch of poses spans at most this much simulated time ...
BATCH_WALL_S = 0.5   # ... and waits at most this long, so a live watcher sees the arm within 1 s
TRIAL_START_S = 0.01   # a trial's shapes and poses, just after the clear of the last trial's objects


class SimViz:
    """Poses go out in batches (one chunk per body per batch, ``send_columns``); shapes, the table
    and the camera's pinhole once per trial; the frame's images at its perceive slot."""

    def __init__(self, sim: Simulation, viz: Viz | None = None):
        self.sim = sim
        self.viz = viz or Viz("simrobot")
        self.context: dict | None = None
        self._robot_connection = 0   # the sink the robot's static shapes were sent to
        self._trial = (0, 0)         # (scene generation, sink) the trial's shapes were sent for
        self._camera: tuple[bytes, bytes] | None = None
        self._times: list[float] = []
        self._poses: dict[str, list[tuple[Any, Any]]] = {}
        self._first_sample_wall: float | None = None
        self._motion_began: float | None = None   # simulated time at the execute request
        self.lags: list[float] = []               # per batch of this motion: send time - first sample time (s)

    def set_context(self, context: dict | None) -> None:
        self.context = context

    def begin_motion(self) -> None:
        self._motion_began, self.lags = self.sim.time, []

    def log_motion(self) -> None:
        """The moving bodies' poses now, inside the execute slot; sent once the batch is full."""
        if not self.viz.enabled or self._motion_began is None or self._trial[0] != self.sim.scene_generation:
            return
        self._sample(trial_time(self._step(), "execute", self.sim.time - self._motion_began))
        if self._times[-1] - self._times[0] >= BATCH_SIM_S or \
                time.monotonic() - (self._first_sample_wall or 0.0) >= BATCH_WALL_S:
            self._flush()

    def end_motion(self) -> float:
        """After the motion and settling: the last poses, the batch out; the motion's live lag (s)."""
        if self._motion_began is None:
            return 0.0
        self.log_motion()
        self._flush()
        lag = max(self.lags, default=0.0)
        if self.viz.enabled:
            import rerun as rr

            self.viz.at(self.context, "execute", self.sim.time - self._motion_began)
            self.viz.log("log", rr.TextLog(f"motion of {self.sim.time - self._motion_began:.1f} s simulated, "
                                           f"{len(self.lags)} batches, live lag at most {lag:.2f} s"))
        self._motion_began = None
        return lag

    def log_frame(self, frame: Frame) -> None:
        if not self.viz.enabled:
            return
        import rerun as rr

        v = self.viz
        if self._trial != (self.sim.scene_generation, v.connections):
            self._begin_trial(frame)
        self._sample(trial_time(self._step(), "perceive"))
        self._flush()
        v.at(self.context, "perceive")
        self._log_camera(frame, rr)
        v.log("world/camera/rgb", rr.Image(frame.rgb).compress(jpeg_quality=90))
        v.log("world/camera/depth", rr.DepthImage(frame.depth, meter=1.0, colormap="turbo", depth_range=DEPTH_RANGE))

    def _step(self) -> int:
        return int(self.context["step"]) if self.context and self.context.get("step") is not None else 0

    def _begin_trial(self, frame: Frame) -> None:
        """A new scene (or a new sink): the previous objects cleared, the table, the objects and
        the camera at the block's start, so every pose is right from the trial's first index."""
        import rerun as rr

        v = self.viz
        if self._robot_connection != v.connections:   # a new sink has none of the static shapes
            self._robot_connection = v.connections
            v.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            v.log("world/camera/depth_legend", depth_legend(rr), static=True)
            for path, _, shapes in self.sim.bodies():
                if path.startswith("robot/") and shapes:
                    self._log_shapes(path, shapes)
        self._trial, self._camera = (self.sim.scene_generation, v.connections), None
        v.at(self.context, "execute")
        v.log("world/objects", rr.Clear(recursive=True))
        v.at(self.context, "execute", TRIAL_START_S)   # at the clear's own time the clear would win
        for path, pose, shapes in self.sim.bodies():
            if not path.startswith("robot/"):
                self._log_shapes(path, shapes)
                v.log(f"world/{path}", _transform(pose, rr))
        self._log_camera(frame, rr)
        self._sample(trial_time(self._step(), "execute", TRIAL_START_S))
        self._flush()

    def _log_camera(self, frame: Frame, rr: Any) -> None:
        """Pose and pinhole when they change (once per trial: the head does not move)."""
        key = (frame.K.tobytes(), frame.T_base_camera.tobytes())
        if key == self._camera:
            return
        self._camera = key
        T = frame.T_base_camera
        h, w = frame.depth.shape
        self.viz.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self.viz.log("world/camera", rr.Pinhole(image_from_camera=frame.K, resolution=[w, h],
                                                camera_xyz=rr.ViewCoordinates.RDF))

    def _sample(self, at: float) -> None:
        """The poses of the bodies that can move (robot links with shapes, objects) at ``at``."""
        if not self._times:
            self._first_sample_wall = time.monotonic()
        self._times.append(at)
        for path, pose, shapes in self.sim.bodies():
            if path != "table" and shapes:
                self._poses.setdefault(path, []).append((pose.p, _xyzw(pose.q)))

    def _flush(self) -> None:
        if not self._times:
            return
        import rerun as rr

        times = np.asarray(self._times)
        for path, poses in self._poses.items():
            if len(poses) == len(times):   # a body that appeared mid-batch waits for the next trial
                self.viz.send_columns(f"world/{path}", times, rr.Transform3D.columns(
                    translation=np.asarray([p for p, _ in poses]), quaternion=np.asarray([q for _, q in poses])))
        if self._first_sample_wall is not None and self._motion_began is not None:
            self.lags.append(time.monotonic() - self._first_sample_wall)
        self._times, self._poses, self._first_sample_wall = [], {}, None

    def _log_shapes(self, path: str, shapes: list[Any]) -> None:
        """Robot shapes are static; table and object shapes belong to a scene and are cleared with it."""
        import rerun as rr

        static = path.startswith("robot/")

        boxes: dict[str, list[Any]] = {"half_sizes": [], "centers": [], "quaternions": []}
        cylinders: dict[str, list[Any]] = {"lengths": [], "radii": [], "centers": [], "quaternions": []}
        color = [150, 150, 160] if static else [200, 170, 120]
        if path.startswith("objects/"):  # the object's own colour, as in the camera image
            spec = next(o for o in self.sim.scene_doc["objects"] if o["name"] == path.split("/", 1)[1])
            color = [int(255 * c) for c in spec.get("color", [0.5, 0.5, 0.5])]
        for i, shape in enumerate(shapes):
            local = shape.local_pose
            if isinstance(shape, sapien.physx.PhysxCollisionShapeBox):
                boxes["half_sizes"].append(shape.half_size)
                boxes["centers"].append(local.p)
                boxes["quaternions"].append(rr.Quaternion(xyzw=_xyzw(local.q)))
            elif isinstance(shape, sapien.physx.PhysxCollisionShapeCylinder):
                turned = local * _Z_TO_X  # SAPIEN cylinders lie along x, Rerun's along z
                cylinders["lengths"].append(2 * shape.half_length)
                cylinders["radii"].append(shape.radius)
                cylinders["centers"].append(turned.p)
                cylinders["quaternions"].append(rr.Quaternion(xyzw=_xyzw(turned.q)))
            elif isinstance(shape, sapien.physx.PhysxCollisionShapeConvexMesh):
                vertices = np.asarray(shape.vertices) * np.asarray(shape.scale)
                vertices = vertices @ local.to_transformation_matrix()[:3, :3].T + local.p
                self.viz.log(f"world/{path}/mesh{i}", rr.Mesh3D(
                    vertex_positions=vertices, triangle_indices=np.asarray(shape.triangles),
                    albedo_factor=color), static=static)
        if boxes["centers"]:
            self.viz.log(f"world/{path}/boxes", rr.Boxes3D(**boxes, colors=color, fill_mode="solid"), static=static)
        if cylinders["centers"]:
            self.viz.log(f"world/{path}/cylinders", rr.Cylinders3D(**cylinders, colors=color, fill_mode="solid"),
                         static=static)


DEPTH_RANGE = (0.5, 2.0)   # m the depth panel's colours span (the table lies 0.8-1.6 m from the head camera)


def depth_legend(rr: Any, steps: int = 12) -> Any:
    """The depth panel's colour scale: a bar of turbo colours across its top left, in metres."""
    from matplotlib import colormaps

    lo, hi = DEPTH_RANGE
    values = [lo + (hi - lo) * k / (steps - 1) for k in range(steps)]
    colours = [[int(255 * c) for c in colormaps["turbo"](k / (steps - 1))[:3]] for k in range(steps)]
    labels = [f"{v:g} m" if k in (0, steps // 2, steps - 1) else "" for k, v in enumerate(values)]
    return rr.Boxes2D(centers=[[24 + 22 * k, 18] for k in range(steps)], half_sizes=[[11, 9]] * steps, colors=colours,
                      labels=labels, show_labels=True, draw_order=30.0)

