"""The pre-push clearance estimate (shared/push_cnn/clearance.py) on a synthetic top-down frame."""

import numpy as np

from shared.push_cnn.clearance import STANDOFF, blocked, segments_near

H, W = 200, 320
K = np.array([[200.0, 0, W / 2], [0, 200.0, H / 2], [0, 0, 1]])
T = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]])   # 1 m above, looking down
TABLE = {"normal": np.array([0, 0, 1.0]), "offset": 0.0}


def test_a_neighbour_behind_the_start_blocks_the_push():
    depth = np.ones((H, W), np.float32)
    segments = np.zeros((H, W), np.int32)
    segments[90:110, 160:180] = 1          # x 0.0 .. 0.1 m
    segments[90:110, 140:160] = 2          # x -0.1 .. 0.0 m: touching it on the left
    depth[segments > 0] = 0.92
    start = np.array([[0.0, 0.0, 0.04], [0.1, 0.0, 0.04], [0.05, 0.05, 0.04]])
    direction = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, -1.0, 0]])
    proposals = {"start": start, "direction": direction, "segment": np.array([1, 1, 1]), "angle": np.zeros(3)}
    # away from 2 (the gripper would stand inside it), towards 2 from the free side, sideways
    assert blocked(depth, K, T, segments, TABLE, proposals).tolist() == [True, False, False]
    alone = np.where(segments == 2, 0, segments)
    assert not blocked(depth, K, T, alone, TABLE, proposals).any()   # its own points never block
    assert STANDOFF > 0
    assert segments_near(depth, K, T, segments, TABLE, proposals) == [{2}, set(), set()]   # what blocks it


def test_nothing_to_block_and_no_proposals():
    depth = np.ones((H, W), np.float32)
    empty = {"start": np.zeros((0, 3)), "direction": np.zeros((0, 3)), "segment": np.zeros(0, np.int32),
             "angle": np.zeros(0)}
    assert blocked(depth, K, T, np.zeros((H, W), np.int32), TABLE, empty).shape == (0,)
    one = {"start": np.array([[0.0, 0.0, 0.04]]), "direction": np.array([[1.0, 0, 0]]),
           "segment": np.array([1]), "angle": np.zeros(1)}
    assert blocked(depth, K, T, np.zeros((H, W), np.int32), TABLE, one).tolist() == [False]
    assert segments_near(depth, K, T, np.zeros((H, W), np.int32), TABLE, one) == [set()]
