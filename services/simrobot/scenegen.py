"""Settled, cluttered starting scenes from a seed, made with real physics.

Objects are placed around a pile centre without overlap, herded together by a force toward the
centre (as a person pushes a pile together), some are dropped on top of others, and the scene
settles. A draw is kept only if, after settling, every object touches another, none lies
singulated, the requested stacks stand, and all lie within the arms' reach.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import sapien

from services.simrobot.sim import Simulation
from shared.geometry import min_distance, pose_matrix, surface_points, transform_points, yaw_quat
from shared.meshes import read_obj
from shared.scene import SCENE_FORMAT, SceneError, mesh_path, save_scene, validate_scene
from shared.shapes import MODES as CONVEX_MODES
from shared.shapes import draw_convex

TABLE = {
    "size": [0.8, 1.2], "height": 0.72, "thickness": 0.04,
    "pose": {"position": [0.68, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0]},
    "friction": 0.5, "color": [0.62, 0.47, 0.32],
}
PILE_CENTRE = (0.52, 0.0)
REACH_X = (0.30, 0.80)
REACH_Y = 0.38
TOUCH = 0.005          # m: surfaces closer than this touch
SINGULATED = 0.03      # m: the success distance of a trial

# The test family: the experiment scenes use only these (training never does).
TEST_OBJECTS: list[dict[str, Any]] = [
    {"name": "tea_box", "shape": "box", "size": [0.14, 0.07, 0.07], "mass": 0.15, "color": [0.85, 0.65, 0.1]},
    {"name": "book", "shape": "box", "size": [0.20, 0.14, 0.035], "mass": 0.4, "color": [0.2, 0.3, 0.7]},
    {"name": "soup_can", "shape": "cylinder", "radius": 0.034, "height": 0.10, "mass": 0.35, "color": [0.8, 0.1, 0.1]},
    {"name": "mug", "shape": "cylinder", "radius": 0.042, "height": 0.09, "mass": 0.3, "color": [0.95, 0.95, 0.9]},
    {"name": "butter", "shape": "box", "size": [0.11, 0.065, 0.05], "mass": 0.25, "color": [0.95, 0.9, 0.5]},
    {"name": "hex_box", "shape": "mesh", "mesh": "meshes/test_hex_box.obj", "mass": 0.2, "color": [0.2, 0.6, 0.3]},
    {"name": "wedge", "shape": "mesh", "mesh": "meshes/test_wedge.obj", "mass": 0.2, "color": [1.0, 0.8, 0.3]},
    {"name": "spray_bottle", "shape": "cylinder", "radius": 0.03, "height": 0.14, "mass": 0.3,
     "color": [0.3, 0.7, 0.9]},
    {"name": "cereal_box", "shape": "box", "size": [0.16, 0.06, 0.12], "mass": 0.3, "color": [0.9, 0.4, 0.1]},
    {"name": "jar", "shape": "cylinder", "radius": 0.05, "height": 0.07, "mass": 0.3, "color": [0.6, 0.3, 0.2]},
]
SPONGE = {"shape": "box", "size": [0.11, 0.075, 0.045], "mass": 0.05, "friction": 0.9, "color": [0.95, 0.85, 0.2]}
TRAIN_MESHES = ["meshes/train_oct_box.obj", "meshes/train_tri_prism.obj", "meshes/train_pebble.obj"]
# The shapes-held-out validation family: shapes neither training nor the experiments use, to
# measure how the learned ranker carries to shapes it never saw (shared/meshes.py makes them)
VAL_SHAPE_MESHES = ["meshes/val_frustum.obj", "meshes/val_parallelogram.obj", "meshes/val_pentagon.obj",
                    "meshes/val_chamfered_box.obj", "meshes/val_dome.obj"]


def draw_objects(family: str, n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    if family == "test":
        picks = rng.choice(len(TEST_OBJECTS), size=n, replace=n > len(TEST_OBJECTS))
        objs = []
        for k, i in enumerate(picks):
            obj = dict(TEST_OBJECTS[i])
            obj["name"] = f"{obj['name']}_{k}"
            objs.append(obj)
        return objs
    if family == "test-sponges":
        return [{"name": f"sponge_{k}", **SPONGE} for k in range(n)]
    if family == "train":  # boxes, cylinders and meshes of random size and colour
        objs = []
        for k in range(n):
            kind = rng.choice(["box", "cylinder", "mesh"], p=[0.5, 0.3, 0.2])
            obj: dict[str, Any] = {"name": f"train_{kind}_{k}", "shape": str(kind),
                                   "mass": float(rng.uniform(0.08, 0.5)),
                                   "color": rng.uniform(0.1, 0.95, 3).round(3).tolist()}
            if kind == "box":
                obj["size"] = rng.uniform([0.04, 0.04, 0.03], [0.18, 0.12, 0.12]).round(3).tolist()
            elif kind == "cylinder":
                radius = round(float(rng.uniform(0.025, 0.055)), 3)   # drawn before the height: seeded order
                obj.update(radius=radius, height=round(float(rng.uniform(0.04, 0.13)), 3))
            else:
                obj.update(mesh=TRAIN_MESHES[int(rng.integers(len(TRAIN_MESHES)))],
                           scale=[round(float(rng.uniform(0.8, 1.3)), 3)] * 3)
            objs.append(obj)
        return objs
    if family == "val-shapes":   # each a held-out shape, scaled 0.8..1.25, of random mass and colour
        objs = []
        for k in range(n):
            mesh = VAL_SHAPE_MESHES[int(rng.integers(len(VAL_SHAPE_MESHES)))]
            objs.append({"name": f"val_{Path(mesh).stem[4:]}_{k}", "shape": "mesh", "mesh": mesh,
                         "scale": [round(float(rng.uniform(0.8, 1.25)), 3)] * 3,
                         "mass": float(rng.uniform(0.08, 0.5)), "color": rng.uniform(0.1, 0.95, 3).round(3).tolist()})
        return objs
    if family in CONVEX_MODES:   # procedural convex objects of many families (shared/shapes.py)
        return [draw_convex(family, k, rng) for k in range(n)]
    raise ValueError(f"unknown object family {family!r}")


def _footprint_radius(obj: dict[str, Any]) -> float:
    if obj["shape"] == "box":
        return math.hypot(obj["size"][0], obj["size"][1]) / 2
    if obj["shape"] == "cylinder":
        return obj["radius"]
    vertices, _ = read_obj(mesh_path(obj))
    vertices = vertices * np.asarray(obj.get("scale", [1.0, 1.0, 1.0]))
    return float(np.linalg.norm(vertices[:, :2], axis=1).max())


def _half_height(obj: dict[str, Any]) -> float:
    if obj["shape"] == "box":
        return obj["size"][2] / 2
    if obj["shape"] == "cylinder":
        return obj["height"] / 2
    vertices, _ = read_obj(mesh_path(obj))
    return float(-(vertices[:, 2] * obj.get("scale", [1, 1, 1])[2]).min())


def _initial_poses(objs: list[dict[str, Any]], n_stacked: int, rng: np.random.Generator) -> list[list[float]]:
    top = TABLE["height"]
    centre = np.array(PILE_CENTRE) + rng.uniform([-0.04, -0.08], [0.04, 0.08])
    placed: list[tuple[np.ndarray, float]] = []
    poses = []
    base = len(objs) - n_stacked
    for i, obj in enumerate(objs):
        r = _footprint_radius(obj)
        if i < base:
            if not placed:
                xy = centre
            else:
                for _ in range(200):
                    anchor, ar = placed[int(rng.integers(len(placed)))]
                    angle = rng.uniform(0, 2 * math.pi)
                    xy = anchor + (ar + r + 0.003) * np.array([math.cos(angle), math.sin(angle)])
                    if all(np.linalg.norm(xy - p) >= pr + r + 0.002 for p, pr in placed):
                        break
            placed.append((xy, r))
            z = top + _half_height(obj) + 0.002
        else:  # dropped on top of one of the base objects
            j = int(rng.integers(base))
            xy = placed[j][0] + rng.uniform(-0.01, 0.01, 2)
            z = top + 2 * _half_height(objs[j]) + _half_height(obj) + 0.01 + 0.08 * (i - base)
        poses.append([float(xy[0]), float(xy[1]), float(z), float(rng.uniform(-math.pi, math.pi))])
    return poses


def _scene(name: str, objs: list[dict[str, Any]], poses: list[list[float]], family: str) -> dict[str, Any]:
    objects = []
    for obj, (x, y, z, yaw) in zip(objs, poses):
        objects.append({**obj, "friction": obj.get("friction", 0.5),
                        "pose": {"position": [x, y, z], "quaternion": yaw_quat(yaw)}})
    version = "1.1" if any("mesh_obj" in o for o in objects) else "1.0"   # 1.1: meshes inlined
    return {"format": SCENE_FORMAT, "version": version, "name": name, "object_family": family,
            "table": TABLE, "objects": objects}


def _herd(sim: Simulation, seconds: float, accel: float = 7.0) -> None:
    """Push every object toward the pile centre with a horizontal force, in physics."""
    steps = int(seconds / sim.exec_config.timestep)
    centre = np.array(PILE_CENTRE)
    for _ in range(steps):
        for state, entity in zip(sim.object_states(), sim.object_entities()):
            body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            d = centre - state["position"][:2]
            dist = np.linalg.norm(d)
            if dist > 1e-3:
                f = body.mass * accel * d / dist
                body.add_force_torque([float(f[0]), float(f[1]), 0.0], [0.0, 0.0, 0.0])
        sim.step()


def touch_distance(a: np.ndarray, b: np.ndarray, within: float) -> float:
    """``min_distance(a, b)`` where it is at most ``within``; otherwise some distance above ``within``.
    Only points within ``within`` of the other set's bounding box can be that close, and in a draw's
    check (the slow part of generating a scene) the distance is only compared with TOUCH."""
    lo_a, hi_a, lo_b, hi_b = a.min(0), a.max(0), b.min(0), b.max(0)
    gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo_a - hi_b, lo_b - hi_a))))
    a_near = a[((a >= lo_b - within) & (a <= hi_b + within)).all(1)]
    b_near = b[((b >= lo_a - within) & (b <= hi_a + within)).all(1)]
    if gap > within or len(a_near) == 0 or len(b_near) == 0:
        return max(gap, float(np.nextafter(within, 1.0)))
    return min_distance(a_near, b_near)


def check_clutter(scene: dict[str, Any], want_stacked: bool) -> str | None:
    """Why a settled scene is not a valid cluttered start, or None."""
    top = TABLE["height"]
    clouds, lows = [], []
    for obj in scene["objects"]:
        p, q = obj["pose"]["position"], obj["pose"]["quaternion"]
        pts = transform_points(pose_matrix(p, q), surface_points(obj, 0.004))
        clouds.append(pts)
        lows.append(pts[:, 2].min())
        if not (REACH_X[0] <= p[0] <= REACH_X[1] and abs(p[1]) <= REACH_Y):
            return f"{obj['name']} out of reach at {p[:2]}"
        if p[2] < top:
            return f"{obj['name']} fell off the table"
    n = len(clouds)
    dist = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            dist[i, j] = dist[j, i] = touch_distance(clouds[i], clouds[j], TOUCH)
    for i in range(n):
        if dist[i].min() > TOUCH:
            return f"{scene['objects'][i]['name']} touches nothing (over {TOUCH * 100:.1f} cm away)"
    if want_stacked and not any(low > top + 0.01 for low in lows):
        return "no object stayed stacked"
    # every object touches another, so none is singulated; the pile must also be one cluster
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in np.nonzero(dist[i] <= TOUCH)[0]:
            if int(j) not in seen:
                seen.add(int(j))
                todo.append(int(j))
    if len(seen) != n:
        return "the objects form more than one cluster"
    return None


def generate_scene(name: str, n_objects: int, family: str, seed: int, max_tries: int = 60) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    sim = Simulation(with_robot=False, render=False)
    last = ""
    for _ in range(max_tries):
        objs = draw_objects(family, n_objects, rng)
        n_stacked = int(rng.random() < 0.6) + int(n_objects >= 6 and rng.random() < 0.4)
        draft = _scene(name, objs, _initial_poses(objs, n_stacked, rng), family)
        sim.load(draft, check_poses=False)
        sim.settle(1.0)
        _herd(sim, 0.8)
        sim.settle(4.0)
        poses = {}
        for state in sim.object_states():
            poses[state["spec"]["name"]] = {"position": [round(float(v), 5) for v in state["position"]],
                                            "quaternion": [round(float(v), 6) for v in state["quaternion"]]}
        for obj in draft["objects"]:
            obj["pose"] = poses[obj["name"]]
            norm = math.sqrt(sum(v * v for v in obj["pose"]["quaternion"]))
            obj["pose"]["quaternion"] = [round(v / norm, 6) for v in obj["pose"]["quaternion"]]
        last = check_clutter(draft, want_stacked=n_stacked > 0) or ""
        if not last:
            try:   # the check a scene file gets (settling can leave two objects a few mm inside each other)
                validate_scene(draft, name)
            except SceneError as exc:
                last = str(exc)
                continue
            return draft
    raise RuntimeError(f"{name}: no valid cluttered scene in {max_tries} draws (last: {last})")


def generate_set(set_name: str, count: int, out: str | Path, seed: int, n_objects: int,
                 family: str = "test") -> list[Path]:
    paths = []
    for i in range(count):
        scene = generate_scene(f"{set_name}/{i:03d}", n_objects, family, seed=seed * 10_000 + i)
        path = Path(out) / set_name / f"{i:03d}.json"
        save_scene(scene, path)
        paths.append(path)
    return paths


def single_object_scene(name: str, seed: int, family: str = "test",
                        x_range: tuple[float, float] = (0.38, 0.63), y_half: float = 0.25) -> dict[str, Any]:
    """One object of the family at a seeded random position and yaw on the table (not settled)."""
    rng = np.random.default_rng(seed)
    obj = draw_objects(family, 1, rng)[0]
    x, y = rng.uniform(*x_range), rng.uniform(-y_half, y_half)
    z = TABLE["height"] + _half_height(obj) + 0.002
    return _scene(name, [obj], [[float(x), float(y), float(z), float(rng.uniform(-math.pi, math.pi))]], family)
