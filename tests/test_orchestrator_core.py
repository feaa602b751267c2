"""The orchestrator's rules without services: the budget, the referee's check, and every way a
trial ends, run through ports that stand in for the services."""

import math

import numpy as np
import pytest

from services.orchestrator.trial import Observation, PortError, TrialSpec, reason_summary, run_trial
from shared.geometry import yaw_quat
from shared.singulation import check_singulation, pairwise_distances, push_budget

TABLE_TOP = 0.72


@pytest.mark.parametrize("n, budget", [(4, 6), (6, 8), (8, 11)])
def test_push_budget_is_floor_of_1_3_n_plus_1(n, budget):
    assert push_budget(n) == budget


def _box(name, size=(0.1, 0.06, 0.04)):
    return {"name": name, "shape": "box", "size": list(size), "mass": 0.2,
            "pose": {"position": [0.6, 0.0, TABLE_TOP + size[2] / 2], "quaternion": [1, 0, 0, 0]}}


def _at(name, x, y, yaw=0.0, z=TABLE_TOP + 0.02):
    return {"name": name, "position": np.array([x, y, z]), "quaternion": np.array(yaw_quat(yaw))}


SPECS = {"a": _box("a"), "b": _box("b")}


@pytest.mark.parametrize("gap, success", [(0.029, False), (0.031, True)])
def test_success_needs_3_cm_between_surfaces(gap, success):
    check = check_singulation([_at("a", 0.6, 0.0), _at("b", 0.6 + 0.1 + gap, 0.0)], SPECS, TABLE_TOP)
    assert check.min_distance == pytest.approx(gap, abs=1e-6)
    assert check.success is success and check.closest == ("a", "b")


def test_surface_distance_of_turned_boxes_and_cylinders():
    # b turned 90 degrees: its 6 cm side faces a, so the gap is 0.05 + 0.03 + 0.02 from centre to centre
    check = check_singulation([_at("a", 0.6, 0.0), _at("b", 0.6 + 0.05 + 0.03 + 0.02, 0.0, yaw=math.pi / 2)],
                              SPECS, TABLE_TOP)
    assert check.min_distance == pytest.approx(0.02, abs=1e-6) and not check.success
    specs = {"c": {"name": "c", "shape": "cylinder", "radius": 0.04, "height": 0.1},
             "d": {"name": "d", "shape": "cylinder", "radius": 0.03, "height": 0.1}}
    dist = pairwise_distances([_at("c", 0.6, 0.0), _at("d", 0.6, 0.1)], specs)
    assert dist[0, 1] == pytest.approx(0.03, abs=2e-4)   # inscribed 64-gons understate the radius a little


def test_an_object_off_the_table_is_no_success():
    check = check_singulation([_at("a", 0.6, 0.0), _at("b", 1.5, 0.0, z=0.05)], SPECS, TABLE_TOP)
    assert check.min_distance > 0.5 and check.off_table == ("b",) and not check.success


class FakePorts:
    """Stands in for the services: each push moves object b 2 cm away from a (or as told)."""

    def __init__(self, gap=0.0, step=0.02, scores=(0.9, 0.2), plannable=(0, 1), fail_at=None, seen=None):
        self.gap, self.step, self.scores, self.seen = gap, step, np.array(scores), seen   # seen: perception's error
        self.plannable, self.fail_at = set(plannable), fail_at
        self.pushes, self.plan_requests, self.rank_contexts, self.events = 0, [], [], []
        self.plan_thresholds = []

    def _observation(self):
        m = len(self.scores)
        proposals = {"pixel": np.zeros((m, 2), np.int32), "angle": np.zeros(m), "start": np.zeros((m, 3)),
                     "direction": np.tile([0.0, 1.0, 0.0], (m, 1)), "length": np.full(m, 0.1),
                     "segment": np.arange(1, m + 1, dtype=np.int32)}
        frame_id = f"f{self.pushes}"
        body = {"frame_id": frame_id, "proposals": proposals}
        if self.seen is not None:   # the gap between a and b as perception sees it
            body["separation"] = {"gaps": np.array([self.gap + self.seen])}
        return Observation({"frame_id": frame_id}, body, {"perception": 0.01})

    def reset(self, scene, context):
        return self._observation()

    def rank(self, observation, trial):
        self.rank_contexts.append(trial)
        return self.scores.copy(), {"ranking": 0.001}

    def plan(self, observation, scores, threshold=None):
        self.plan_requests.append(scores.copy())
        self.plan_thresholds.append(threshold)
        order = [int(i) for i in np.argsort(-scores) if scores[i] >= (0.5 if threshold is None else threshold)]
        tried = order[:1]  # one proposal per request, to exercise the re-requests
        ok = [i for i in tried if i in self.plannable]
        attempts = [{"proposal": i, "score": float(scores[i]), "ok": i in ok, "elapsed": 0.0,
                     "reason": "" if i in ok else "in collision"}
                    for i in tried]
        if ok:
            return {"ok": True, "proposal": ok[0], "attempts": attempts,
                    "trajectory": {"arm": "left", "joint_names": [], "parts": []}, "elapsed": 0.0}, {"planning": 0.1}
        return {"ok": False, "attempts": attempts, "reason": "in collision", "elapsed": 0.0}, {"planning": 0.1}

    def execute(self, trajectory, context):
        if self.fail_at == self.pushes + 1:
            raise PortError("execute: no reply")
        self.pushes += 1
        self.gap += self.step
        return {"ok": True}, self._observation(), {"execution": 1.0}

    def ground_truth(self):
        return [_at("a", 0.6, 0.0), _at("b", 0.6, 0.06 + self.gap)], {"referee": 0.0}

    def progress(self, event):
        self.events.append(event)


SCENE = {"name": "pair", "table": {"size": [0.8, 1.2], "height": TABLE_TOP, "pose": {"position": [0.8, 0, 0],
                                                                                    "quaternion": [1, 0, 0, 0]}},
         "objects": [_box("a"), _box("b")]}


def test_referee_ends_the_trial_at_the_first_success():
    ports = FakePorts(step=0.02)
    record = run_trial(ports, TrialSpec("t1", SCENE))
    assert record["budget"] == 3 and record["termination"] == "success" and record["success"]
    assert record["pushes"] == 2 and record["success_after_push"] == [False, True]
    assert record["min_distance_after_push"] == pytest.approx([0.02, 0.04])
    assert record["stopping_rule"] == "referee" and set(record["final_poses"]) == {"a", "b"}
    # the ranker hears which push it is and what was pushed last
    assert ports.rank_contexts[1]["push"] == 1 and ports.rank_contexts[1]["previous"] == {"frame_id": "f0",
                                                                                         "proposal": 0}
    assert [e["event"] for e in ports.events] == ["reset", "pushed", "pushed", "ended"]


def test_without_the_referee_the_robot_pushes_until_its_budget():
    record = run_trial(FakePorts(step=0.02), TrialSpec("t2", SCENE, referee_stop=False))
    assert record["termination"] == "budget" and record["pushes"] == 3 and record["success"]
    assert record["stopping_rule"] == "robot" and record["success_after_push"] == [False, True, True]


def test_budget_ends_an_unsuccessful_trial():
    record = run_trial(FakePorts(step=0.001), TrialSpec("t3", SCENE))
    assert record["termination"] == "budget" and record["pushes"] == 3 and not record["success"]


def test_robot_stops_when_no_proposal_is_positive():
    record = run_trial(FakePorts(scores=(0.3, 0.0, 0.1)), TrialSpec("t4", SCENE))
    assert record["termination"] == "no_positive_proposal" and record["pushes"] == 0
    assert record["reason"] == "best score 0.300 of 3 proposals below the threshold 0.500; 1 scored 0"


def test_every_positive_proposal_is_tried_before_no_plan():
    ports = FakePorts(scores=(0.9, 0.8, 0.7, 0.1), plannable=(2,))
    record = run_trial(ports, TrialSpec("t5", SCENE, max_pushes=1))
    assert record["after_push"][0]["proposal"] == 2 and record["after_push"][0]["plan_attempts"] == 3
    assert len(ports.plan_requests) == 3 and ports.plan_requests[2][:2].tolist() == [0.0, 0.0]
    ports = FakePorts(scores=(0.9, 0.8, 0.1), plannable=())
    record = run_trial(ports, TrialSpec("t6", SCENE))
    assert record["termination"] == "no_plan" and "none of the 2 positive proposals" in record["reason"]
    assert record["reason"].endswith("2 x in collision")
    assert len(ports.plan_requests) == 2


def test_a_failed_service_aborts_the_trial_and_keeps_what_happened():
    record = run_trial(FakePorts(step=0.001, fail_at=2), TrialSpec("t7", SCENE))
    assert record["termination"] == "aborted" and "execute: no reply" in record["reason"]
    assert record["pushes"] == 1 and not record["success"]


def test_a_no_plan_reason_counts_the_planners_refusal_codes():
    attempts = [{"code": "object_collision", "reason": "left: pre-push: yaw 0 pitch 90: in collision (of 9 ...)"}] * 3
    attempts += [{"code": "out_of_reach", "reason": "left: ..."}, {"reason": "left: pre-push pose out of reach (3)"}]
    assert reason_summary(attempts) == "3 x object_collision; 1 x out_of_reach; 1 x left: pre-push pose out of reach"


def test_the_separation_rule_stops_when_perception_sees_the_pile_apart():
    # without the referee: perception sees 2 cm, then 4 cm (>= 3.5): the robot stops after 2 pushes
    spec = TrialSpec("s1", SCENE, referee_stop=False, stop_rule="separation")
    record = run_trial(FakePorts(step=0.02, seen=0.0), spec)
    assert record["termination"] == "seen_singulated" and record["pushes"] == 2 and record["success"]
    assert record["reason"] == "perception sees 2 groups at least 3.5 cm apart"
    assert [p["seen_gaps"] for p in record["after_push"]] == [[0.02], [0.04]]
    assert record["stop_rule"] == "separation"
    # perception overstating the gap by 2 cm stops it early, on a pile the referee says is not apart
    record = run_trial(FakePorts(step=0.02, seen=0.02), spec)
    assert record["termination"] == "seen_singulated" and record["pushes"] == 1 and not record["success"]


def test_under_the_separation_rule_low_scores_do_not_end_the_trial():
    ports = FakePorts(scores=(0.3, 0.0, 0.1), seen=0.0)
    record = run_trial(ports, TrialSpec("s2", SCENE, stop_rule="separation"))
    assert record["termination"] == "success" and record["pushes"] == 2
    assert [p["proposal"] for p in record["after_push"]] == [0, 0]
    assert ports.plan_thresholds == [1e-6, 1e-6]   # a 0 (cannot push) is never planned
    # only zeros: nothing may be planned
    record = run_trial(FakePorts(scores=(0.0, 0.0), seen=0.0), TrialSpec("s3", SCENE, stop_rule="separation"))
    assert record["termination"] == "no_positive_proposal" and record["pushes"] == 0


def test_a_perception_that_does_not_say_leaves_the_scores_rule():
    ports = FakePorts(scores=(0.3, 0.0, 0.1))
    record = run_trial(ports, TrialSpec("s4", SCENE, stop_rule="separation"))
    assert record["termination"] == "no_positive_proposal" and record["pushes"] == 0
    record = run_trial(ports, TrialSpec("s5", SCENE))
    assert ports.plan_thresholds == [] and record["stop_rule"] == "scores"
