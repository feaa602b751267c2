"""simrobot's physics settles what a push leaves rocking: PhysX has neither rolling resistance nor
much loss in a rocking contact, which the objects' angular damping stands in for."""

import math

import numpy as np
import sapien

from services.simrobot.sim import Simulation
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
