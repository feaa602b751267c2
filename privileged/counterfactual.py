"""Counterfactual pushes (privileged: reads ground truth). From a frame's exact physics state,
each proposal is pushed in a physics copy, as the robot would push it, and labelled by the four
criteria of ``shared/push_cnn/labels.py``. No rendering; numpy in, numpy out.

"As the robot would": the closed gripper (the planner's palm and finger boxes) is a kinematic
body moved along the tool path of a push-repertoire stance: from ``approach_rise`` above the
pre-push pose down to it, the straight push, then up by ``retract_lift``; the scene then settles
as simrobot lets it after a motion. The push line is the planner's own (``push_line``), from a
cloud of the objects' true surfaces: where the fingers' gap holds a lower object (the bottom of a
stack), they push above it, as the robot does. The arm itself is not simulated: where it would have touched
an object on the way, the counterfactual does not know (the planner's verdict, asked for apart,
says whether the arm can make the push at all).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import sapien
from scipy.spatial import ConvexHull

from services.planner.body import BOX_CENTRE_X, BOX_HALVES, BOX_PARTS
from services.planner.config import PlannerConfig
from services.planner.core import push_line
from services.planner.stances import Stance, parse_all
from services.planner.world import Clearance, World
from services.simrobot.sim import Simulation
from shared.geometry import convex_vertices, gjk_distance, pose_matrix, transform_points
from shared.push_cnn.labels import TOOL_PATH, TOOL_PATHS, LabelRules, label_push, pushed_object
from shared.robot import pr2
from shared.scene import table_top_height
from shared.singulation import FALLEN_DEPTH, SUCCESS_DISTANCE
from shared.wire import Body

log = logging.getLogger("counterfactual")
LOST_DEPTH = 1.0   # m below the table top: where an object whose pose PhysX lost is put

UP = np.array([0.0, 0.0, 1.0])
PARK = sapien.Pose([0.0, 0.0, -5.0])   # where the probe waits, far under the floor
SETTLE_S = 3.0                          # as simrobot after a motion
LATER_S = 7.0                           # more settling, for what still rolls then (the oracle looks ahead)
BLOCK_TOLERANCE = 0.002                 # m of overlap with an object the gripper's descent may graze
# the parts whose way down must be free: the fingers, which go down beside the object to the push's
# height. The palm, wider and above them, grazes a tall object's upper edge on the way down as the
# robot's own does (the planner plans such pushes, and the label includes the shove).
BLOCKING_PARTS = ("fingers",)
CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], np.float64)
SURFACE_SPACING = 0.004                 # m between the true-surface points of the planner's world


@dataclass(frozen=True)
class Proposal:
    start: np.ndarray      # (3,) base_footprint
    direction: np.ndarray  # (3,) unit, horizontal
    length: float
    segment: int


def surface_points(vertices: np.ndarray, spacing: float = SURFACE_SPACING) -> np.ndarray:
    """(n, 3) points on a convex body's surface (its local frame), about ``spacing`` apart: what
    a depth camera would see of it from every side. Seeded, so a body always gets the same."""
    hull = ConvexHull(vertices)
    a, b, c = (vertices[hull.simplices[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    counts = np.maximum(1, np.ceil(areas / spacing ** 2)).astype(int)
    rng = np.random.default_rng(0)
    u, v = rng.random(counts.sum()), rng.random(counts.sum())
    flip = u + v > 1
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    k = np.repeat(np.arange(len(areas)), counts)
    return a[k] + u[:, None] * (b[k] - a[k]) + v[:, None] * (c[k] - a[k])


def true_world(clouds: list[np.ndarray], table_top: float, config: PlannerConfig) -> World:
    """The planner's world of a frame from the objects' true surfaces (base_footprint clouds):
    the points above ``min_obstacle_height``, as the planner keeps them of a depth image. It has
    no table outline: ``push_line`` does not ask for one."""
    cloud = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    cloud = cloud[cloud[:, 2] - table_top > config.min_obstacle_height]
    return World(UP, -table_top, np.zeros((0, 2)), cloud, Clearance(cloud))


def tool_path(start: np.ndarray, direction: np.ndarray, length: float, world: World, stance: Stance,
              config: PlannerConfig) -> tuple[np.ndarray, list[tuple[np.ndarray, float]]]:
    """The tool frame's orientation and its waypoints, each with the speed (m/s) to reach it:
    above the pre-push pose, down to it, along the push, up again. ``world``: the frame's, before
    the push (``true_world``)."""
    at_start = world.start_view(start, direction, length, config.corridor_half_width, config.pre_push_gap)
    line = push_line(stance, start, direction, length, world, at_start, config)
    above = line.pre + config.approach_rise * UP
    return line.R, [(above, 0.0), (line.pre, config.approach_speed), (line.end, config.push_speed),
                    (line.end + config.retract_lift * UP, config.approach_speed)]


def sampled(waypoints: list[tuple[np.ndarray, float]], dt: float) -> np.ndarray:
    """(n, 3) positions, one per physics step, along the waypoints at their speeds."""
    points = [waypoints[0][0][None]]
    for (a, _), (b, speed) in zip(waypoints, waypoints[1:]):
        steps = max(1, int(np.ceil(np.linalg.norm(b - a) / (speed * dt))))
        t = np.arange(1, steps + 1)[:, None] / steps
        points.append(a + t * (b - a))
    return np.concatenate(points)


class Counterfactual:
    """A physics copy of one scene in which any proposal can be pushed from a packed state."""

    def __init__(self, scene: Body, config: PlannerConfig | None = None, rules: LabelRules | None = None,
                 path: str = TOOL_PATH, blocking: tuple[str, ...] = BLOCKING_PARTS):
        if path not in TOOL_PATHS:
            raise ValueError(f"unknown counterfactual tool path {path!r}: one of {TOOL_PATHS}")
        self.scene, self.config, self.rules, self.path = scene, config or PlannerConfig(), rules or LabelRules(), path
        self.blocking = blocking   # the probe's parts whose way down must be free (another set only to study it)
        self.table_top = table_top_height(scene)
        self.specs = {o["name"]: o for o in scene["objects"]}
        self._fresh()
        self.vertices = {name: convex_vertices(spec) for name, spec in self.specs.items()}
        self.surfaces = {name: surface_points(v) for name, v in self.vertices.items()}
        self._world: tuple[bytes, World] | None = None
        self.far = max(self.rules.singulated, SUCCESS_DISTANCE)   # pairs farther apart: a lower bound is enough
        self._before: tuple[bytes, np.ndarray, list[str]] | None = None

    def _fresh(self) -> None:
        """A new physics scene: PhysX keeps history (contact caches) that a packed state does not
        hold, and a scene reused for another push moved up to millimetres differently (8 objects).
        Without the robot (13 times faster a step): PhysX packs the rigid bodies before the
        articulations, so simrobot's state fits the objects of this copy (a test checks it)."""
        self.sim = Simulation(render=False, with_robot=False)
        self.sim.load(self.scene, check_poses=False)   # a frame's scene, checked when simrobot loaded it
        self.probe = self._build_probe()       # after the objects: outside simrobot's state

    def _build_probe(self) -> Any:
        builder = self.sim.scene.create_actor_builder()
        for part in ("palm", "fingers"):
            k = BOX_PARTS.index(part)
            builder.add_box_collision(sapien.Pose([float(BOX_CENTRE_X[k]) - pr2.TOOL_X, 0.0, 0.0]),
                                      [float(h) for h in BOX_HALVES[k]])
        builder.set_physx_body_type("kinematic")
        # the corners of the boxes whose way down must be free (BLOCK_TOLERANCE smaller), in the tool frame
        self._probe_corners = [CORNERS * (BOX_HALVES[BOX_PARTS.index(part)] - BLOCK_TOLERANCE)
                               + [float(BOX_CENTRE_X[BOX_PARTS.index(part)]) - pr2.TOOL_X, 0.0, 0.0]
                               for part in self.blocking]
        entity = builder.build(name="probe")
        entity.set_pose(PARK)
        return entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)

    def restore(self, physx: bytes) -> list[Body]:
        self._fresh()
        self.sim.scene.physx_system.unpack(physx)
        return self.objects()

    def objects(self) -> list[Body]:
        """Each object's pose now. PhysX, pushed hard into a tight pile, can return a non-finite
        pose (seen once in 1,200 training frames of piles of convex shapes): such an object is
        put ``LOST_DEPTH`` below the table, so the push reads as one that threw it off the table
        (a label's ``on_table`` fails, the oracles' value 0.1), and the labeller goes on."""
        out = []
        for s in self.sim.object_states():
            position, quaternion = np.asarray(s["position"], np.float64), np.asarray(s["quaternion"], np.float64)
            if not (np.isfinite(position).all() and np.isfinite(quaternion).all()):
                log.warning("counterfactual: %s has a non-finite pose after a push: counted as off the table",
                            s["spec"]["name"])
                position, quaternion = np.array([0.0, 0.0, self.table_top - LOST_DEPTH]), np.array([1.0, 0, 0, 0])
            out.append({"name": s["spec"]["name"], "position": position, "quaternion": quaternion})
        return out

    def push(self, physx: bytes, proposal: Proposal, stance: Stance | None = None) -> tuple[list[Body], list[Body]]:
        """Objects before and after pushing ``proposal`` from the packed state ``physx``."""
        before, R, waypoints = self._prepare(physx, proposal, stance)
        return before, self._run(R, waypoints)

    def _prepare(self, physx: bytes, proposal: Proposal, stance: Stance | None
                 ) -> tuple[list[Body], np.ndarray, list[tuple[np.ndarray, float]]]:
        """The state restored, and the tool's orientation and waypoints for the push."""
        before = self.restore(physx)
        R, waypoints = tool_path(proposal.start, proposal.direction, proposal.length, self.world(physx, before),
                                 stance or parse_all(self.config.stances)[0], self.config)
        return before, R, waypoints

    def _run(self, R: np.ndarray, waypoints: list[tuple[np.ndarray, float]]) -> list[Body]:
        """The probe along the waypoints, then the scene settles; the objects after."""
        frame = np.eye(4)
        frame[:3, :3] = R
        q = sapien.Pose(frame).q
        path = sampled(waypoints, self.sim.exec_config.timestep)
        self.probe.entity.set_pose(sapien.Pose(path[0], q))
        step, target, pose = self.sim.scene.physx_system.step, self.probe.set_kinematic_target, sapien.Pose
        for p in path[1:]:
            target(pose(p, q))
            step()
        self.probe.entity.set_pose(PARK)
        self.sim.settle(SETTLE_S)
        return self.objects()

    def passed_through(self, objects: list[Body], R: np.ndarray, waypoints: list[tuple[np.ndarray, float]]
                       ) -> list[str]:
        """The objects the closed gripper's fingers would have to pass through on their way down
        to the pre-push pose: their box (less ``BLOCK_TOLERANCE`` all round; ``blocking``),
        swept from above the pose down to it, overlaps their true hulls. No gripper can: the
        kinematic probe would shove them aside as nothing real does, so such a push is not one
        the robot could make."""
        (above, _), (pre, _) = waypoints[0], waypoints[1]
        parts = [np.vstack([at + corners @ R.T for at in (above, pre)]) for corners in self._probe_corners]
        out = []
        for o in objects:
            hull = self._hull(o)
            lo, hi = hull.min(axis=0), hull.max(axis=0)
            if any((part.min(axis=0) <= hi).all() and (part.max(axis=0) >= lo).all() and gjk_distance(part, hull) == 0.0
                   for part in parts):
                out.append(o["name"])
        return out

    def label(self, physx: bytes, proposal: Proposal, target: int | None, stance: Stance | None = None,
              later: bool = True) -> Body:
        """The proposal's counterfactual label (shared/push_cnn/labels.py; ``target``: the index of the
        object its segment lies on, see ``targets``) and what else the push did: ``blocked``, the
        objects the gripper would pass through to get to it (``passed_through``: the label is the
        push's as the probe makes it, whatever it went through); ``later``: also
        ``off_table_later`` (LATER_S more settling, which the oracle needs and a data set does not:
        it doubles a label's physics)."""
        d_before, falls_anyway = self._frame(physx)
        before, R, waypoints = self._prepare(physx, proposal, stance)
        blocked = self.passed_through(before, R, waypoints)
        after = self._run(R, waypoints)
        d_after = self.distances(after, before, d_before)
        result = label_push(before, after, self.specs, self.table_top, target, proposal.start, proposal.direction,
                            self.rules, (d_before, d_after))
        outcome = result | {"off_table": self.fallen(after), "blocked": blocked,
                            "singulated_before": self.singulated(before, d_before),
                            "singulated_after": self.singulated(after, d_after),
                            "clearance_before": self.clearance(d_before), "clearance_after": self.clearance(d_after)}
        if later:   # the label is as the robot sees it; what falls later, the oracle needs
            self.sim.settle(LATER_S)
            outcome["off_table_later"] = [name for name in self.fallen(self.objects()) if name not in falls_anyway]
        return outcome

    def world(self, physx: bytes, objects: list[Body]) -> World:
        """The planner's world of the state ``physx`` (its ``objects``), built once per state."""
        if self._world is None or self._world[0] != physx:
            clouds = [transform_points(pose_matrix(o["position"], o["quaternion"]), self.surfaces[o["name"]])
                      for o in objects] if self.path == TOOL_PATH else []   # the old path: nothing in the gap
            self._world = (physx, true_world(clouds, self.table_top, self.config))
        return self._world[1]

    def _frame(self, physx: bytes) -> tuple[np.ndarray, list[str]]:
        """What is the same for every proposal of a frame: the distances before the push, and what
        falls off the table with no push at all (still rolling at the frame), once per state."""
        if self._before is None or self._before[0] != physx:
            before = self.restore(physx)
            self.sim.settle(SETTLE_S + LATER_S)
            self._before = (physx, self.distances(before), self.fallen(self.objects()))
        return self._before[1], self._before[2]

    def fallen(self, objects: list[Body]) -> list[str]:
        return [o["name"] for o in objects if o["position"][2] < self.table_top - FALLEN_DEPTH]

    def distances(self, objects: list[Body], then: list[Body] | None = None, known: np.ndarray | None = None
                  ) -> np.ndarray:
        """Pairwise surface distances, as the referee measures them, exact (``gjk_distance``, to
        1e-9 m) up to ``self.far``: farther pairs get a lower bound above it (the gap between their
        bounding boxes, or between their bounding spheres), which is all a label, a singulated
        count or a clearance needs (each compares a distance with, or caps it at, the success
        distance). Pairs of objects that did not move since ``then`` keep ``known``."""
        n = len(objects)
        moved = np.ones(n, bool) if then is None else np.array(
            [not (np.allclose(a["position"], b["position"], atol=1e-5) and np.allclose(a["quaternion"], b["quaternion"],
                                                                                      atol=1e-5))
             for a, b in zip(objects, then)])
        dist = np.full((n, n), np.inf) if known is None else known.copy()
        hulls = [self._hull(o) for o in objects]
        boxes = [(h.min(axis=0), h.max(axis=0)) for h in hulls]
        for i in range(n):
            for j in range(i + 1, n):
                if not (moved[i] or moved[j]):
                    continue
                gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(boxes[i][0] - boxes[j][1],
                                                                      boxes[j][0] - boxes[i][1]))))
                dist[i, j] = dist[j, i] = gap if gap > self.far else gjk_distance(hulls[i], hulls[j])
        return dist

    def _hull(self, obj: Body) -> np.ndarray:
        return transform_points(pose_matrix(obj["position"], obj["quaternion"]), self.vertices[obj["name"]])

    @staticmethod
    def clearance(dist: np.ndarray) -> float:
        """The sum over objects of their distance to the nearest other, each counted up to the
        success distance: how far the scene is from singulated (it grows as piles come apart)."""
        nearest = np.where(np.eye(len(dist), dtype=bool), np.inf, dist).min(axis=1)
        return round(float(np.minimum(nearest, SUCCESS_DISTANCE).sum()), 5)

    def singulated(self, objects: list[Body], dist: np.ndarray) -> int:
        """How many objects stand on the table at least the success distance from every other."""
        on_table = np.array([o["position"][2] >= self.table_top - FALLEN_DEPTH for o in objects])
        nearest = np.where(np.eye(len(objects), dtype=bool), np.inf, dist).min(axis=1)
        return int(((nearest >= SUCCESS_DISTANCE) & on_table).sum())


def targets(proposals: list[Proposal], segments: np.ndarray, labels: np.ndarray, rules: LabelRules | None = None
            ) -> list[int | None]:
    """The object each proposal's segment lies on (ground-truth label image), or None."""
    rules = rules or LabelRules()
    found: dict[int, int | None] = {}
    for p in proposals:
        if p.segment not in found:
            found[p.segment] = pushed_object(segments, labels, p.segment, rules.min_share)[0]
    return [found[p.segment] for p in proposals]
