"""The PR2 model as SAPIEN loads it, checked against pr2-ikfast (an independent solver built from
the PR2's own description) and against the camera's view."""

import numpy as np
import pr2_ikfast
import pytest

from services.simrobot.sim import Simulation
from shared.geometry import transform_points
from shared.robot import pr2


@pytest.fixture(scope="module")
def sim():
    return Simulation(render=False)


def _set(sim, q_by_name):
    q = sim.qpos()
    for name, value in q_by_name.items():
        q[sim.joint_names.index(name)] = value
    sim.robot.set_qpos(q)


class _Seeded:
    """Deterministic samples of ikfast's free joint (upper arm roll)."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def __call__(self):
        for _ in range(40):
            yield self.rng.uniform(-np.pi, np.pi)


@pytest.mark.parametrize("arm", pr2.ARMS)
def test_ikfast_solutions_reach_their_pose_in_the_loaded_model(sim, arm):
    rng = np.random.default_rng(7 if arm == "left" else 8)
    names = pr2.arm_joints(arm)
    torso = pr2.BODY_POSE["torso_lift_joint"]
    checked = 0
    for trial in range(12):
        # a pose in front of the robot, tool pointing forward and slightly down
        target_q = {n: float(rng.uniform(max(pr2.JOINT_LIMITS[n].lower, -2.5), min(pr2.JOINT_LIMITS[n].upper, 2.5)))
                    for n in names}
        _set(sim, target_q)
        T = sim.link_pose(pr2.tool_frame(arm))
        solutions = list(pr2_ikfast.sample_ik_solution(T[:3, 3].tolist(), T[:3, :3].tolist(), torso,
                                                       arm == "right", sampler=_Seeded(trial)))
        for sol in solutions[:6]:
            assert len(sol) == 7
            _set(sim, dict(zip(names, sol)))
            got = sim.link_pose(pr2.tool_frame(arm))
            assert np.linalg.norm(got[:3, 3] - T[:3, 3]) < 1e-3, (arm, trial, sol)
            assert np.abs(got[:3, :3] - T[:3, :3]).max() < 1e-3
            checked += 1
    assert checked >= 20


def test_joint_limits_follow_the_pr2_tables():
    assert pr2.JOINT_LIMITS["l_shoulder_pan_joint"].lower == -0.7146
    assert pr2.JOINT_LIMITS["r_shoulder_pan_joint"].upper == 0.7146
    assert pr2.JOINT_LIMITS["r_shoulder_pan_joint"].lower == -2.2854
    assert pr2.JOINT_LIMITS["l_forearm_roll_joint"].continuous
    for arm in pr2.ARMS:
        for name, q in zip(pr2.arm_joints(arm), pr2.home_pose(arm)):
            lim = pr2.JOINT_LIMITS[name]
            assert lim.continuous or lim.lower <= q <= lim.upper, name


def test_loaded_model_has_the_declared_joints_and_limits(sim):
    assert set(sim.joint_names) == set(pr2.BODY_JOINTS) | set(pr2.arm_joints("left")) | set(pr2.arm_joints("right"))
    for joint in sim.robot.active_joints:
        lim = pr2.JOINT_LIMITS[joint.name]
        lo, hi = joint.get_limits()[0]
        if not lim.continuous:
            assert lo == pytest.approx(lim.lower) and hi == pytest.approx(lim.upper)


def test_home_pose_keeps_both_arms_out_of_the_camera_view():
    sim = Simulation()  # with the camera
    _set(sim, pr2.default_joint_positions())
    T_cam = sim.camera_pose()
    K = sim.intrinsics()
    c = sim.camera_config
    for path, pose, shapes in sim.bodies():
        if not path.startswith("robot/") or "head" in path or "torso" in path or "base" in path:
            continue
        for shape in shapes:
            local = shape.local_pose
            half = getattr(shape, "half_size", None)
            ext = np.array(half) if half is not None else np.array([shape.half_length, shape.radius, shape.radius])
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * ext
            world = transform_points(pose.to_transformation_matrix() @ local.to_transformation_matrix(), corners)
            cam = transform_points(np.linalg.inv(T_cam), world)
            in_front = cam[:, 2] > 0.05
            uv = cam[in_front, :2] / cam[in_front, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
            inside = (uv[:, 0] >= 0) & (uv[:, 0] < c.width) & (uv[:, 1] >= 0) & (uv[:, 1] < c.height)
            assert not inside.any(), f"{path} is in view at home"


@pytest.mark.parametrize("arm", pr2.ARMS)
def test_forward_kinematics_matches_the_loaded_model(sim, arm):
    rng = np.random.default_rng(3)
    p = pr2.prefix(arm)
    links = {"shoulder": f"{p}_shoulder_lift_link", "elbow": f"{p}_elbow_flex_link",
             "wrist": f"{p}_wrist_flex_link", "tool": pr2.tool_frame(arm)}
    for _ in range(5):
        q = {n: float(rng.uniform(max(pr2.JOINT_LIMITS[n].lower, -3), min(pr2.JOINT_LIMITS[n].upper, 3)))
             for n in pr2.arm_joints(arm)}
        _set(sim, q)
        points = pr2.arm_keypoints(arm, q)
        for key, link in links.items():
            np.testing.assert_allclose(points[key], sim.link_pose(link)[:3, 3], atol=1e-5)
    _set(sim, pr2.default_joint_positions())


def test_a_continuous_joint_tracks_a_path_given_whole_turns_away():
    """PhysX wraps a continuous joint's position into (-2 pi, 2 pi); a path that starts whole turns
    from the reading (as unwrapped plans do) must still be tracked the short way, not spun."""
    sim = Simulation(render=False)
    names = pr2.arm_joints("right")
    home = pr2.home_pose("right")
    start = home.copy()
    start[6] = -2 * np.pi          # the wrist roll one turn back, as a plan unwrapped near it leaves it
    sim.track(names, np.array([0.0, 1.0]), np.stack([home, start]))
    goal = start.copy()
    goal[6] -= 1.0                  # on towards -7.28 rad
    goal[0] += 0.3
    done = sim.track(names, np.array([0.0, 1.5]), np.stack([start, goal]))
    assert done.ok and done.max_tracking_error < 0.2, done
    turns = (sim.qpos()[sim.arm_indices("right")] - goal + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(turns).max() < 0.05
