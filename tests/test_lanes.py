"""Lanes without services: their names, the dispatcher's rules, and what makes a lane refused."""

import threading
import time

from singulate.lane_runs import lane_differences
from singulate.lanes import AGAIN, DONE, LOST, Job, LaneDispatcher, lane_index, lane_namespace


def test_lane_names_round_trip_and_others_are_not_lanes():
    assert lane_namespace("singulate", 3) == "singulate-lane3"
    assert lane_index("singulate", "singulate-lane12") == 12
    assert lane_index("singulate", "singulate") is None and lane_index("singulate", "other-lane1") is None


def test_every_job_runs_once_and_a_lost_lanes_job_goes_to_another():
    ran, lost_once = [], threading.Event()

    def work(namespace, job):
        time.sleep(0.02)          # a job takes a while: both lanes get one
        if namespace == "b" and not lost_once.is_set():
            lost_once.set()
            return LOST           # b goes away with its first job
        if job.index == 3 and not any(j == 3 for _, j in ran):
            ran.append((namespace, 3))
            return AGAIN          # an aborted try: runs once more
        ran.append((namespace, job.index))
        job.record = {"index": job.index}
        return DONE

    finished = []
    lanes = iter([["a", "b"]] + [["a"]] * 1000)
    LaneDispatcher(lambda: next(lanes), work, done=lambda job: finished.append(job.record["index"]),
                   discovery_s=0.01).run([Job(i, None) for i in range(6)])
    assert sorted(finished) == list(range(6))
    assert sorted(j for _, j in ran) == [0, 1, 2, 3, 3, 4, 5] and lost_once.is_set()


def test_a_run_with_no_lane_for_too_long_says_so():
    import pytest

    with pytest.raises(RuntimeError, match="no lane alive"):
        LaneDispatcher(lambda: [], lambda ns, job: DONE, discovery_s=0.01).run([Job(0, None)], wait_s=0.05)


def test_a_lane_on_other_code_or_settings_is_named_by_what_differs():
    ref = {"ranker": {"implementation": "cnn", "commit": "abc", "settings": {"weights": "w", "seed": 0}},
           "planner": {"implementation": "ompl", "commit": "abc", "settings": {"positive_threshold": 0.5}}}
    other = {"ranker": {"implementation": "cnn", "commit": "def", "settings": {"weights": "w", "seed": 1}},
             "planner": dict(ref["planner"])}
    assert lane_differences(ref, ref) == []
    assert lane_differences(ref, other) == ["ranker.commit 'def' (not 'abc')", "ranker.settings.seed 1 (not 0)"]
