"""The counterfactual labeller (privileged/): a push whose label is known by construction, a
restored state that repeats, and the oracle's scores."""

import json

import numpy as np
import pytest

from privileged.counterfactual import Counterfactual, Proposal, targets
from privileged.oracle import oracle_score
from services.simrobot.sim import Simulation
from shared.scene import SCENES_ROOT, table_top_height


def _pile() -> dict:
    """Two boxes touching (y = 0 and 0.06) and a third touching the second (y = 0.12): a row."""
    base = json.loads((SCENES_ROOT / "exp1" / "000.json").read_text())
    top = base["table"]["height"]
    boxes = [{"name": f"box_{i}", "shape": "box", "size": [0.06, 0.0599, 0.08], "mass": 0.3, "color": [0.8, 0.2, 0.2],
              "pose": {"position": [0.55, 0.06 * i, top + 0.04], "quaternion": [1, 0, 0, 0]}} for i in range(3)]
    return dict(base, name="labeller/row", objects=boxes)


def _settled(scene: dict) -> tuple[dict, bytes, float]:
    """The scene, its packed physics state once settled, and its table top's height."""
    sim = Simulation(render=False)
    sim.load(scene)
    sim.settle(2.0)
    return scene, sim.scene.physx_system.pack(), table_top_height(scene)


@pytest.fixture(scope="module")
def frame():
    return _settled(_pile())


def test_the_end_box_pushed_out_of_the_row_is_positive(frame):
    scene, physx, top = frame
    cf = Counterfactual(scene)
    away = Proposal(np.array([0.52, 0.12, top + 0.03]), np.array([1.0, 0.0, 0.0]), 0.2, 3)   # box_2, out of the row
    result = cf.label(physx, away, target=2)
    assert result["label"], result
    assert result["distance_after"] >= 0.03 and not result["others_moved"] and not result["off_table"]
    assert result["singulated_after"] == result["singulated_before"] + 1
    quick = cf.label(physx, away, target=2, later=False)   # as a data set labels: no settling after the label
    assert "off_table_later" not in quick and quick == {k: v for k, v in result.items() if k != "off_table_later"}


def test_the_first_box_pushed_along_the_row_is_negative(frame):
    scene, physx, top = frame
    cf = Counterfactual(scene)
    into = Proposal(np.array([0.55, -0.03, top + 0.03]), np.array([0.0, 1.0, 0.0]), 0.2, 1)   # box_0 into box_1
    result = cf.label(physx, into, target=0)
    assert not result["label"] and "one_object_moved" in result["failed"] and "box_1" in result["others_moved"]


def test_a_restored_state_pushes_the_same_way_again(frame):
    scene, physx, top = frame
    cf = Counterfactual(scene)
    away = Proposal(np.array([0.52, 0.12, top + 0.03]), np.array([1.0, 0.0, 0.0]), 0.2, 3)
    first = cf.push(physx, away)[1]
    cf.push(physx, Proposal(np.array([0.52, 0.0, top + 0.03]), np.array([1.0, 0.0, 0.0]), 0.2, 1))
    again = cf.push(physx, away)[1]
    assert all(np.array_equal(a["position"], b["position"]) for a, b in zip(first, again))


def _stack() -> dict:
    """A sponge lying on a wider slab: the slab reaches 4 cm past the sponge on the robot's side."""
    base = json.loads((SCENES_ROOT / "exp1" / "000.json").read_text())
    top = base["table"]["height"]
    slab = {"name": "slab", "shape": "box", "size": [0.16, 0.16, 0.03], "mass": 0.3, "color": [0.2, 0.2, 0.8],
            "pose": {"position": [0.58, 0.0, top + 0.015], "quaternion": [1, 0, 0, 0]}}
    sponge = {"name": "sponge", "shape": "box", "size": [0.08, 0.08, 0.045], "mass": 0.05, "color": [0.9, 0.8, 0.2],
              "pose": {"position": [0.60, 0.0, top + 0.03 + 0.0225], "quaternion": [1, 0, 0, 0]}}
    return dict(base, name="labeller/stack", objects=[slab, sponge])


@pytest.fixture(scope="module")
def stack_frame():
    return _settled(_stack())


def test_the_top_of_a_stack_is_pushed_off_the_object_under_it(stack_frame):
    """The push starts over the slab: the fingers go above it, as the planner puts them, and move
    the sponge alone (at the table's height they would push the slab and the sponge together)."""
    scene, physx, top = stack_frame
    cf = Counterfactual(scene)
    push = Proposal(np.array([0.555, 0.0, top + 0.05]), np.array([1.0, 0.0, 0.0]), 0.2, 2)
    before, after = cf.push(physx, push)
    moved = [float(np.linalg.norm(a["position"] - b["position"])) for a, b in zip(before, after)]
    assert moved[0] < 0.01 and moved[1] > 0.1, moved                 # the slab stays, the sponge goes
    result = cf.label(physx, push, target=1, later=False)
    assert result["label"] and not result["others_moved"], result    # off the slab, 3 cm clear of it


def test_simrobots_state_fits_the_robot_free_copy(frame):
    """PhysX packs the rigid bodies before the robot's articulation: the copy restores them."""
    scene, _, _ = frame
    sim = Simulation(render=False)
    sim.load(scene)
    sim.step(30)   # still moving
    restored = Counterfactual(scene).restore(sim.scene.physx_system.pack())
    assert all(np.array_equal(a["position"], s["position"]) for a, s in zip(restored, sim.object_states()))


def test_targets_are_the_objects_under_each_segment():
    segments = np.array([[1, 1, 2], [1, 3, 2]])
    labels = np.array([[1, 1, 0], [1, -1, 0]])   # segment 2 on no object, 3 on the robot
    p = [Proposal(np.zeros(3), np.array([1.0, 0, 0]), 0.2, s) for s in (1, 2, 3)]
    assert targets(p, segments, labels) == [0, None, None]


def test_the_oracle_ranks_what_ends_the_trial_first_and_stops_only_when_every_push_harms():
    def score(**outcome):
        return oracle_score({"singulated_before": 1, "singulated_after": 1, "off_table": [], "clearance_before": 0.01,
                             "clearance_after": 0.01} | outcome, n_objects=4)

    finishes = score(singulated_after=4)
    gains_two = score(singulated_after=3)
    singulates = score(label=True, singulated_after=2)
    opens = score(clearance_after=0.03)
    harmless = score(clearance_after=0.0105)
    breaks = score(singulated_after=0)
    closes = score(clearance_after=0.005)
    drops = score(singulated_after=4, off_table=["a"])
    assert finishes == 1.0 and 1.0 > gains_two > singulates > opens > harmless == 0.5
    assert 0.5 > closes > breaks > drops >= 0.0


def test_the_old_table_height_path_pushes_the_stack_together(stack_frame):
    """Kept for measurement: fingers at the table's height push the slab, and the sponge on it."""
    scene, physx, top = stack_frame
    push = Proposal(np.array([0.555, 0.0, top + 0.05]), np.array([1.0, 0.0, 0.0]), 0.2, 2)
    result = Counterfactual(scene, path="table-height").label(physx, push, target=1, later=False)
    assert not result["label"] and result["others_moved"] == ["slab"], result
    with pytest.raises(ValueError, match="unknown counterfactual tool path"):
        Counterfactual(scene, path="teleport")


def test_a_push_whose_gripper_would_stand_inside_a_neighbour_is_blocked(frame):
    """box_1 pushed out of the middle of the row toward +y: the gripper would stand inside box_0,
    which touches it; box_2 pushed out of the row from its free side is not blocked."""
    scene, physx, top = frame
    cf = Counterfactual(scene)
    inside = Proposal(np.array([0.55, 0.03, top + 0.03]), np.array([0.0, 1.0, 0.0]), 0.2, 2)
    result = cf.label(physx, inside, target=1)
    assert result["blocked"] == ["box_0"], result
    assert oracle_score(result, 3) == 0.4
    free = cf.label(physx, Proposal(np.array([0.52, 0.12, top + 0.03]), np.array([1.0, 0.0, 0.0]), 0.2, 3), target=2)
    assert free["blocked"] == [] and oracle_score(free, 3) > 0.5


def test_the_palm_grazing_a_tall_objects_edge_does_not_block_its_push():
    """A lone 20 cm box pushed low from its free side: the fingers come down 1 cm behind it and
    are free; the palm, wider and above them, overlaps its upper edge, as the robot's does (the
    planner plans such pushes), so only the fingers' way down counts."""
    base = json.loads((SCENES_ROOT / "exp1" / "000.json").read_text())
    top = base["table"]["height"]
    tall = {"name": "tall_0", "shape": "box", "size": [0.06, 0.06, 0.2], "mass": 0.3, "color": [0.2, 0.6, 0.2],
            "pose": {"position": [0.6, 0.0, top + 0.1], "quaternion": [1, 0, 0, 0]}}
    scene, physx, top = _settled(dict(base, name="labeller/tall", objects=[tall]))
    push = Proposal(np.array([0.57, 0.0, top + 0.03]), np.array([1.0, 0.0, 0.0]), 0.1, 1)
    assert Counterfactual(scene).label(physx, push, target=0, later=False)["blocked"] == []
    whole_gripper = Counterfactual(scene, blocking=("palm", "fingers"))
    assert whole_gripper.label(physx, push, target=0, later=False)["blocked"] == ["tall_0"]


def test_an_object_whose_pose_physx_lost_counts_as_off_the_table():
    """A non-finite pose from PhysX (a hard push into a tight pile) is put below the table, so
    the push reads as one that threw the object off, and the labeller's distances stay finite."""
    from types import SimpleNamespace

    from privileged.counterfactual import Counterfactual

    states = [{"spec": {"name": "a"}, "position": [0.5, 0.0, 0.8], "quaternion": [1.0, 0, 0, 0]},
              {"spec": {"name": "b"}, "position": [np.nan, 0.0, 0.8], "quaternion": [1.0, 0, 0, 0]}]
    cf = object.__new__(Counterfactual)
    cf.sim, cf.table_top = SimpleNamespace(object_states=lambda: states), 0.75
    objects = cf.objects()
    assert all(np.isfinite(o["position"]).all() for o in objects)
    assert cf.fallen(objects) == ["b"]
