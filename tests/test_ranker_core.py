"""The rankers' pure parts: the baseline's boxes, free space, tracking and history on hand-made
segment sets (synthetic top-down frames), and the random ranker's range and repeatability."""

import math

import numpy as np
import pytest
from test_perception_core import TABLE_Z, K, T, render

from services.ranker import baseline as bl
from services.ranker.rankers import RANKERS, make_ranker

PLANE = bl.plane_frame(np.array([0.0, 0.0, 1.0]), -TABLE_Z)


def box(x0, x1, y0, y1):
    return bl.Segment(np.array([x0, y0]), np.array([x1, y1]), np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.8]),
                      np.array([[(x1 - x0) / 4, 0.0], [0.0, (y1 - y0) / 4]]))


def test_manhattan_distance_of_boxes_is_the_sum_of_the_gaps_and_zero_on_overlap():
    a = box(0.0, 0.1, 0.0, 0.1)
    assert bl.manhattan(a, box(0.13, 0.2, 0.0, 0.1)) == pytest.approx(0.03)
    assert bl.manhattan(a, box(0.13, 0.2, 0.15, 0.3)) == pytest.approx(0.08)
    assert bl.manhattan(a, box(0.05, 0.2, 0.05, 0.3)) == 0.0


def test_free_space_of_hand_made_boxes():
    segs = {1: box(0.5, 0.6, -0.05, 0.05), 2: box(0.5, 0.6, 0.08, 0.18)}
    segment = np.array([1, 1, 1, 2])
    direction = np.array([[0.0, -1, 0], [0.0, 1, 0], [1.0, 0, 0], [0.0, 1, 0]])
    length = np.array([0.2, 0.2, 0.05, 0.2])
    f_s = bl.free_space(segs, segment, direction, length, PLANE)
    # away: 0.23 m free (capped at 1); into the other box: 0; sideways: the 3 cm gap stays; 2 away from 1
    assert f_s == pytest.approx([1.0, 0.0, 0.3, 1.0])
    assert bl.free_space({1: segs[1]}, np.array([1]), direction[:1], length[:1], PLANE) == pytest.approx([1.0])
    assert bl.free_space(segs, np.array([7]), direction[:1], length[:1], PLANE) == pytest.approx([0.0])


def test_segments_from_a_synthetic_frame_are_boxes_in_metres():
    _, depth, labels = render([(0.50, 0.60, -0.05, 0.05, 0.06, (200, 40, 40)),
                               (0.50, 0.60, 0.08, 0.18, 0.06, (40, 200, 40))])
    segs = bl.describe_segments(depth, K, T, labels, PLANE)
    assert sorted(segs) == [1, 2]
    a, b = segs[1], segs[2]
    assert a.lo == pytest.approx([0.50, -0.05], abs=0.006) and a.hi == pytest.approx([0.60, 0.05], abs=0.006)
    assert bl.manhattan(a, b) == pytest.approx(0.03, abs=0.008)
    assert a.centroid == pytest.approx([0.55, 0.0, TABLE_Z + 0.06], abs=0.005)


def test_pca_distance_ignores_axis_sign_and_sees_a_turn():
    long = box(0.0, 0.2, 0.0, 0.05)
    flipped = bl.Segment(long.lo, long.hi, long.centroid, -long.axes)
    turned = bl.Segment(long.lo, long.hi, long.centroid, long.axes[:, ::-1])
    assert bl.pca_distance(long, flipped) == pytest.approx(0.0)
    assert bl.pca_distance(long, turned) > 0.05
    moved = long.moved(np.array([0.1, 0.0]), np.array([0.1, 0.0, 0.0]))
    assert bl.segment_distance(long, moved) == pytest.approx(0.4 * 0.1)


def test_tracking_carries_push_counts_to_the_moved_segment():
    before = {1: box(0.5, 0.6, -0.05, 0.05), 2: box(0.5, 0.6, 0.08, 0.18), 3: box(0.7, 0.8, 0.0, 0.1)}
    shift = np.array([0.0, -0.15, 0.0])
    # after: segment 1 was pushed 15 cm in -y; ids change between frames
    after = {5: before[1].moved(shift[:2], shift), 6: before[2], 7: before[3]}
    counts = bl.carry_history(before, {3: 2}, pushed=1, shift_3d=shift, current=after, plane=PLANE)
    assert counts == {5: 1, 7: 2}
    assert bl.history_feature(np.array([5, 6, 7]), counts) == pytest.approx([math.exp(-1), 1.0, math.exp(-2)])
    assert bl.baseline_scores(np.array([1.0, 0.0]), np.array([1.0, math.exp(-1)])) == pytest.approx(
        [1.0, 0.5 * math.exp(-1)])


def _request(depth, labels, trial_push, previous=None, frame_id="f0", segment=(1,), direction=((0.0, -1.0, 0.0),)):
    m = len(segment)
    trial = {"trial_id": "t", "push": trial_push}
    if previous:
        trial["previous"] = previous
    return {"frame_id": frame_id, "trial": trial, "depth": depth, "K": K, "T_base_camera": T, "segments": labels,
            "table": {"normal": np.array([0.0, 0.0, 1.0]), "offset": -TABLE_Z, "hull": np.zeros((3, 3))},
            "proposals": {"segment": np.array(segment, np.int32), "direction": np.array(direction),
                          "length": np.full(m, 0.15), "start": np.zeros((m, 3)), "angle": np.zeros(m),
                          "pixel": np.zeros((m, 2), np.int32)}}


def test_baseline_ranker_remembers_the_pushed_segment_across_frames():
    ranker = make_ranker("baseline")
    boxes = [(0.50, 0.60, -0.05, 0.05, 0.06, (200, 40, 40)), (0.50, 0.60, 0.08, 0.18, 0.06, (40, 200, 40))]
    _, depth, labels = render(boxes)
    first = ranker.rank(_request(depth, labels, 0, segment=(1, 2), direction=((0, -1.0, 0), (0, -1.0, 0))))
    assert first[0] == pytest.approx(1.0) and first[1] == pytest.approx(0.5)  # 2 pushed into 1: no free space
    boxes[0] = (0.50, 0.60, -0.20, -0.10, 0.06, (200, 40, 40))   # box 1 moved 15 cm in -y
    _, depth, labels = render(boxes)
    f_s, f_h = ranker.features(_request(depth, labels, 1, {"frame_id": "f0", "proposal": 0}, frame_id="f1",
                                        segment=(1, 2), direction=((0, -1.0, 0), (0, 1.0, 0))))
    assert f_h == pytest.approx([math.exp(-1), 1.0])
    assert f_s == pytest.approx([1.0, 1.0])
    # a previous frame this ranker never saw: history starts afresh, with a warning
    _, f_h = ranker.features(_request(depth, labels, 2, {"frame_id": "unknown", "proposal": 0}, frame_id="f2"))
    assert f_h == pytest.approx([1.0])


def test_random_ranker_is_uniform_in_range_and_repeats_per_trial_and_push():
    _, depth, labels = render([(0.5, 0.6, -0.05, 0.05, 0.06, (200, 40, 40))])
    ranker = make_ranker("random")
    request = _request(depth, labels, 0, segment=(1,) * 500, direction=((0, 1.0, 0),) * 500)
    a, b = ranker.rank(request), ranker.rank(request)
    assert (a == b).all() and a.min() >= 0.0 and a.max() <= 1.0 and 0.4 < (a >= 0.5).mean() < 0.6
    request["trial"]["push"] = 1
    assert not (ranker.rank(request) == a).all()


def test_registry_names_both_rankers_and_refuses_unknown_ones():
    assert {"baseline", "random"} <= set(RANKERS)
    with pytest.raises(ValueError, match="unknown ranker"):
        make_ranker("nosuch")


def test_cnn_scores_are_balanced_by_the_training_prior():
    from services.ranker.rankers import balanced

    p = np.array([0.0, 0.05, 0.1, 0.3, 1.0])
    s = balanced(p, 0.1)
    assert s[2] == pytest.approx(0.5) and s[0] == 0.0 and s[-1] == 1.0
    assert (np.diff(s) > 0).all() and s[1] < 0.5 < s[3]
    assert np.allclose(balanced(p, 0.5), p)


def test_the_clearance_check_is_on_for_weights_of_executed_pushes_and_off_for_dense_ones():
    from services.ranker.config import RankerSettings
    from services.ranker.rankers import wants_clearance_check

    sparse, dense = {"training": {"dense": False}}, {"training": {"dense": True}}
    assert wants_clearance_check("auto", sparse) and wants_clearance_check("auto", {})   # older manifests: sparse
    assert not wants_clearance_check("auto", dense)
    assert wants_clearance_check("on", dense) and not wants_clearance_check("off", sparse)
    with pytest.raises(ValueError, match="clearance must be one of"):
        wants_clearance_check("maybe", dense)
    with pytest.raises(ValueError, match="clearance must be one of"):
        RankerSettings(clearance="maybe")


def test_the_cnn_scores_a_handles_lengths_from_one_input():
    from services.ranker.rankers import one_per_handle

    rng = np.random.default_rng(0)
    handles = {"pixel": rng.integers(0, 500, (4, 2)).astype(np.int32), "angle": rng.uniform(-3, 3, 4),
               "start": rng.uniform(-1, 1, (4, 3)), "direction": np.tile([1.0, 0.0, 0.0], (4, 1)),
               "segment": np.array([1, 1, 2, 3], np.int32)}
    proposals = {name: np.repeat(column, 3, axis=0) for name, column in handles.items()}
    proposals["length"] = np.tile([0.2, 0.1, 0.05], 4)
    columns, row = one_per_handle(proposals)
    assert row.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    for name, column in handles.items():
        np.testing.assert_array_equal(columns[name], column)
    single = {name: column[::3] for name, column in proposals.items()}
    assert one_per_handle(single)[1].tolist() == [0, 1, 2, 3]
    empty = {name: column[:0] for name, column in proposals.items()}
    assert one_per_handle(empty)[1].tolist() == []
