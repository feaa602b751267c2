"""Perception on rendered scenes, scored against the simulator's ground truth (object ids per
pixel and object poses), which perception itself never sees."""

import numpy as np
import pytest

from services.perception.core import perceive
from services.simrobot.sim import Simulation
from shared.geometry import back_project, project
from shared.messages import ROBOT_LABEL
from shared.robot import pr2
from shared.scene import SCENES_ROOT, load_scene, table_top_height
from singulate.evaluation import covered_objects, object_surface, score_segments

SCENES = ["exp1/000", "exp1/001", "exp1/002", "exp4/000", "exp4/001", "exp4/002"]


@pytest.fixture(scope="module")
def sim():
    return Simulation()


def _perceive(sim, frame):
    joints = dict(zip(frame.joint_names, frame.joint_positions.tolist()))
    return perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera, robot=pr2.arm_capsules(joints))


@pytest.fixture(scope="module")
def results(sim):
    out = {}
    for name in SCENES:
        scene = load_scene(SCENES_ROOT / f"{name}.json")
        sim.load(scene)
        sim.settle(3.0)
        frame = sim.render()
        surfaces = {s["spec"]["name"]: object_surface(s["spec"], s["position"], s["quaternion"])
                    for s in sim.object_states()}
        out[name] = (scene, frame, surfaces, _perceive(sim, frame))
    return out


def test_segments_are_pure_and_objects_not_shattered(results):
    scores = [score_segments(r.segments, frame.labels) for _, frame, _, r in results.values()]
    assert np.mean([s.purity for s in scores]) >= 0.9, scores
    assert np.mean([s.segments_per_object for s in scores]) <= 6, scores
    assert sum(s.merged for s in scores) == 0, scores


MIN_VISIBLE_PIXELS = 200  # about 2.5 x 2.5 cm at 1 m; less is a sliver behind other objects
MIN_VISIBLE_HEIGHT = 0.02  # m above the table: lower parts are out of the tool's reach (it pushes at 3 cm)


def _visible(frame, table, surfaces) -> set[str]:
    """The objects with enough pixels standing high enough above the table to be pushed."""
    raised = table.height(np.nan_to_num(back_project(frame.depth, frame.K, frame.T_base_camera))) > MIN_VISIBLE_HEIGHT
    return {n for i, n in enumerate(surfaces, start=1) if ((frame.labels == i) & raised).sum() >= MIN_VISIBLE_PIXELS}


def test_every_object_gets_a_proposal_on_its_surface(results):
    hidden = 0
    for name, (_, frame, surfaces, r) in results.items():
        visible = _visible(frame, r.table, surfaces)
        hidden += len(surfaces) - len(visible)
        distance = covered_objects(r.proposals.start, {n: s for n, s in surfaces.items() if n in visible})
        missed = {k: round(d * 100, 1) for k, d in distance.items() if d > 0.015}
        assert not missed, f"{name}: objects without a proposal within 1.5 cm (cm): {missed}"
    assert hidden <= 3  # the test scenes really are scored on (nearly) all their objects


def test_proposals_stay_on_the_table_and_match_their_pixels(results):
    for name, (scene, frame, _, r) in results.items():
        p = r.proposals
        assert 0 < len(p) <= 200, name
        table = scene["table"]
        cx, cy = table["pose"]["position"][:2]
        sx, sy = table["size"]
        end = p.start + p.length[:, None] * p.direction
        assert r.table.contains_xy(end[:, :2]).all(), name
        # and on the real table, not just inside the estimated hull
        assert (np.abs(end[:, 0] - cx) <= sx / 2).all() and (np.abs(end[:, 1] - cy) <= sy / 2).all(), name
        assert (p.start[:, 2] >= table_top_height(scene) + 0.005).all(), name
        uv, _ = project(p.start, frame.K, frame.T_base_camera)
        assert np.abs(uv - p.pixel).max() <= 1.0, name
        assert abs(r.table.offset + table_top_height(scene)) < 0.005 and r.table.normal[2] > 0.999, name


def test_an_arm_in_view_gets_no_segment_and_no_proposal(sim):
    sim.load(load_scene(SCENES_ROOT / "exp4" / "000.json"))
    sim.settle(2.0)
    q = sim.qpos()
    reach = {"r_shoulder_pan_joint": 0.25, "r_shoulder_lift_joint": 0.05, "r_elbow_flex_joint": -0.15,
             "r_wrist_flex_joint": -0.1}  # the right arm stretched out over the pile
    for joint, value in reach.items():
        q[sim.joint_names.index(joint)] = value
    sim.robot.set_qpos(q)  # only for this picture: no physics step runs
    frame = sim.render()
    robot = frame.labels == ROBOT_LABEL
    assert robot.sum() > 10_000  # the arm really is in view
    r = _perceive(sim, frame)
    assert not (r.segments[robot] > 0).any()
    p = r.proposals
    assert len(p) > 0 and not robot[p.pixel[:, 1], p.pixel[:, 0]].any()
    # and without the arm's joint positions the same frame does give segments on it
    blind = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera)
    assert (blind.segments[robot] > 0).sum() > 1000


def test_depth_noise_of_a_real_sensor_does_not_merge_objects(results):
    """Kinect-v2-like noise (1.5 mm at 1 m, growing with range squared) on the same frames."""
    rng = np.random.default_rng(0)
    scores = []
    for name, (_, frame, surfaces, _) in results.items():
        depth = frame.depth.copy()
        valid = depth > 0
        depth[valid] += (rng.normal(0.0, 0.0015, valid.sum()) * depth[valid] ** 2).astype(np.float32)
        r = perceive(frame.rgb, depth, frame.K, frame.T_base_camera)
        scores.append(score_segments(r.segments, frame.labels))
        visible = _visible(frame, r.table, surfaces)
        distance = covered_objects(r.proposals.start, {n: s for n, s in surfaces.items() if n in visible})
        assert max(distance.values()) <= 0.015, (name, distance)
    assert np.mean([s.purity for s in scores]) >= 0.9 and sum(s.merged for s in scores) == 0, scores
    assert np.mean([s.segments_per_object for s in scores]) <= 6, scores
