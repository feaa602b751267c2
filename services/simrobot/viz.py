"""What simrobot shows in Rerun: the robot, table and objects as their collision shapes in 3D,
and each frame's camera (pose, intrinsics, RGB, depth) under /simrobot."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import sapien

from services.simrobot.sim import Frame, Simulation
from shared.viz import Viz

_Z_TO_X = sapien.Pose(q=[math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])


def _xyzw(q: Any) -> list[float]:
    w, x, y, z = (float(v) for v in q)
    return [x, y, z, w]


class SimViz:
    def __init__(self, sim: Simulation):
        self.sim = sim
        self.viz = Viz("simrobot")
        self._shapes_logged: set[str] = set()
        self._scene_generation = 0
        self._connection = 0   # the sink the shapes were sent to

    def set_context(self, context: dict | None) -> None:
        self.viz.set_context(context)

    def log_frame(self, sequence: int | None, frame: Frame) -> None:
        if not self.viz.enabled:
            return
        import rerun as rr

        v = self.viz
        v.set_time(sequence=sequence, sim_time=frame.stamp)
        if self._connection != v.connections:   # a new sink has none of the shapes
            self._connection = v.connections
            self._shapes_logged.clear()
            v.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if self._scene_generation != self.sim.scene_generation:  # new scene: new table and objects
            self._scene_generation = self.sim.scene_generation
            self._shapes_logged = {p for p in self._shapes_logged if p.startswith("robot/")}
            v.log("world/objects", rr.Clear(recursive=True))
            v.log("world/table", rr.Clear(recursive=True))
            v.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log_bodies()
        T = frame.T_base_camera
        h, w = frame.depth.shape
        v.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        v.log("world/camera", rr.Pinhole(image_from_camera=frame.K, resolution=[w, h],
                                          camera_xyz=rr.ViewCoordinates.RDF))
        v.log("world/camera/rgb", rr.Image(frame.rgb).compress(jpeg_quality=90))
        v.log("world/camera/depth", rr.DepthImage(frame.depth, meter=1.0))

    def log_motion(self) -> None:
        """The bodies' poses now, on the sim_time timeline only: a motion plays back between frames."""
        if not self.viz.enabled or self._scene_generation != self.sim.scene_generation:
            return
        self.viz.set_time(sim_time=self.sim.time)
        self._log_bodies()

    def _log_bodies(self) -> None:
        import rerun as rr

        for path, pose, shapes in self.sim.bodies():
            if path not in self._shapes_logged:
                self._log_shapes(path, shapes)
                self._shapes_logged.add(path)
            self.viz.log(f"world/{path}", rr.Transform3D(translation=pose.p, quaternion=rr.Quaternion(xyzw=_xyzw(pose.q))))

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
