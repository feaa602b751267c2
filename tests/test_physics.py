"""simrobot's physics settles what a push leaves rocking: PhysX has neither rolling resistance nor
much loss in a rocking contact, which the objects' angular damping stands in for."""

import math
import threading
import time

import numpy as np
import sapien

import services.simrobot.sim as sim_module
from services.simrobot.sim import Simulation
from shared.robot import pr2
from shared.scene import SCENES_ROOT, load_scene, table_top_height


def test_a_bottle_nudged_onto_its_rim_comes_to_rest_standing():
    scene = load_scene(SCENES_ROOT / "exp4" / "007.json")
    bottle = next(o for o in scene["objects"] if o["name"] == "spray_bottle_7")  # 14 cm tall, 3 cm radius
    scene["objects"] = [dict(bottle, pose=dict(bottle["pose"], position=[0.6, 0.0, bottle["pose"]["position"][2]]))]
    sim = Simulation(with_robot=False, render=False)
    sim.load(scene)
    sim.settle(1.0)
    entity = sim.object_entities()[0]
    body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    tilt = 0.09  # rad, and the spin a push left one with (at 2 /s it rocked on and walked off the table)
    entity.set_pose(sapien.Pose(entity.pose.p + [0, 0, 0.002], [math.cos(tilt / 2), math.sin(tilt / 2), 0, 0]))
    body.wake_up()
    body.set_angular_velocity([-1.2, 2.4, -0.2])
    body.set_linear_velocity([0.17, 0.08, 0.0])
    assert sim.settle(10.0, min_time=0.5) < 6.0
    assert entity.pose.p[2] > table_top_height(scene) + 0.06  # still standing on the table
    assert np.linalg.norm(entity.pose.p[:2] - [0.6, 0.0]) < 0.05



def test_the_physics_loop_sleeps_every_few_ms_so_an_abort_thread_can_run(monkeypatch):
    """SAPIEN releases and retakes the GIL on each call, which starves a waiting thread (an
    abort was once answered only after the motion, seconds later): stepping sleeps, briefly,
    whenever YIELD_EVERY_S of wall time went by (here a clock that advances 2 ms per reading)."""
    sim = Simulation(render=False)
    clock, sleeps = [0.0], []
    monkeypatch.setattr(sim_module.time, "perf_counter", lambda: clock.__setitem__(0, clock[0] + 0.002) or clock[0])
    monkeypatch.setattr(sim_module.time, "sleep", sleeps.append)
    sim._yielded = 0.0
    sim.step(30)
    assert sim_module.YIELD_EVERY_S == 0.005 and len(sleeps) == 10 and all(0 < s <= 1e-3 for s in sleeps)


def test_an_abort_from_another_thread_ends_a_long_hold():
    sim = Simulation(render=False)
    names = pr2.arm_joints("left")
    q = sim.qpos()[sim.arm_indices("left")]
    abort = threading.Event()
    setter = threading.Thread(target=lambda: (time.sleep(0.05), abort.set()))
    setter.start()
    result = sim.track(names, np.array([0.0, 600.0]), np.stack([q, q]), abort)
    setter.join()
    assert not result.ok and result.error == "aborted" and sim.time < 600.0


def test_clearing_the_mesh_caches_changes_neither_motion_nor_image(monkeypatch):
    """simrobot clears SAPIEN's mesh caches after MESH_CACHE_LIMIT distinct meshes (procedural
    shapes grew it without bound); a mesh read and cooked again must move and look the same."""
    scene = load_scene(SCENES_ROOT / "cval4" / "000.json")   # procedural convex meshes, inlined
    sim = Simulation()
    sim.load(scene)
    sim.settle(1.0)
    before, image = sim.object_states(), sim.render().rgb

    cleared = []
    real_clear = sim_module.clear_mesh_caches
    monkeypatch.setattr(sim_module, "clear_mesh_caches", lambda: cleared.append(1) or real_clear())
    monkeypatch.setattr(sim_module, "MESH_CACHE_LIMIT", 1)
    sim.load(scene)   # a new world, and more than 1 mesh loaded: the caches go first
    sim.settle(1.0)
    assert cleared == [1]
    after = sim.object_states()
    for a, b in zip(before, after):
        assert np.array_equal(a["position"], b["position"]) and np.array_equal(a["quaternion"], b["quaternion"])
    assert np.array_equal(sim.render().rgb, image)
