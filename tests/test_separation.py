"""Perception's separation gaps (services/perception/separation.py) and the groups they make."""

import numpy as np
import pytest

from services.perception.separation import View, components, gaps, spanning_tree_edges, thin, with_hidden_depth
from shared.protocol import groups_apart


def _box(lo, hi, step=0.003):
    """Points on the faces of an axis-aligned box, every ``step`` m."""
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    faces = []
    for k in range(3):
        others = [axes[i] for i in range(3) if i != k]
        u, v = np.meshgrid(*others, indexing="ij")
        for w in (lo[k], hi[k]):
            p = np.zeros((u.size, 3))
            p[:, [i for i in range(3) if i != k]] = np.column_stack([u.ravel(), v.ravel()])
            p[:, k] = w
            faces.append(p)
    return np.concatenate(faces)


def test_gaps_are_the_single_linkage_distances_longest_first():
    a = _box((0.0, 0.0, 0.0), (0.06, 0.06, 0.04))
    b = _box((0.10, 0.0, 0.0), (0.16, 0.06, 0.04))   # 4 cm from a
    c = _box((0.18, 0.0, 0.0), (0.24, 0.06, 0.04))   # 2 cm from b
    seen = gaps(np.concatenate([a, b, c]))
    assert seen == pytest.approx([0.04, 0.02], abs=0.006)   # within a voxel
    assert groups_apart(seen, 0.035) == 2 and groups_apart(seen, 0.015) == 3 and groups_apart(seen, 0.05) == 1


def test_touching_objects_are_one_group_and_specks_are_not_counted():
    a = _box((0.0, 0.0, 0.0), (0.06, 0.06, 0.04))
    b = _box((0.061, 0.0, 0.0), (0.12, 0.06, 0.04))
    speck = np.random.default_rng(0).normal([0.3, 0.3, 0.01], 0.001, (15, 3))   # a few noisy points
    assert len(gaps(np.concatenate([a, b, speck]))) == 0
    assert len(components(thin(np.concatenate([a, b, speck])), min_voxels=1)) == 2


def test_nothing_seen_is_no_gap():
    assert len(gaps(np.zeros((0, 3)))) == 0 and groups_apart(np.zeros(0), 0.035) == 1


def test_the_spanning_tree_keeps_zero_length_edges():
    d = np.zeros((3, 3))
    d[0, 1], d[0, 2], d[1, 2] = 0.05, 0.01, 0.0
    assert sorted(spanning_tree_edges(d)) == [0.0, 0.01]


def test_what_lies_behind_a_seen_point_may_be_its_object():
    a = _box((0.0, 0.0, 0.0), (0.06, 0.06, 0.04))
    b = _box((0.10, 0.0, 0.0), (0.16, 0.06, 0.04))   # 4 cm behind a, seen from the front
    up, table = np.array([0.0, 0.0, 1.0]), 0.0
    from_above = View(np.array([0.08, 0.03, 1.0]), up, table)
    assert gaps(np.concatenate([a, b]), from_above) == pytest.approx([0.04], abs=0.006)
    from_the_front = View(np.array([-1.0, 0.03, 0.3]), up, table)   # a's 3 cm behind it reach b's side
    assert len(gaps(np.concatenate([a, b]), from_the_front)) == 0
    high, low = with_hidden_depth(np.array([[0.0, 0.0, 0.03]]), from_the_front), \
        with_hidden_depth(np.array([[0.0, 0.0, 0.005]]), from_the_front)
    assert len(high) == 1 + 3 and high[-1, 0] > 0.025 and len(low) == 2 and (low[:, 2] > 0).all()   # not under it
