"""The multi-lane soak's pure parts: its fault plan, what makes a record wrong, the memory slope."""

from __future__ import annotations

import copy
import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import soak_lanes  # noqa: E402

from singulate.lanes import ROLES  # noqa: E402


def test_the_plan_kills_every_role_in_turn_and_spreads_the_faults():
    plan = soak_lanes.fault_plan(500, 3, kills=50, restarts=5, partitions=1, seed=0)
    assert len(plan) == 56
    kinds = Counter(f["kind"] for f in plan)
    assert kinds == {"kill": 50, "router": 5, "partition": 1}
    assert Counter(f["role"] for f in plan if f["kind"] == "kill") == {role: 10 for role in ROLES}
    at = [f["at_trial"] for f in plan]
    assert at == sorted(at) and len(set(at)) == len(at) and 5 <= at[0] and at[-1] < 495
    assert at[len(at) // 2] > 150 and at[-1] > 400          # spread over the run, not bunched at its start
    assert all(0.2 <= f["delay_s"] <= 3.0 and 0 <= f["lane"] < 3 for f in plan)
    assert plan == soak_lanes.fault_plan(500, 3, kills=50, restarts=5, partitions=1, seed=0)
    assert plan != soak_lanes.fault_plan(500, 3, kills=50, restarts=5, partitions=1, seed=1)


RECORD = {"trial_id": "soak3/000", "success": True, "pushes": 2, "termination": "success",
          "time": {"total": 10.0}, "started": 1.0, "finished": 11.0, "lane": "soak-lane0", "attempt": 1,
          "reruns": [], "scene_file": "/a/soak3/000.json",
          "after_push": [{"push": 1, "frame_id": "run-a.000001", "proposal": 4}],
          "final_poses": {"box_0": {"position": [0.5, 0.1, 0.75], "quaternion": [1.0, 0.0, 0.0, 0.0]}}}


def test_a_rerun_on_another_lane_is_not_wrong_but_another_pose_is():
    again = copy.deepcopy(RECORD) | {"time": {"total": 31.0}, "started": 50.0, "finished": 81.0,
                                     "lane": "soak-lane2", "attempt": 3, "scene_file": "/b/soak3/000.json",
                                     "reruns": [{"attempt": 1, "termination": "aborted"}]}
    again["after_push"][0]["frame_id"] = "run-b.000007"
    assert soak_lanes.differences(RECORD, again) == []
    moved = copy.deepcopy(again)
    moved["final_poses"]["box_0"]["position"][0] = 0.50001
    assert soak_lanes.differences(RECORD, moved) == ["final_poses"]
    other = copy.deepcopy(again)
    other["after_push"][0]["proposal"] = 5
    assert soak_lanes.differences(RECORD, other) == ["after_push"]


def test_the_memory_slope_is_fitted_after_the_warm_up_on_the_longest_lived_process(tmp_path):
    rows = []
    for trials in range(1, 201):
        planner = [7, 300.0 + 0.5 * trials] if trials > 20 else [6, 900.0]   # restarted after 20 trials
        warm_up = 100.0 * min(trials, soak_lanes.WARMUP_TRIALS)              # grows, then flat
        rows.append({"trials": trials, "rss_mb": {"lane0.planner": planner, "lane0.simrobot": [5, 400.0 + warm_up]}})
    path = tmp_path / "memory.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    slopes = soak_lanes.memory_slopes(path)
    assert abs(slopes["lane0.planner"]["mb_per_100_trials"] - 50.0) < 1e-6
    assert slopes["lane0.planner"]["samples"] == 180
    assert abs(slopes["lane0.simrobot"]["mb_per_100_trials"]) < 1e-6


def test_percentiles_of_nothing_say_so():
    assert soak_lanes.percentiles([]) == {"p50": None, "p95": None, "n": 0}
    assert soak_lanes.percentiles([1.0, 2.0, 3.0])["p50"] == 2.0
