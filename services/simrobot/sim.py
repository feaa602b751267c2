"""simrobot's core: a SAPIEN 3 scene with PhysX physics and rendering of the PR2, a table and
the objects of a scene file. No I/O beyond loading the robot model; numpy in, numpy out.

The world frame is the robot's ``base_footprint`` (the robot base is fixed at the origin).
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import sapien

from shared.messages import ROBOT_LABEL
from shared.robot import pr2
from shared.scene import mesh_path, validate_scene

YIELD_EVERY_S = 0.005  # s of stepping between the 0.1 ms sleeps that let other threads run
# SAPIEN keeps every mesh file it loads (render models, cooked PhysX convexes) until its caches
# are cleared: procedural shapes bring new meshes with every scene, and simrobot grew without
# bound (benchmarks/bench_sim_memory.py). After this many distinct object meshes a new world
# clears both caches; the robot's meshes load again once.
MESH_CACHE_LIMIT = 256
_meshes_loaded: set[str] = set()   # object meshes loaded since the caches were last cleared
ROBOT_COLLISION_GROUP_BIT = 1  # a bit shared by every robot shape in collision group 2: no self collision


def clear_mesh_caches() -> None:
    """Drop SAPIEN's cached meshes; the scenes alive keep what they use (the caches hold only
    references), and a mesh loaded again is read and cooked again, to the same shape."""
    sapien.render.clear_cache(models=True, images=False)
    sapien.physx.clear_cache()
    _meshes_loaded.clear()


@dataclass
class CameraConfig:
    width: int = 960
    height: int = 540
    # Kinect v2 colour camera: about 84.1 x 53.8 degrees; fx = fy ~ 530 at 960 x 540.
    focal: float = 530.0
    near: float = 0.05
    far: float = 10.0
    min_depth: float = 0.5   # the Kinect v2 measures 0.5 .. 4.5 m; outside is invalid (0)
    max_depth: float = 4.5

    def scaled_focal(self) -> float:
        return self.focal * self.width / 960.0


@dataclass
class ExecutionConfig:
    timestep: float = 1.0 / 240.0
    stiffness: float = 2000.0
    damping: float = 200.0
    tracking_tolerance: float = 0.35   # rad: farther than this from the target for too long fails
    tracking_patience: float = 0.6     # s
    hold_time: float = 0.3             # s holding the last point of each part (not the scene's settling)
    velocity_margin: float = 1.05      # allowed factor over the PR2 velocity limits
    # 1/s on every object's spin: stands in for rolling resistance, which PhysX does not model (a
    # tipped bottle or can otherwise rolls on at constant speed until it falls off the table), and
    # for the loss in a rocking contact, which PhysX hardly has either: at 2 /s a bottle nudged onto
    # its rim rocked for over 30 s, gaining spin, and walked off the table; at 10 /s it stands
    # still within 4 s. A sliding object's spin meets far more friction than this (about a tenth
    # more for a box turning at 1 rad/s)
    object_angular_damping: float = 10.0


@dataclass
class Frame:
    rgb: np.ndarray          # (H, W, 3) uint8
    depth: np.ndarray        # (H, W) float32, metres along the optical axis, 0 = invalid
    labels: np.ndarray       # (H, W) int32, object index + 1, ROBOT_LABEL, 0 = neither (ground truth)
    K: np.ndarray            # (3, 3), integer pixel coordinates at pixel centres
    T_base_camera: np.ndarray  # (4, 4) optical frame -> base_footprint
    joint_names: list[str]
    joint_positions: np.ndarray
    stamp: float


@dataclass
class ExecutionResult:
    ok: bool
    failed_part: str | None = None
    error: str | None = None
    max_tracking_error: float = 0.0
    table_contacts: list[str] = field(default_factory=list)  # robot links that touched the table


@dataclass
class _Object:
    spec: dict[str, Any]
    entity: sapien.Entity


class Simulation:
    def __init__(self, camera: CameraConfig | None = None, execution: ExecutionConfig | None = None,
                 with_robot: bool = True, render: bool = True):
        self.camera_config = camera or CameraConfig()
        self.exec_config = execution or ExecutionConfig()
        self.with_robot, self.with_render = with_robot, render
        self.time = 0.0
        self._yielded = time.perf_counter()
        self.scene_doc: dict[str, Any] | None = None
        self.scene_generation = 0  # counts loads, so observers can tell a new scene
        self._new_world()

    def _new_world(self) -> None:
        """A fresh SAPIEN scene: ground, robot (arms home), camera and lights. PhysX keeps history
        in a scene (contact caches, the order of its bodies), so the same scene loaded twice into
        one scene would not move the same way: every load starts from a new one."""
        # without rendering, the table and objects get no visual shapes (the same motion, cheaper to
        # build, which the counterfactual labeller does for every push)
        if MESH_CACHE_LIMIT and len(_meshes_loaded) > MESH_CACHE_LIMIT:
            clear_mesh_caches()
        self.scene = sapien.Scene()
        self.scene.set_timestep(self.exec_config.timestep)
        self.scene.add_ground(0.0, render=self.with_render)
        self._objects: list[_Object] = []
        self._table: list[sapien.Entity] = []
        self.robot: Any = None
        if self.with_robot:
            self._load_robot()
        self.camera = self._mount_camera() if (self.with_render and self.with_robot) else None
        if self.with_render:
            self.scene.set_ambient_light([0.45, 0.45, 0.45])
            self.scene.add_directional_light([0.3, 0.2, -1.0], [0.75, 0.75, 0.72], shadow=True)
            self.scene.add_point_light([0.6, 0.0, 2.2], [0.6, 0.6, 0.6])

    # ------------------------------------------------------------------ robot

    def _load_robot(self) -> None:
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "pr2.urdf"
            path.write_text(pr2.urdf())
            robot = loader.load(str(path))
        robot.set_name("pr2")
        for link in robot.links:
            for shape in link.collision_shapes:
                groups = shape.get_collision_groups()
                groups[2] |= ROBOT_COLLISION_GROUP_BIT
                shape.set_collision_groups(groups)
        self.joints = {j.name: j for j in robot.active_joints}
        self.joint_names = [j.name for j in robot.active_joints]
        self.links = {link.name: link for link in robot.links}
        for joint in robot.active_joints:
            gain = 20.0 if joint.name == "torso_lift_joint" else 1.0  # the torso carries the arms
            joint.set_drive_properties(stiffness=gain * self.exec_config.stiffness,
                                       damping=gain * self.exec_config.damping,
                                       force_limit=max(pr2.JOINT_LIMITS[joint.name].effort, 30.0))
        self.robot = robot
        self._reset_robot()

    def _reset_robot(self) -> None:
        """Every joint at its default (arms home), at rest, drives holding it."""
        q0 = pr2.default_joint_positions()
        self.robot.set_qpos(np.array([q0[n] for n in self.joint_names]))
        self.robot.set_qvel(np.zeros(len(self.joint_names)))
        for name, value in q0.items():
            self.joints[name].set_drive_target(value)

    def _mount_camera(self) -> Any:
        c = self.camera_config
        link = self.links[pr2.CAMERA_LINK]
        fovy = 2 * math.atan(c.height / 2 / c.scaled_focal())
        cam = self.scene.add_mounted_camera("head_camera", link.entity, sapien.Pose(), c.width, c.height,
                                            fovy, c.near, c.far)
        cam.set_focal_lengths(c.scaled_focal(), c.scaled_focal())
        cam.set_principal_point(c.width / 2, c.height / 2)
        return cam

    def qpos(self) -> np.ndarray:
        return np.asarray(self.robot.get_qpos(), dtype=np.float64)

    def arm_indices(self, arm: str) -> list[int]:
        return [self.joint_names.index(n) for n in pr2.arm_joints(arm)]

    def link_pose(self, name: str) -> np.ndarray:
        return self.links[name].entity_pose.to_transformation_matrix()

    # ------------------------------------------------------------------ scene

    def load(self, scene: dict[str, Any], check_poses: bool = True) -> None:
        """Table and objects of a scene document in a fresh physics scene, arms home: the same
        document always moves the same way, whatever was loaded before. ``check_poses``: refuse an
        arrangement that cannot stand (the generator's drafts, dropped from above, skip it)."""
        validate_scene(scene, poses=check_poses)
        if self.scene_doc is not None:
            self._new_world()
        self.scene_doc = scene
        self._build_table(scene["table"])
        for spec in scene["objects"]:
            self._objects.append(_Object(spec, self._build_object(spec)))
        self.scene_generation += 1

    def _material(self, friction: float) -> Any:
        return sapien.physx.PhysxMaterial(static_friction=friction, dynamic_friction=friction, restitution=0.0)

    def _build_table(self, table: dict[str, Any]) -> None:
        sx, sy = table["size"]
        height, thick = table["height"], table.get("thickness", 0.04)
        color = [*table.get("color", [0.55, 0.42, 0.3]), 1.0]
        base = sapien.Pose(table["pose"]["position"], table["pose"]["quaternion"])
        builder = self.scene.create_actor_builder()
        top = sapien.Pose([0, 0, height - thick / 2])
        builder.add_box_collision(top, [sx / 2, sy / 2, thick / 2], material=self._material(table.get("friction", 0.5)))
        if self.with_render:
            builder.add_box_visual(top, [sx / 2, sy / 2, thick / 2], material=color)
        for lx in (-1, 1):
            for ly in (-1, 1):
                leg = sapien.Pose([lx * (sx / 2 - 0.04), ly * (sy / 2 - 0.04), (height - thick) / 2])
                builder.add_box_collision(leg, [0.025, 0.025, (height - thick) / 2])
                if self.with_render:
                    builder.add_box_visual(leg, [0.025, 0.025, (height - thick) / 2], material=[0.3, 0.3, 0.3, 1])
        builder.set_physx_body_type("static")
        entity = builder.build(name="table")
        entity.set_pose(base)
        self._table.append(entity)

    def _build_object(self, spec: dict[str, Any]) -> sapien.Entity:
        builder = self.scene.create_actor_builder()
        material = self._material(spec.get("friction", 0.5))
        color = [*spec.get("color", [0.5, 0.5, 0.5]), 1.0]
        if spec["shape"] == "box":
            half = [s / 2 for s in spec["size"]]
            builder.add_box_collision(half_size=half, material=material)
            if self.with_render:
                builder.add_box_visual(half_size=half, material=color)
        elif spec["shape"] == "cylinder":
            # SAPIEN cylinders lie along x; scene cylinders stand along z
            along_z = sapien.Pose(q=[math.cos(math.pi / 4), 0, math.sin(math.pi / 4), 0])
            builder.add_cylinder_collision(along_z, spec["radius"], spec["height"] / 2, material=material)
            if self.with_render:
                builder.add_cylinder_visual(along_z, spec["radius"], spec["height"] / 2, material=color)
        else:
            path, scale = str(mesh_path(spec)), spec.get("scale", [1.0, 1.0, 1.0])
            _meshes_loaded.add(path)
            builder.add_convex_collision_from_file(path, scale=scale, material=material)
            if self.with_render:
                builder.add_visual_from_file(path, scale=scale, material=sapien.render.RenderMaterial(base_color=color))
        entity = builder.build(name=spec["name"])
        # PhysX computed mass and inertia from the default density; scale both to the given mass
        body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        ratio = spec["mass"] / body.get_mass()
        body.set_mass(spec["mass"])
        body.set_inertia(np.asarray(body.get_inertia()) * ratio)
        body.set_angular_damping(self.exec_config.object_angular_damping)
        entity.set_pose(sapien.Pose(spec["pose"]["position"], spec["pose"]["quaternion"]))
        return entity

    # ------------------------------------------------------------------ physics

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            if self.robot is not None:
                self.robot.set_qf(self.robot.compute_passive_force(gravity=True, coriolis_and_centrifugal=True))
            self.scene.step()
            self.time += self.exec_config.timestep
            self._let_others_run()

    def _let_others_run(self) -> None:
        """Sleep 0.1 ms every YIELD_EVERY_S of stepping. SAPIEN's calls release the GIL and take
        it back at once, so a thread waiting for it (an abort's handler, Zenoh's callbacks) never
        gets it while the physics loops: aborts were answered only after the motion (seconds)."""
        now = time.perf_counter()
        if now - self._yielded > YIELD_EVERY_S:
            time.sleep(1e-4)
            self._yielded = time.perf_counter()

    def settle(self, max_time: float = 3.0, speed_tol: float = 2e-3, min_time: float = 0.2) -> float:
        """Step until every object is at rest (or max_time); returns the simulated time spent."""
        dt = self.exec_config.timestep
        spent = 0.0
        while spent < max_time:
            self.step(12)
            spent += 12 * dt
            if spent >= min_time and self.max_object_speed() < speed_tol:
                break
        return spent

    def max_object_speed(self) -> float:
        speeds = [0.0]
        for obj in self._objects:
            body = obj.entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            speeds.append(float(np.linalg.norm(body.linear_velocity)))
            speeds.append(float(np.linalg.norm(body.angular_velocity)) * 0.05)
        return max(speeds)

    # ------------------------------------------------------------------ sensing

    def object_states(self) -> list[dict[str, Any]]:
        """Ground truth: each object's spec and pose (position, quaternion w x y z)."""
        out = []
        for obj in self._objects:
            pose = obj.entity.pose
            out.append({"spec": obj.spec, "position": np.asarray(pose.p, dtype=np.float64),
                        "quaternion": np.asarray(pose.q, dtype=np.float64)})
        return out

    def object_entities(self) -> list[sapien.Entity]:
        return [obj.entity for obj in self._objects]

    def bodies(self) -> list[tuple[str, sapien.Pose, list[Any]]]:
        """(entity path, pose, collision shapes) of every body: robot links, table, objects."""
        out: list[tuple[str, sapien.Pose, list[Any]]] = []
        if self.robot is not None:
            out += [(f"robot/{link.name}", link.entity_pose, link.collision_shapes) for link in self.robot.links]
        for entity in self._table:
            out.append(("table", entity.pose, _shapes(entity)))
        for obj in self._objects:
            out.append((f"objects/{obj.spec['name']}", obj.entity.pose, _shapes(obj.entity)))
        return out

    def robot_table_contacts(self) -> set[str]:
        """Names of the robot links in contact with the table now (PhysX contact points that
        touch, separation <= 0, or carry an impulse)."""
        table = set(self._table)
        touching = set()
        for contact in self.scene.get_contacts():
            a, b = contact.bodies
            if a.entity in table:
                a, b = b, a
            if b.entity not in table or not isinstance(a, sapien.physx.PhysxArticulationLinkComponent):
                continue
            if any(p.separation <= 0.0 or np.abs(p.impulse).max() > 0.0 for p in contact.points):
                touching.add(a.entity.name)
        return touching

    def camera_pose(self) -> np.ndarray:
        T = self.link_pose(pr2.CAMERA_LINK)
        T[:3, :3] = T[:3, :3] @ pr2.LINK_FROM_OPTICAL
        return T

    def intrinsics(self) -> np.ndarray:
        K = np.asarray(self.camera.get_intrinsic_matrix(), dtype=np.float64).copy()
        # SAPIEN puts pixel u's centre at u + 0.5; the protocol puts it at u.
        K[0, 2] -= 0.5
        K[1, 2] -= 0.5
        return K

    def render(self) -> Frame:
        if self.camera is None:
            raise RuntimeError("this simulation has no camera")
        c = self.camera_config
        self.scene.update_render()
        self.camera.take_picture()
        color = self.camera.get_picture("Color")
        position = self.camera.get_picture("Position")
        seg = self.camera.get_picture("Segmentation")
        rgb = np.clip(color[..., :3] * 255.0 + 0.5, 0, 255).astype(np.uint8)
        depth = -position[..., 2]
        invalid = (position[..., 3] >= 1.0) | (depth < c.min_depth) | (depth > c.max_depth)
        depth = np.where(invalid, 0.0, depth).astype(np.float32)
        ids = seg[..., 1].astype(np.int64)
        robot_ids = [link.entity.per_scene_id for link in self.robot.links] if self.robot is not None else []
        lut = np.zeros(max([int(ids.max()), *robot_ids, *(o.entity.per_scene_id for o in self._objects)]) + 1,
                       dtype=np.int32)
        lut[robot_ids] = ROBOT_LABEL
        for i, obj in enumerate(self._objects):
            lut[obj.entity.per_scene_id] = i + 1
        labels = lut[ids]
        return Frame(rgb=rgb, depth=depth, labels=labels, K=self.intrinsics(),
                     T_base_camera=self.camera_pose(), joint_names=list(self.joint_names),
                     joint_positions=self.qpos(), stamp=self.time)

    # ------------------------------------------------------------------ execution

    def check_trajectory(self, joint_names: list[str], times: np.ndarray, positions: np.ndarray) -> str | None:
        """What makes a trajectory unexecutable (unknown joint, limit, speed), or None."""
        for name in joint_names:
            if name not in self.joints:
                return f"unknown joint {name!r}"
        margin = self.exec_config.velocity_margin
        for j, name in enumerate(joint_names):
            lim = pr2.JOINT_LIMITS[name]
            q = positions[:, j]
            if not lim.continuous and (q.min() < lim.lower - 1e-6 or q.max() > lim.upper + 1e-6):
                return f"{name} leaves its limits [{lim.lower}, {lim.upper}]: {q.min():.3f} .. {q.max():.3f}"
            if len(times) > 1:
                speed = np.abs(np.diff(q) / np.diff(times)).max()
                if speed > lim.velocity * margin:
                    return f"{name} at {speed:.2f} rad/s exceeds its limit {lim.velocity} rad/s"
        return None

    def track(self, joint_names: list[str], times: np.ndarray, positions: np.ndarray,
              abort: threading.Event | None = None, observe: Callable[[], None] | None = None,
              observe_every: int = 12) -> ExecutionResult:
        """Drive the named joints along a timed path with physics; fails on lag or abort.
        ``observe`` (e.g. logging the bodies' poses) is called every ``observe_every`` steps."""
        problem = self.check_trajectory(joint_names, times, positions)
        if problem:
            return ExecutionResult(False, error=problem)
        cfg = self.exec_config
        idx = [self.joint_names.index(n) for n in joint_names]
        joints = [self.joints[n] for n in joint_names]
        continuous = np.array([pr2.JOINT_LIMITS[n].continuous for n in joint_names])
        duration = float(times[-1] - times[0]) if len(times) > 1 else 0.0
        worst, lagging_since = 0.0, None
        touched: set[str] = set()
        t, steps = 0.0, 0
        while t <= duration + cfg.hold_time:
            if abort is not None and abort.is_set():
                self._hold()
                return ExecutionResult(False, error="aborted", max_tracking_error=worst, table_contacts=sorted(touched))
            target, velocity = _sample(times, positions, times[0] + min(t, duration))
            # PhysX wraps a continuous joint's position into (-2 pi, 2 pi): aim at the turn of the
            # target nearest where the joint is, or the drive spins it whole turns to get there
            q = self.qpos()[idx]
            aim = np.where(continuous, q + _turn_error(target - q, continuous), target)
            for joint, value, speed in zip(joints, aim, velocity):
                joint.set_drive_target(float(value))
                joint.set_drive_velocity_target(float(speed))  # feed-forward: no lag from damping
            self.step()
            steps += 1
            if observe is not None and steps % observe_every == 0:
                observe()
            touched |= self.robot_table_contacts()
            t = steps * cfg.timestep   # counted, not read off the clock: the same steps whatever ran before
            err = float(np.abs(_turn_error(self.qpos()[idx] - target, continuous)).max())
            worst = max(worst, err) if t <= duration else worst
            if err > cfg.tracking_tolerance:
                lagging_since = t if lagging_since is None else lagging_since
                if t - lagging_since > cfg.tracking_patience:
                    self._hold()
                    why = f"tracking failed: {err:.2f} rad from the target at t={t:.2f} s"
                    return ExecutionResult(False, error=why,
                                           max_tracking_error=worst, table_contacts=sorted(touched))
            else:
                lagging_since = None
        return ExecutionResult(True, max_tracking_error=worst, table_contacts=sorted(touched))

    def _hold(self) -> None:
        q = self.qpos()
        for name, joint in self.joints.items():
            joint.set_drive_target(float(q[self.joint_names.index(name)]))
            joint.set_drive_velocity_target(0.0)

    def go_home(self, arm: str, speed: float = 0.8, observe: Callable[[], None] | None = None) -> ExecutionResult:
        """Raise the arm (shoulder lift first, away from the table), then move all joints home."""
        idx = self.arm_indices(arm)
        names = pr2.arm_joints(arm)
        start = self.qpos()[idx]
        home = pr2.home_pose(arm)
        # continuous joints: go the short way round
        for j, name in enumerate(names):
            if pr2.JOINT_LIMITS[name].continuous:
                home[j] = start[j] + (home[j] - start[j] + math.pi) % (2 * math.pi) - math.pi
        raised = start.copy()
        raised[1] = min(start[1], home[1])
        waypoints = np.stack([start, raised, home])
        gaps = np.abs(np.diff(waypoints, axis=0)).max(axis=1)
        times = np.concatenate([[0.0], np.cumsum(np.maximum(gaps / speed, 0.05))])
        return self.track(names, times, waypoints, observe=observe)


def _turn_error(diff: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """Joint differences with those of continuous joints taken to the nearest turn, in [-pi, pi)."""
    return np.where(continuous, (diff + math.pi) % (2 * math.pi) - math.pi, diff)


def _sample(times: np.ndarray, positions: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity at time t of the piecewise-linear path (times, positions)."""
    if len(times) < 2 or t >= times[-1]:
        return positions[-1], np.zeros(positions.shape[1])
    k = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2))
    span = times[k + 1] - times[k]
    rate = (positions[k + 1] - positions[k]) / span
    return positions[k] + rate * (t - times[k]), rate


def _shapes(entity: sapien.Entity) -> list[Any]:
    for cls in (sapien.physx.PhysxRigidDynamicComponent, sapien.physx.PhysxRigidStaticComponent):
        body = entity.find_component_by_type(cls)
        if body is not None:
            return list(body.collision_shapes)
    return []
