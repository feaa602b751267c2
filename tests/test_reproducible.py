"""Runs that repeat: one seeding rule, scenes that move the same way whatever was loaded
before, self-contained scene documents, and the seeded perturbation of a start scene."""

import json
import math

import numpy as np
import pytest

from services.simrobot.sim import Simulation
from shared.scene import (
    PERTURB_FRICTION,
    PERTURB_SHIFT,
    PERTURB_YAW,
    SCENES_ROOT,
    SceneError,
    load_scene,
    mesh_path,
    perturb_scene,
    validate_scene,
)
from shared.seeding import frame_seed, request_seed


def test_the_seed_of_a_request_is_its_runs_seed_and_its_place_in_the_run():
    context = {"trial_id": "exp1/003", "push": 2, "seed": 0, "step": 41}
    assert request_seed(0, context) == request_seed(0, context | {"step": 7})   # the timeline is not a choice
    assert request_seed(0, context) != request_seed(0, context | {"seed": 1})
    assert request_seed(0, context) != request_seed(0, context | {"push": 3})
    assert request_seed(0, context, None, "perception") != request_seed(0, context)
    depth = np.zeros((4, 4), np.float32)
    assert frame_seed(0, None, depth, {"a": 0.0}) == frame_seed(0, None, depth.copy(), {"a": 0.0})
    assert frame_seed(0, None, depth, {"a": 0.0}) != frame_seed(0, None, depth + 1, {"a": 0.0})


def _settled(sim: Simulation, scene: dict) -> np.ndarray:
    sim.load(scene)
    sim.settle(1.0)
    return np.concatenate([np.r_[s["position"], s["quaternion"]] for s in sim.object_states()])


def test_a_scene_moves_the_same_way_whatever_was_loaded_before():
    sim = Simulation(render=False)
    a, b = (load_scene(SCENES_ROOT / name) for name in ("exp4/002.json", "exp1/001.json"))
    first = _settled(sim, a)
    _settled(sim, b)
    sim.step(240)
    assert np.array_equal(_settled(sim, a), first)


def test_a_motion_moves_the_same_way_whatever_the_clock_reads():
    """The tracking loop counts its steps: a clock that has run long (later trials) gives the
    same drive targets as a fresh one."""
    from shared.robot import pr2

    sim = Simulation(render=False)
    names = pr2.arm_joints("right")
    scene = load_scene(SCENES_ROOT / "exp1" / "001.json")
    runs = []
    for clock in (0.0, 12345.678):
        sim.load(scene)
        sim.time = clock
        home = sim.qpos()[sim.arm_indices("right")]
        away = home.copy()
        away[0] -= 0.2
        assert sim.track(names, np.array([0.0, 0.7, 1.4]), np.stack([home, away, home])).ok
        runs.append(sim.qpos())
    assert np.array_equal(runs[0], runs[1])


def test_a_set_kept_anywhere_finds_the_meshes_beside_its_files(tmp_path):
    scene = json.loads((SCENES_ROOT / "exp1" / "001.json").read_text())
    scene["version"] = "1.1"
    wedge = next(o for o in scene["objects"] if o["shape"] == "mesh")
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "wedge.obj").write_text((SCENES_ROOT / wedge["mesh"]).read_text())
    wedge["mesh"] = "parts/wedge.obj"
    (tmp_path / "mine.json").write_text(json.dumps(scene))
    loaded = load_scene(tmp_path / "mine.json")
    obj = next(o for o in loaded["objects"] if o["shape"] == "mesh")
    assert obj["mesh"] == "parts/wedge.obj"                     # ground truth names it as the file does
    assert obj["mesh_obj"] == (tmp_path / "parts" / "wedge.obj").read_text()
    (tmp_path / "parts" / "wedge.obj").unlink()                 # the loaded document needs the file no more
    wire = json.loads(json.dumps(loaded))
    assert validate_scene(wire)["objects"] and mesh_path(obj).read_text() == obj["mesh_obj"]


def test_a_missing_or_bad_mesh_is_named(tmp_path):
    scene = json.loads((SCENES_ROOT / "exp1" / "001.json").read_text())
    scene["version"] = "1.1"
    (tmp_path / "mine.json").write_text(json.dumps(scene))
    with pytest.raises(SceneError, match=r"mine.json: objects\[1\].mesh: cannot read .*meshes/test_wedge.obj"):
        load_scene(tmp_path / "mine.json")
    scene["objects"][1]["mesh_obj"] = "v 0 0 0\n"
    with pytest.raises(SceneError, match=r"objects\[1\] \(\w+\).mesh_obj: an OBJ mesh needs"):
        validate_scene(scene)


def test_seed_0_keeps_the_scene_and_another_perturbs_it_a_little_and_repeatably():
    scene = load_scene(SCENES_ROOT / "exp1" / "001.json")
    assert perturb_scene(scene, 0) is scene
    one, again, two = perturb_scene(scene, 1), perturb_scene(scene, 1), perturb_scene(scene, 2)
    assert one == again and one != two and load_scene(SCENES_ROOT / "exp1" / "001.json") == scene
    for before, after in zip(scene["objects"], one["objects"]):
        shift = np.subtract(after["pose"]["position"], before["pose"]["position"])
        assert shift[2] == 0 and 0 < np.linalg.norm(shift) <= PERTURB_SHIFT
        q0, q1 = np.array(before["pose"]["quaternion"]), np.array(after["pose"]["quaternion"])
        turn = 2 * math.acos(min(1.0, abs(float(q0 @ q1)) / float(q0 @ q0)))
        assert 0 < turn <= PERTURB_YAW + 1e-6 and abs(np.linalg.norm(q1) - np.linalg.norm(q0)) < 1e-12
        ratio = after["friction"] / before.get("friction", 0.5)
        assert abs(ratio - 1) <= PERTURB_FRICTION
    validate_scene(one)


def test_a_perturbation_that_would_make_objects_overlap_is_drawn_again():
    scene = load_scene(SCENES_ROOT / "exp2" / "009.json")   # seed 1's first draw overlaps two objects by 0.6 cm
    from shared.scene import _perturbed
    from shared.seeding import scene_seed

    first = _perturbed(scene, np.random.default_rng(scene_seed(1, scene["name"])))
    with pytest.raises(SceneError, match="overlap"):
        validate_scene(first)
    again = perturb_scene(scene, 1)
    assert again != first and again == perturb_scene(scene, 1)
    validate_scene(again)
