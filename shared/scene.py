"""The scene file format ``singulate.scene`` 1.1 (docs/scenes.md), its validation, and the
seeded perturbation of a start scene.

A scene is JSON: a table and the objects on it, poses in ``base_footprint`` (metres,
quaternions w, x, y, z). ``load_scene`` and ``validate_scene`` raise ``SceneError`` naming the
file and the field that is wrong. A loaded scene is self-contained: ``load_scene`` inlines each
mesh's OBJ text (``mesh_obj``), so the document can travel to a simrobot on another host.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

SCENE_FORMAT = "singulate.scene"
SCENE_VERSION = (1, 1)   # 1.1: mesh paths relative to the file's folder, meshes inlined as mesh_obj
SCENES_ROOT = Path(__file__).resolve().parent.parent / "scenes"
SHAPES = ("box", "cylinder", "mesh")


class SceneError(ValueError):
    pass


def _numbers(value: Any, n: int, where: str, positive: bool = False) -> list[float]:
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    ):
        raise SceneError(f"{where}: expected a list of {n} finite numbers, got {value!r}")
    if positive and not all(v > 0 for v in value):
        raise SceneError(f"{where}: all values must be > 0, got {value!r}")
    return [float(v) for v in value]


def _number(value: Any, where: str, lo: float = 0.0, hi: float = math.inf, strict_lo: bool = True) -> float:
    if value is None:
        raise SceneError(f"{where}: missing (a number in ({lo}, {hi}])")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    if value < lo or (strict_lo and value == lo) or value > hi:
        raise SceneError(f"{where}: {value} is outside the allowed range ({lo}, {hi}]")
    return float(value)


def _pose(value: Any, where: str) -> None:
    if not isinstance(value, dict):
        raise SceneError(f"{where}: expected {{position, quaternion}}")
    _numbers(value.get("position"), 3, f"{where}.position")
    q = _numbers(value.get("quaternion"), 4, f"{where}.quaternion")
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > 1e-3:
        raise SceneError(f"{where}.quaternion: norm {norm:.4f}, must be a unit quaternion (w, x, y, z)")


def _color(value: Any, where: str) -> None:
    c = _numbers(value, 3, where)
    if not all(0.0 <= v <= 1.0 for v in c):
        raise SceneError(f"{where}: colour components must lie in [0, 1]")


MESH_CACHE = Path(tempfile.gettempdir()) / "singulate-meshes"
MAX_MESH_BYTES = 4_000_000

# a seed other than 0 perturbs each start scene by at most these (docs/scenes.md, "Perturbed starts")
PERTURB_SHIFT = 0.002                 # m, in the table plane
PERTURB_YAW = math.radians(2.0)       # about the vertical
PERTURB_FRICTION = 0.10               # relative, each object's friction


def mesh_path(obj: dict[str, Any]) -> Path:
    """A file holding an object's mesh: its inlined OBJ text (``mesh_obj``) written once to a
    cache named by its content; else its ``mesh`` path, a relative one against ``scenes/`` (the
    rule of 1.0 documents sent without their meshes)."""
    text = obj.get("mesh_obj")
    if isinstance(text, str):
        path = MESH_CACHE / f"{hashlib.sha256(text.encode()).hexdigest()[:24]}.obj"
        if not path.is_file():
            MESH_CACHE.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{id(text)}.tmp")
            tmp.write_text(text)
            tmp.replace(path)
        return path
    path = Path(obj["mesh"])
    return path if path.is_absolute() else SCENES_ROOT / path


def _mesh_text(text: Any, where: str) -> None:
    if not isinstance(text, str) or len(text) > MAX_MESH_BYTES:
        raise SceneError(f"{where}.mesh_obj: must be the OBJ text of the mesh (at most {MAX_MESH_BYTES} bytes)")
    vertices = sum(line.startswith("v ") for line in text.splitlines())
    faces = sum(line.startswith("f ") for line in text.splitlines())
    if vertices < 4 or faces < 4:
        raise SceneError(f"{where}.mesh_obj: an OBJ mesh needs at least 4 'v' and 4 'f' lines, "
                         f"got {vertices} and {faces}")


def validate_scene(scene: Any, source: str = "scene", poses: bool = True) -> dict[str, Any]:
    """Check a scene document; returns it unchanged or raises SceneError. ``poses``: also whether
    its objects can stand where it puts them (shared/arrangement.py: on the table, held up, not
    inside each other), which only the generator's drafts, dropped from above, skip."""
    if not isinstance(scene, dict):
        raise SceneError(f"{source}: a scene is a JSON object")
    if scene.get("format") != SCENE_FORMAT:
        raise SceneError(f"{source}: format is {scene.get('format')!r}, expected {SCENE_FORMAT!r}")
    version = scene.get("version")
    if not isinstance(version, str) or not version.count(".") == 1:
        raise SceneError(f"{source}: version must be 'MAJOR.MINOR', got {version!r}")
    major = version.split(".")[0]
    if major != str(SCENE_VERSION[0]):
        raise SceneError(f"{source}: version {version} is not supported (this reader speaks {SCENE_VERSION[0]}.x)")
    if not isinstance(scene.get("name"), str) or not scene["name"]:
        raise SceneError(f"{source}: name must be a non-empty string")

    table = scene.get("table")
    if not isinstance(table, dict):
        raise SceneError(f"{source}: table is missing")
    _numbers(table.get("size"), 2, f"{source}: table.size", positive=True)
    _number(table.get("height"), f"{source}: table.height", 0.1, 2.0)
    _number(table.get("thickness", 0.04), f"{source}: table.thickness", 0.0, 0.5)
    _pose(table.get("pose"), f"{source}: table.pose")
    _number(table.get("friction", 0.5), f"{source}: table.friction", 0.0, 5.0, strict_lo=False)
    if "color" in table:
        _color(table["color"], f"{source}: table.color")

    objects = scene.get("objects")
    if not isinstance(objects, list) or not objects:
        raise SceneError(f"{source}: objects must be a non-empty list")
    names: set[str] = set()
    for i, obj in enumerate(objects):
        _check_object(obj, f"{source}: objects[{i}]", names)
    if poses:
        from shared.arrangement import arrangement_problem

        problem = arrangement_problem(scene, source)
        if problem:
            raise SceneError(problem)
    return scene


def _check_object(obj: Any, where: str, names: set[str]) -> None:
    """One object of a scene's list; ``names`` gathers the names seen so far (each must be unique)."""
    if not isinstance(obj, dict):
        raise SceneError(f"{where}: expected an object")
    name = obj.get("name")
    if not isinstance(name, str) or not name:
        raise SceneError(f"{where}.name: must be a non-empty string")
    if name in names:
        raise SceneError(f"{where}.name: {name!r} appears twice")
    names.add(name)
    where = f"{where} ({name})"   # every later error names the object as well as its place
    shape = obj.get("shape")
    if shape == "box":
        _numbers(obj.get("size"), 3, f"{where}.size", positive=True)
    elif shape == "cylinder":
        _number(obj.get("radius"), f"{where}.radius", 0.0, 1.0)
        _number(obj.get("height"), f"{where}.height", 0.0, 1.0)
    elif shape == "mesh":
        if not isinstance(obj.get("mesh"), str):
            raise SceneError(f"{where}.mesh: must be a path to an .obj file")
        if "mesh_obj" in obj:
            _mesh_text(obj["mesh_obj"], where)
        elif not mesh_path(obj).is_file():
            raise SceneError(f"{where}.mesh: {mesh_path(obj)} does not exist (and no mesh_obj is inlined)")
        _numbers(obj.get("scale", [1.0, 1.0, 1.0]), 3, f"{where}.scale", positive=True)
    else:
        raise SceneError(f"{where}.shape: {shape!r} is not one of {list(SHAPES)}")
    _number(obj.get("mass"), f"{where}.mass", 0.0, 50.0)
    _number(obj.get("friction", 0.5), f"{where}.friction", 0.0, 5.0, strict_lo=False)
    _color(obj.get("color", [0.5, 0.5, 0.5]), f"{where}.color")
    _pose(obj.get("pose"), f"{where}.pose")


def load_scene(path: str | Path) -> dict[str, Any]:
    """A scene file, checked, its meshes inlined (``mesh_obj``). A 1.1 file's relative mesh paths
    are relative to its own folder; a 1.0 file's to ``scenes/``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        scene = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{path}: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    if isinstance(scene, dict) and isinstance(scene.get("objects"), list):
        base = SCENES_ROOT if scene.get("version") == "1.0" else path.resolve().parent
        for i, obj in enumerate(scene["objects"]):
            if isinstance(obj, dict) and obj.get("shape") == "mesh" and isinstance(obj.get("mesh"), str) \
                    and "mesh_obj" not in obj:
                obj["mesh_obj"] = _read_mesh(base / obj["mesh"], f"{path}: objects[{i}].mesh")
    return validate_scene(scene, str(path))


def _read_mesh(path: Path, where: str) -> str:
    try:
        return path.read_text()
    except OSError as exc:
        raise SceneError(f"{where}: cannot read {path} ({exc.strerror or exc})") from None


def perturb_scene(scene: dict[str, Any], seed: int) -> dict[str, Any]:
    """The start scene of a run with ``seed``: unchanged for 0; otherwise a copy in which every
    object is shifted in the table plane by at most ``PERTURB_SHIFT`` (uniform over the disc),
    turned about the vertical by at most ``PERTURB_YAW`` and its friction scaled by a factor in
    1 ± ``PERTURB_FRICTION``, all drawn from a hash of the seed and the scene's name. A draw that
    makes objects pass through each other (the scene would be refused) is drawn again from the
    same generator, at most ``PERTURB_DRAWS`` times: a valid first draw is what it always was."""
    if seed == 0:
        return scene
    from shared.seeding import scene_seed

    rng = np.random.default_rng(scene_seed(seed, scene["name"]))
    for _ in range(PERTURB_DRAWS):
        out = _perturbed(scene, rng)
        try:
            validate_scene(copy.deepcopy(out), scene["name"])
            return out
        except SceneError:
            continue
    return out   # refused where it is used, saying why


PERTURB_DRAWS = 20


def _perturbed(scene: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    out = copy.deepcopy(scene)
    for obj in out["objects"]:
        radius, heading = PERTURB_SHIFT * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
        yaw = rng.uniform(-PERTURB_YAW, PERTURB_YAW)
        scale = rng.uniform(1 - PERTURB_FRICTION, 1 + PERTURB_FRICTION)
        position = obj["pose"]["position"]
        obj["pose"]["position"] = [position[0] + radius * math.cos(heading), position[1] + radius * math.sin(heading),
                                   position[2]]
        obj["pose"]["quaternion"] = _turned(obj["pose"]["quaternion"], yaw)
        obj["friction"] = obj.get("friction", 0.5) * scale
    return out


def _turned(q: list[float], yaw: float) -> list[float]:
    """Quaternion (w, x, y, z) ``q`` turned by ``yaw`` about the world's vertical: q_z(yaw) * q."""
    c, s = math.cos(yaw / 2), math.sin(yaw / 2)
    w, x, y, z = q
    return [c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w]


def save_scene(scene: dict[str, Any], path: str | Path) -> None:
    validate_scene(scene, str(path))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(scene, indent=1) + "\n")


def object_extent(obj: dict[str, Any]) -> list[float]:
    """Full size (x, y, z) of an object's local bounding box."""
    if obj["shape"] == "box":
        return list(obj["size"])
    if obj["shape"] == "cylinder":
        return [2 * obj["radius"], 2 * obj["radius"], obj["height"]]
    import numpy as np  # only meshes need it

    from shared.meshes import read_obj

    vertices, _ = read_obj(mesh_path(obj))
    vertices = vertices * np.asarray(obj.get("scale", [1.0, 1.0, 1.0]))
    return list(map(float, vertices.max(axis=0) - vertices.min(axis=0)))


def table_top_height(scene: dict[str, Any]) -> float:
    table = scene["table"]
    return float(table["pose"]["position"][2] + table["height"])
