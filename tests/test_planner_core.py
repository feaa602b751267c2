"""The planner's pure core on synthetic worlds: a table plane, a few boxes of cloud, no simulator."""

import math

import numpy as np
import pytest

from services.planner import ik, motion
from services.planner.checker import ArmChecker
from services.planner.config import PlannerConfig
from services.planner.core import CODES, Line, plan_proposal, plan_ranked
from services.planner.stances import Stance, lead, parse, rotation
from services.planner.world import (
    Clearance,
    PlanningError,
    World,
    build_world,
    check_hull,
    check_plane,
    toward_the_robot,
)
from shared.robot import pr2
from shared.seeding import request_seed
from shared.settings import settings_from_mapping

TABLE_Z = 0.72
UP = np.array([0.0, 0.0, 1.0])
HULL = np.array([[0.4, -0.6, TABLE_Z], [1.2, -0.6, TABLE_Z], [1.2, 0.6, TABLE_Z], [0.4, 0.6, TABLE_Z]])
JOINTS = pr2.default_joint_positions()
DOWN = Stance(0.0, math.pi / 2)


def tool_rotation(direction, up, pitch):  # fingertips leading, pitched down
    return rotation(direction, up, Stance(0.0, pitch))


def box_cloud(centre, size, spacing=0.01) -> np.ndarray:
    axes = [np.arange(-s / 2, s / 2 + 1e-9, spacing) for s in size]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid + np.asarray(centre)


def world_of(cloud: np.ndarray | None = None, config: PlannerConfig | None = None) -> World:
    cloud = np.zeros((0, 3)) if cloud is None else cloud
    config = config or PlannerConfig()
    return World(UP, -TABLE_Z, check_hull(HULL, config.hull_margin), cloud, Clearance(cloud))


def test_settings_are_checked_and_stances_parse_in_order():
    config = PlannerConfig()
    stances = config.stance_list()
    assert stances[0] == DOWN and len(stances) == len(config.stances.split())
    assert parse("-90,40") == Stance(-math.pi / 2, math.radians(40))
    overridden = settings_from_mapping(PlannerConfig, {"max_attempts": 5, "stances": "0,90"}, "planner")
    assert overridden.stance_list() == [DOWN]
    with pytest.raises(ValueError, match="unknown planner settings"):
        settings_from_mapping(PlannerConfig, {"max_attempt": 5}, "planner")
    with pytest.raises(ValueError, match="out of range: check_budget"):
        PlannerConfig(check_budget=0)
    with pytest.raises(ValueError, match="stances"):
        PlannerConfig(stances="0,120")
    with pytest.raises(ValueError, match="must be str"):
        settings_from_mapping(PlannerConfig, {"stances": 5}, "planner")


def test_stances_hold_the_fingers_as_named_and_the_pre_push_pose_stands_just_behind():
    d = np.array([0.0, 1.0, 0.0])
    R = rotation(d, UP, DOWN)
    np.testing.assert_allclose(R[:, 0], -UP, atol=1e-12)           # fingers straight down
    np.testing.assert_allclose(R[:, 2], d, atol=1e-12)             # the thin side faces the push
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert lead(R, d) == pytest.approx(0.0125)                      # the fingers' half thickness
    side = rotation(d, UP, Stance(math.pi / 2, math.radians(40)))   # fingers to the left, their side sweeps
    assert side[:, 0] @ np.array([-1.0, 0.0, 0.0]) > 0.7
    line = Line.of(DOWN, np.array([0.5, 0.0, 0.75]), d, UP, 0.03, 0.2, PlannerConfig())
    np.testing.assert_allclose(line.pre, [0.5, -0.0225, 0.742])     # the front 1 cm short of the start, the
    np.testing.assert_allclose(line.end, [0.5, 0.1875, 0.742])      # fingertips 1.2 cm above the table; 0.2 m on
    lead_in = Line.of(Stance(0.0, math.radians(26)), np.array([0.5, 0.0, 0.75]), d, UP, 0.03, 0.2, PlannerConfig())
    assert lead_in.pre[2] == pytest.approx(0.75)                      # pitched: at the start's height ...
    low = Line.of(Stance(0.0, math.radians(26)), np.array([0.5, 0.0, 0.73]), d, UP, 0.01, 0.2, PlannerConfig())
    assert low.pre[2] > 0.73 and low.pre[2] - lead(low.R, -UP) == pytest.approx(0.72 + 0.012)  # ... unless too low


def test_the_clearance_is_the_exact_distance_to_the_nearest_point():
    cloud = box_cloud([0.7, 0.0, 0.8], [0.1, 0.1, 0.1])
    clearance = Clearance(cloud)
    queries = np.random.default_rng(0).uniform([0.5, -0.2, 0.7], [0.9, 0.2, 0.95], (500, 3))
    exact = np.linalg.norm(queries[:, None] - cloud[None], axis=2).min(axis=1)
    np.testing.assert_allclose(clearance(queries), np.minimum(exact, 0.12))
    assert len(clearance.near(np.array([0.7, 0.0, 0.8]), 0.011)) == 7   # the point and its 6 neighbours
    assert Clearance(np.zeros((0, 3)))(queries[:3]).min() > 0.1          # no cloud: free


def test_the_world_is_what_stands_on_the_table_less_the_arms():
    # a camera 1.5 m above the table looking straight down at a 10 cm cube
    w, h, f = 160, 120, 100.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = [0.7, 0.0, TABLE_Z + 1.5]
    depth = np.full((h, w), 1.5, np.float32)
    depth[50:70, 70:90] = 1.4  # the cube's top, 10 cm above the table
    world = build_world(depth, K, T, UP, -TABLE_Z, HULL, [], PlannerConfig())
    assert len(world.cloud) == (depth < 1.45)[::2, ::2].sum()
    assert np.allclose(world.cloud[:, 2], TABLE_Z + 0.1, atol=1e-6)
    # an arm capsule through the cube hides its points
    masked = build_world(depth, K, T, UP, -TABLE_Z, HULL, [(np.array([0.6, 0, 0.82]), np.array([0.8, 0, 0.82]), 0.15)],
                         PlannerConfig())
    assert len(masked.cloud) == 0
    with pytest.raises(PlanningError, match="does not point up"):
        build_world(depth, K, T, -UP, TABLE_Z, HULL, [], PlannerConfig())
    with pytest.raises(PlanningError, match="at least 3"):
        build_world(depth, K, T, UP, -TABLE_Z, HULL[:2], [], PlannerConfig())
    assert check_plane(2 * UP, -2 * TABLE_Z)[1] == pytest.approx(-TABLE_Z)


def test_the_seen_table_runs_back_to_the_robot():
    seen = check_hull(HULL, 0.0)                                   # x 0.4 .. 1.2: the camera's view
    table = toward_the_robot(seen, 0.0)
    world = World(UP, -TABLE_Z, table, np.zeros((0, 3)), Clearance(np.zeros((0, 3))))
    assert world.over_table(np.array([[0.2, 0.3], [0.02, -0.5]])).all()       # under the camera's view
    assert not world.over_table(np.array([[0.2, 0.7], [1.3, 0.0]])).any()     # beside it, beyond it
    x, y = table[:, 0], table[:, 1]
    assert 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1)) > 0          # still counter-clockwise


def test_a_push_moves_the_cloud_ahead_of_it_out_of_the_way_and_on():
    cube = box_cloud([0.75, 0.0, 0.76], [0.08, 0.08, 0.08])
    other = box_cloud([0.75, 0.3, 0.76], [0.08, 0.08, 0.08])
    beside = box_cloud([0.71, 0.05, 0.76], [0.03, 0.04, 0.08])                 # beside the gap behind the start
    world = world_of(np.vstack([cube, other, beside]))
    start, during, after, top = world.push_worlds(np.array([0.71, 0.0, 0.76]), np.array([1.0, 0.0, 0.0]),
                                                  0.2, 0.08, 0.01)
    assert len(during.cloud) == len(other) and top == pytest.approx(0.08, abs=1e-6)
    # at the start only what lies ahead of the fingers' front is left out: not the neighbour beside the gap
    assert len(start.cloud) == len(other) + (beside[:, 0] <= 0.705 + 1e-9).sum() > len(other)
    assert len(after.cloud) == len(cube) + len(other) + len(beside)
    assert after.cloud[:, 0].max() == pytest.approx(cube[:, 0].max() + 0.2)


def test_ik_solutions_put_the_tool_where_asked_within_the_limits():
    R = tool_rotation(np.array([1.0, 0.0, 0.0]), UP, 0.45)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.55, 0.15, 0.78]
    found = ik.sample("left", T, JOINTS["torso_lift_joint"], pr2.home_pose("left"), 12)
    assert len(found) > 0
    lower, upper, continuous = ik.limits("left")
    for q in found:
        np.testing.assert_allclose(pr2.tool_pose("left", q, JOINTS["torso_lift_joint"]), T, atol=1e-9)
        assert (((q >= lower) & (q <= upper)) | continuous).all()
        assert (np.abs(q - pr2.home_pose("left"))[continuous] <= math.pi + 1e-9).all()
    assert ik.nearest("left", T, JOINTS["torso_lift_joint"], found[0]) == pytest.approx(found[0])


def test_the_checker_names_what_a_configuration_hits():
    q_home = pr2.home_pose("left")
    checker = ArmChecker("left", world_of(), JOINTS, PlannerConfig())
    assert checker.problem(q_home) is None
    # fingers down at 1 cm above the table
    R = tool_rotation(np.array([1.0, 0.0, 0.0]), UP, 1.2)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.6, 0.2, TABLE_Z + 0.005]
    low = ik.sample("left", T, JOINTS["torso_lift_joint"], q_home, 12)
    assert len(low) and all(checker.problem(q).startswith("table: ") for q in low)
    # the same over no table (the hull far away) is free of the table
    beside = World(UP, -TABLE_Z, check_hull(HULL + [3.0, 0.0, 0.0], 0.0), np.zeros((0, 3)), Clearance(np.zeros((0, 3))))
    off_table = ArmChecker("left", beside, JOINTS, PlannerConfig())
    assert not any((off_table.problem(q) or "").startswith("table") for q in low)
    # a box of cloud around the fingertips: a collision for the reach, not for the push
    T[:3, 3] = [0.6, 0.2, TABLE_Z + 0.06]
    up_high = ik.sample("left", T, JOINTS["torso_lift_joint"], q_home, 12)
    cloud = box_cloud(T[:3, 3], [0.04, 0.04, 0.04], 0.005)
    touching = ArmChecker("left", world_of(cloud), JOINTS, PlannerConfig())
    free = [q for q in up_high if checker.problem(q) is None]
    assert free and all(touching.problem(q).startswith("cloud: ") for q in free)
    assert all(touching.problem(q, tool_in_cloud=False) is None for q in free)
    # the arm reaching into the torso
    assert (checker.problem(np.array([-0.6, 1.3, 1.8, -2.1, -1.1, 0.0, -2.6])) or "").startswith("self: ")


def test_timing_keeps_every_joint_within_its_speed():
    path = np.array([[0.0] * 7, [1.0, 0.5, 0, 0, 0, 0, 0], [1.0, 0.5, 0, 0, 0, 0, 0.01]])
    speeds = np.full(7, 0.5)
    times = motion.time_path(path, speeds, 0.05)
    assert times[0] == 0 and np.diff(times) == pytest.approx([2.0, 0.05])
    assert motion.time_path(path, speeds, 0.05, np.array([3.0, 0.0]))[1] == pytest.approx(3.0)


def test_lbkpiece1_finds_a_way_around_a_joint_space_obstacle():
    def valid(q):  # a wall in joints 0-1 with a gap only at high joint 1
        return not (abs(q[0]) < 0.2 and q[1] < 0.8)

    lower, upper = np.full(7, -1.5), np.full(7, 1.5)
    start, goal = np.array([-1.0] + [0.0] * 6), np.array([1.0] + [0.0] * 6)
    assert not motion.straight_path_free(start, goal, valid, 0.02)
    path, why = motion.plan_joint_path(start, goal, valid, lower, upper, 20000, 0.005, seed=3)
    assert path is not None, why
    again, _ = motion.plan_joint_path(start, goal, valid, lower, upper, 20000, 0.005, seed=3)
    np.testing.assert_array_equal(path, again)                          # the same seed, the same path
    none, why = motion.plan_joint_path(start, goal, valid, lower, upper, 50, 0.005, seed=3)
    assert none is None and "state checks" in why                        # the work is counted
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    step = 0.005 * float(np.linalg.norm(upper - lower))  # the states OMPL checks along each motion
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
        assert all(valid(a + (b - a) * k / n) for k in range(n + 1))


REACHABLE = (np.array([0.45, 0.12, TABLE_Z + 0.04]), np.array([1.0, 0.0, 0.0]), 0.15)


def test_a_reachable_push_gets_reach_push_and_retract():
    start, direction, length = REACHABLE
    plan, why = plan_proposal(start, direction, length, world_of(), JOINTS, PlannerConfig(), seed=0)
    assert plan is not None, why
    assert [p.name for p in plan.parts] == ["reach", "push", "retract"] and plan.stance == DOWN
    names = plan.joint_names
    reach, push, retract = plan.parts
    np.testing.assert_allclose(reach.positions[0], [JOINTS[n] for n in names])   # from the current state
    home = ik.unwrap(pr2.home_pose(plan.arm), retract.positions[-1], ik.limits(plan.arm)[2])
    np.testing.assert_allclose(retract.positions[-1], home, atol=1e-9)  # home (continuous joints: any turn)
    np.testing.assert_allclose(reach.positions[-1], push.positions[0])
    np.testing.assert_allclose(push.positions[-1], retract.positions[0])
    # the fingers come down into the gap behind the start, then run on the push line until
    # their front is the push's length past the start
    torso = JOINTS["torso_lift_joint"]
    tool = np.array([pr2.tool_pose(plan.arm, q, torso)[:3, 3] for q in push.positions])
    low = np.array([0.0, 0.0, TABLE_Z + 0.022 - start[2]])           # fingertips 1.2 cm above the table
    np.testing.assert_allclose(tool[0], start + low - 0.0225 * direction, atol=1e-6)
    np.testing.assert_allclose(tool[-1], start + low + (length - 0.0125) * direction, atol=1e-6)
    assert np.abs(tool[:, 1:] - (start + low)[1:]).max() < 1e-6
    approach = np.array([pr2.tool_pose(plan.arm, q, torso)[:3, 3] for q in reach.positions])
    above = np.linalg.norm(approach[:, :2] - tool[0, :2], axis=1) < 1e-6
    first = int(np.argmax(above))
    assert above[first:].all() and len(approach) - first >= 7          # straight down at the end of the reach
    assert approach[first, 2] == pytest.approx(tool[0, 2] + 0.06, abs=1e-6) and (np.diff(approach[first:, 2]) < 0).all()
    for part in plan.parts:
        speed = np.abs(np.diff(part.positions, axis=0)) / np.diff(part.times)[:, None]
        assert (speed <= ik.velocities(plan.arm) + 1e-9).all()
        lower, upper, continuous = ik.limits(plan.arm)
        assert (((part.positions >= lower - 1e-9) & (part.positions <= upper + 1e-9)) | continuous).all()


def test_ranked_planning_tries_positives_in_order_and_says_why_not():
    start, direction, length = REACHABLE
    starts = np.array([[1.7, 0.0, TABLE_Z + 0.04], start, start, [0.44, 0.0, TABLE_Z + 0.04]])
    directions = np.tile(direction, (4, 1))
    lengths = np.full(4, length)
    result = plan_ranked(starts, directions, lengths, np.array([0.9, 0.3, 0.6, 0.8]), world_of(), JOINTS)
    assert [a.index for a in result.attempts] == [0, 3, 2][: len(result.attempts)]
    assert result.attempts[0].code == "leaves_workspace" and "out of reach" in result.attempts[0].reason
    assert all(a.code in CODES for a in result.attempts if not a.ok) and result.attempts[-1].code == ""
    assert result.index in (3, 2) and result.attempts[-1].ok and result.plan is not None
    none = plan_ranked(starts, directions, lengths, np.array([0.1, 0.2, 0.3, 0.4]), world_of(), JOINTS)
    assert none.plan is None and none.attempts == [] and none.reason == "no positive proposal"
    far = plan_ranked(starts[:1], directions[:1], lengths[:1], np.ones(1), world_of(), JOINTS)
    assert far.plan is None and far.reason.startswith("none of the 1 positive")
    capped = plan_ranked(np.tile(starts[:1], (30, 1)), np.tile(direction, (30, 1)), np.full(30, length),
                         np.ones(30), world_of(), JOINTS, PlannerConfig(max_attempts=4))
    assert len(capped.attempts) == 4


def test_work_budgets_and_the_safety_stop_end_the_search_with_their_codes():
    start, direction, length = REACHABLE
    starts, directions = np.tile(start, (5, 1)), np.tile(direction, (5, 1))
    capped = plan_ranked(starts, directions, np.full(5, length), np.ones(5), world_of(), JOINTS,
                         PlannerConfig(check_budget=5, motion_checks=5))
    assert capped.plan is None and {a.code for a in capped.attempts} == {"effort_cap"}
    stopped = plan_ranked(starts, directions, np.full(5, length), np.ones(5), world_of(), JOINTS,
                          PlannerConfig(safety_time=1e-9))
    assert stopped.plan is None and stopped.safety_stop and stopped.reason.startswith("the safety time stop")


def test_a_gripper_inside_a_touching_neighbour_is_refused_as_an_object_collision():
    start, direction = np.array([0.5, 0.1, TABLE_Z + 0.04]), np.array([1.0, 0.0, 0.0])
    pushed = box_cloud([0.54, 0.1, TABLE_Z + 0.04], [0.08, 0.08, 0.08], 0.005)
    behind = box_cloud([0.46, 0.1, TABLE_Z + 0.04], [0.08, 0.2, 0.08], 0.005)   # touching it from behind
    plan, refusal = plan_proposal(start, direction, 0.15, world_of(np.vstack([pushed, behind])), JOINTS,
                                  PlannerConfig(), seed=0)
    assert plan is None and refusal.code == "object_collision", refusal
    spaced = box_cloud([0.42, 0.1, TABLE_Z + 0.04], [0.04, 0.2, 0.08], 0.005)    # 4 cm behind: room for the fingers
    plan, refusal = plan_proposal(start, direction, 0.15, world_of(np.vstack([pushed, spaced])), JOINTS,
                                  PlannerConfig(), seed=0)
    assert plan is not None, refusal


def test_fingers_push_above_a_lower_neighbour_that_fills_the_gap():
    start, direction = np.array([0.5, 0.1, TABLE_Z + 0.03]), np.array([1.0, 0.0, 0.0])
    tall = box_cloud([0.54, 0.1, TABLE_Z + 0.06], [0.08, 0.08, 0.12], 0.005)      # 12 cm tall
    flat = box_cloud([0.46, 0.1, TABLE_Z + 0.0175], [0.08, 0.2, 0.035], 0.005)    # a book behind, touching
    plan, refusal = plan_proposal(start, direction, 0.15, world_of(np.vstack([tall, flat])), JOINTS,
                                  PlannerConfig(), seed=0)
    assert plan is not None and plan.stance.pitch == pytest.approx(math.pi / 2), refusal
    tool = pr2.tool_pose(plan.arm, plan.parts[1].positions[0], JOINTS["torso_lift_joint"])[:3, 3]
    tip = tool[2] - 0.01 - TABLE_Z
    assert 0.035 < tip < 0.05                                   # over the book, under the tall box's top
    plan, refusal = plan_proposal(start, direction, 0.15, world_of(np.vstack([tall, flat])), JOINTS,
                                  PlannerConfig(min_contact=0.1), seed=0)   # too little of the box left
    assert plan is None or plan.stance.pitch < math.pi / 2 - 1e-6


def test_the_same_request_gives_the_same_plan_whatever_came_before():
    start, direction, length = np.array([0.55, -0.1, TABLE_Z + 0.04]), np.array([0.0, 1.0, 0.0]), 0.15
    blocker = box_cloud([0.55, 0.0, TABLE_Z + 0.15], [0.3, 0.05, 0.3])  # a wall the reach must go around
    world = world_of(blocker)
    first, why = plan_proposal(start, direction, length, world, JOINTS, PlannerConfig(), seed=7)
    plan_proposal(REACHABLE[0], REACHABLE[1], REACHABLE[2], world_of(), JOINTS, PlannerConfig(), seed=1)
    again, _ = plan_proposal(start, direction, length, world, JOINTS, PlannerConfig(), seed=7)
    assert first is not None and again is not None, why
    for a, b in zip(first.parts, again.parts):
        np.testing.assert_array_equal(a.positions, b.positions)
    assert request_seed(0, {"trial_id": "exp1/000", "push": 1}) == request_seed(0, {"trial_id": "exp1/000", "push": 1})
    assert request_seed(0, {"trial_id": "exp1/000", "push": 1}) != request_seed(0, {"trial_id": "exp1/000", "push": 2})
    assert request_seed(0, {"trial_id": "a", "push": 0, "seed": 1}) != request_seed(0, {"trial_id": "a", "push": 0})
    assert request_seed(0, None, b"frame") == request_seed(0, None, b"frame") != request_seed(0, None, b"other")


def test_a_push_ends_inside_the_workspace_or_is_cut_short_or_refused():
    from services.planner.core import workspace_length

    config = PlannerConfig(max_end_x=0.85)   # x <= 0.85, |y| <= 0.45
    def allowed(start, direction):
        return workspace_length(np.array(start), np.array(direction, dtype=float), 0.2, config)
    assert allowed([0.6, 0.0, 0.75], [1, 0, 0]) == pytest.approx(0.2)          # ends at 0.8: inside
    assert allowed([0.7, 0.0, 0.75], [1, 0, 0]) == pytest.approx(0.15)         # cut at x = 0.85
    assert allowed([0.7, 0.35, 0.75], [0, 1, 0]) == pytest.approx(0.10)        # cut at y = 0.45
    assert allowed([0.9, 0.0, 0.75], [-1, 0, 0]) == pytest.approx(0.2)         # back into reach: fine
    assert allowed([0.9, 0.0, 0.75], [0, 1, 0]) == 0.0                         # along, out of reach


def test_a_push_the_arm_cannot_finish_is_cut_short_where_its_reach_ends():
    start, direction = np.array([0.5, 0.12, TABLE_Z + 0.04]), np.array([1.0, 0.0, 0.0])
    plan, why = plan_proposal(start, direction, 0.6, world_of(), JOINTS, PlannerConfig(), seed=0)
    assert plan is not None, why
    # the workspace ends at x 0.90 (0.40 m of push); the arm's reach ends sooner
    assert PlannerConfig().min_push_length <= plan.length < 0.40
    push = plan.parts[1]
    tool = pr2.tool_pose(plan.arm, push.positions[-1], JOINTS["torso_lift_joint"])[:3, 3]
    front = tool + 0.0125 * direction                                # the fingers' front, fingers down,
    front[2] = start[2]                                              # and held low
    np.testing.assert_allclose(front, start + plan.length * direction, atol=0.011)
    assert np.linalg.norm(front - start) == pytest.approx(plan.length, abs=0.011)


def test_ik_that_jumps_at_one_point_of_the_line_ends_the_push_there(monkeypatch):
    """Halving towards a point where IK jumps however close one gets must stop (it once looped
    for ever, at two adjacent floats), with the push cut short before the point."""
    from services.planner import core

    real, calls = ik.nearest, []
    start, direction = np.array([0.5, 0.12, TABLE_Z + 0.04]), np.array([1.0, 0.0, 0.0])
    jump_x = 0.5 + 0.15

    def jumping(arm, T, torso, q):
        calls.append(1)
        assert len(calls) < 20_000, "the straight-line search does not end"
        found = real(arm, T, torso, q)
        if found is not None and T[0, 3] >= jump_x:
            found = found.copy()
            found[0] += 1.0
        return found

    monkeypatch.setattr(core.ik, "nearest", jumping)
    plan, why = plan_proposal(start, direction, 0.3, world_of(), JOINTS, PlannerConfig(), seed=0)
    assert plan is not None, why
    assert PlannerConfig().min_push_length <= plan.length <= jump_x - 0.5 + 0.0125 + 1e-3  # the front leads by 1.25 cm


def test_ties_go_to_the_longer_push_then_to_the_first():
    from services.planner.core import attempt_order

    scores = np.array([0.7, 0.7, 0.9, 0.7, 0.2])
    lengths = np.array([0.05, 0.2, 0.1, 0.2, 0.2])
    assert attempt_order(scores, 0.5, 10, lengths) == [2, 1, 3, 0]
    assert attempt_order(scores, 0.5, 10) == [2, 0, 1, 3]          # without lengths: by index, as before
    assert attempt_order(scores, 0.5, 2, lengths) == [2, 1]


def test_a_short_push_may_be_cut_to_its_share_of_its_length():
    from services.planner.core import shortest_push

    config = PlannerConfig()
    assert shortest_push(0.2, config) == config.min_push_length == 0.08   # the paper's push: as before, exactly
    assert shortest_push(0.05, config) == pytest.approx(0.02)
    assert shortest_push(0.4, config) == config.min_push_length
    start, direction = np.array([0.5, 0.12, TABLE_Z + 0.04]), np.array([1.0, 0.0, 0.0])
    plan, why = plan_proposal(start, direction, 0.05, world_of(), JOINTS, config, seed=0)
    assert plan is not None, why
    assert 0.02 <= plan.length <= 0.05 + 1e-9
