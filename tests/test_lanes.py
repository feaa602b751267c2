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


# ---------------------------------------------------------------- collect --lanes


def test_a_collection_refuses_a_lane_with_another_policy_weights_or_lengths():
    from singulate.collect import CollectOptions, collect_differences

    options = CollectOptions(policy="cnn", interactions=10, out=None, weights="convex-g1-sharpm", lengths=(0.2, 0.1))
    lane = {"ranker": {"settings": {"impl": "cnn", "weights": "convex-g1-sharpm"}},
            "perception": {"settings": {"lengths": [0.2, 0.1]}}}
    assert collect_differences(lane, options) == []
    other = {**lane, "ranker": {"settings": {"impl": "cnn", "weights": "dense-f9m"}}}
    assert collect_differences(other, options) == ["ranker weights 'dense-f9m' (not 'convex-g1-sharpm')"]
    assert collect_differences({**lane, "ranker": {"settings": {"impl": "baseline"}}}, options) == \
        ["ranker 'baseline' (not 'cnn')"]
    short = {**lane, "perception": {"settings": {"lengths": [0.2]}}}
    assert len(collect_differences(short, options)) == 1 and "--lengths" in collect_differences(short, options)[0]


def test_a_round_never_holds_a_scene_the_collection_would_not_store():
    from singulate.collect import CollectOptions
    from singulate.lane_collect import most_interactions

    assert most_interactions(CollectOptions(policy="random", interactions=1, out=None, max_pushes=4)) == 4
    # no limit: the budget of the family's largest pile, floor(1.3 x 10) + 1
    assert most_interactions(CollectOptions(policy="random", interactions=1, out=None, family="convex")) == 14


class _Lines:
    """A stand-in Labeller: its lines, renumbered as the store hands them their indices."""

    def __init__(self, scene: int, pushes: int):
        self.lines = [{"index": 0, "scene_index": scene, "label": k == 0} for k in range(pushes)]

    def renumber(self, first: int) -> None:
        for k, line in enumerate(self.lines):
            line["index"] = first + k


def test_scenes_that_finish_out_of_order_are_stored_in_scene_order_with_running_indices(tmp_path):
    from singulate.collect import SceneStore
    from singulate.lane_collect import LaneCollection

    written = []
    store = SceneStore(tmp_path, None, {}, {}, 0.0, have=5, wanted=100)
    store._write = lambda labeller, record, collected, positives: written.append((record["trial_id"], labeller))
    collection = LaneCollection.__new__(LaneCollection)
    collection.store, collection.finished, collection.next_stored = store, {}, 2
    for index, pushes in ((4, 1), (2, 3), (5, 2), (3, 2)):   # the order the lanes finish in
        collection.done(Job(index, None, (_Lines(index, pushes), {"trial_id": f"s{index}"})))
    store.join()
    assert [name for name, _ in written] == ["s2", "s3", "s4", "s5"]
    assert [line["index"] for _, labeller in written for line in labeller.lines] == list(range(5, 13))
    assert store.collected == 8 and store.positives == 4


def test_a_label_request_with_columns_of_other_lengths_is_refused_and_outcomes_go_plain():
    import numpy as np
    import pytest

    from privileged.labeller import plain, scene_key
    from shared.messages import LABEL_REQUEST

    body = {"frame_id": "f", "later": False, "targets": np.array([0, -1], np.int32),
            "proposals": {"start": np.zeros((2, 3)), "direction": np.tile([1.0, 0, 0], (2, 1)),
                          "length": np.array([0.2, 0.1]), "segment": np.array([3, 4], np.int32)}}
    assert LABEL_REQUEST.decode(LABEL_REQUEST.encode(body))["targets"].tolist() == [0, -1]
    body["targets"] = np.array([0], np.int32)
    with pytest.raises(ValueError, match="proposals.start has 2 rows, targets 1"):
        LABEL_REQUEST.encode(body)
    outcome = {"a": np.float64(0.5), "b": [np.bool_(True)], "c": np.arange(2)}
    assert plain(outcome) == {"a": 0.5, "b": [True], "c": [0, 1]}
    assert scene_key({"name": "s", "objects": [1]}) != scene_key({"name": "s", "objects": [2]})
