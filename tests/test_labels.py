"""The labeller's four criteria (shared/push_cnn/labels.py) on hand-made ground truth."""

import numpy as np

from shared.push_cnn.labels import LabelRules, label_push, pushed_object

BOX = {"shape": "box", "size": [0.06, 0.06, 0.06]}
SPECS = {name: {"name": name, **BOX} for name in ("a", "b", "c")}
TOP = 0.75
Q = [1.0, 0.0, 0.0, 0.0]


def objects(*xy):
    return [{"name": n, "position": [x, y, TOP + 0.03], "quaternion": Q} for n, (x, y) in zip("abc", xy)]


PILE = objects((0.50, 0.0), (0.57, 0.0), (0.50, 0.20))       # a and b 1 cm apart, c far away
START, EAST = np.array([0.55, 0.0, TOP + 0.03]), np.array([1.0, 0.0, 0.0])


def test_pushing_one_object_free_is_positive():
    after = objects((0.50, 0.0), (0.72, 0.0), (0.50, 0.20))
    label = label_push(PILE, after, SPECS, TOP, 1, START - [0.05, 0, 0], EAST)
    assert label["label"] and not label["failed"]
    assert label["criteria"]["not_already_singulated"] and label["distance_after"] > 0.03


def test_each_criterion_fails_alone():
    after = objects((0.50, 0.0), (0.72, 0.0), (0.50, 0.20))
    # 1: not singulated (moved only 1 cm)
    still = label_push(PILE, objects((0.50, 0.0), (0.58, 0.0), (0.50, 0.20)), SPECS, TOP, 1, START, EAST)
    assert still["failed"] == ["singulated"]
    # 2: another object moved along
    dragged = objects((0.55, 0.0), (0.72, 0.0), (0.50, 0.20))
    assert label_push(PILE, dragged, SPECS, TOP, 1, START, EAST)["failed"] == ["one_object_moved"]
    # 3: the push line passes 5 cm from the object's centre
    off = label_push(PILE, after, SPECS, TOP, 1, START + [0, 0.05, 0], EAST)
    assert off["failed"] == ["near_centre"] and abs(off["com_offset"] - 0.05) < 1e-9
    # 4: c was singulated already
    moved_c = objects((0.50, 0.0), (0.57, 0.0), (0.65, 0.20))
    already = label_push(PILE, moved_c, SPECS, TOP, 2, np.array([0.45, 0.2, TOP]), EAST)
    assert already["failed"] == ["not_already_singulated"]


def test_pushed_off_the_table_is_not_singulated():
    fell = objects((0.50, 0.0), (0.95, 0.0), (0.50, 0.20))
    fell[1]["position"][2] = TOP - 0.30
    label = label_push(PILE, fell, SPECS, TOP, 1, START, EAST)
    assert not label["label"] and not label["on_table"] and "singulated" in label["failed"]


def test_no_object_under_the_segment_is_negative():
    assert label_push(PILE, PILE, SPECS, TOP, None, START, EAST) == {"label": False, "object": None,
                                                                      "failed": ["on_an_object"]}


def test_pushed_object_is_the_segments_main_object():
    segments = np.zeros((10, 10), np.int32)
    labels = np.zeros((10, 10), np.int32)
    segments[:, :5] = 4
    labels[:, :4] = 2            # 80 % of segment 4 sees object index 1
    labels[:, 4] = 3
    assert pushed_object(segments, labels, 4, 0.5) == (1, 0.8)
    labels[:, :4] = -1           # the robot
    assert pushed_object(segments, labels, 4, 0.5)[0] is None
    assert pushed_object(segments, labels, 9, 0.5) == (None, 0.0)
    assert pushed_object(segments, np.where(segments > 0, 1, 0), 4, LabelRules().min_share) == (0, 1.0)
