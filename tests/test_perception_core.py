"""Perception's pure core on synthetic frames: a camera looking straight down at a table and boxes."""

import math

import numpy as np
import pytest

from services.perception.config import PerceptionConfig
from services.perception.core import perceive
from services.perception.proposals import spread_order
from services.perception.table import PerceptionError, fit_table
from shared.geometry import back_project, inside_convex, near_capsules, project
from shared.settings import settings_from_mapping
from singulate.evaluation import score_segments

TABLE_Z = 0.72
CAMERA_Z = 1.5
W, H, F = 320, 240, 250.0
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1.0]])
# optical x right = base -y, y down = base -x, z forward = base -z; camera above (0.6, 0)
T = np.eye(4)
T[:3, :3] = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], dtype=float).T
T[:3, 3] = [0.6, 0.0, CAMERA_Z]

LEVEL = np.eye(4)
LEVEL[:3, :3] = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], dtype=float).T


def render(boxes):
    """Depth, rgb and ground-truth labels: a table (x 0.2..1.0, y -0.5..0.5) over a floor, and
    axis-aligned boxes (x0, x1, y0, y1, height, rgb) seen from above (tops only)."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    ray = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones_like(u)], -1) @ T[:3, :3].T
    depth = np.full((H, W), CAMERA_Z, np.float32)   # the floor
    rgb = np.full((H, W, 3), 90, np.uint8)
    labels = np.zeros((H, W), np.int32)

    def hit(z_world):
        t = (CAMERA_Z - z_world) / -ray[..., 2]
        return T[0, 3] + t * ray[..., 0], T[1, 3] + t * ray[..., 1], t

    x, y, t = hit(TABLE_Z)
    on = (x > 0.2) & (x < 1.0) & (np.abs(y) < 0.5)
    depth[on] = t[on]
    rgb[on] = (180, 150, 120)
    for i, (x0, x1, y0, y1, h, colour) in enumerate(boxes, start=1):
        x, y, t = hit(TABLE_Z + h)
        on = (x > x0) & (x < x1) & (y > y0) & (y < y1) & (t < depth)
        depth[on] = t[on]
        rgb[on] = colour
        labels[on] = i
    return rgb, depth, labels


TWO_APART = [(0.50, 0.60, -0.10, 0.00, 0.06, (200, 40, 40)), (0.55, 0.65, 0.05, 0.15, 0.08, (40, 40, 200))]


def test_inside_convex_polygon_with_margin():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    pts = np.array([[0.5, 0.5], [1.5, 0.5], [0.05, 0.5], [-0.01, 0.0]])
    assert inside_convex(square, pts).tolist() == [True, False, True, False]
    assert inside_convex(square, pts, margin=0.1).tolist() == [True, False, False, False]


def test_table_plane_is_found_with_its_sign_convention():
    rgb, depth, _ = render(TWO_APART)
    table = fit_table(back_project(depth, K, T), PerceptionConfig())
    np.testing.assert_allclose(table.normal, [0, 0, 1], atol=1e-6)
    assert table.offset == pytest.approx(-TABLE_Z, abs=1e-6)
    assert table.height(np.array([[0.6, 0.0, TABLE_Z + 0.05]]))[0] == pytest.approx(0.05)
    # the hull is the visible table top, counter-clockwise, on the plane
    assert np.abs(table.hull[:, 2] - TABLE_Z).max() < 1e-6
    assert table.contains_xy(np.array([[0.6, 0.0], [0.6, 0.9]])).tolist() == [True, False]
    hx, hy = table.hull[:, 0], table.hull[:, 1]
    assert hx @ np.roll(hy, -1) - hy @ np.roll(hx, -1) > 0


def test_a_tilted_table_is_fitted():
    rgb, depth, _ = render([])
    pts = back_project(depth, K, T)
    tilt = math.radians(8)
    R = np.array([[1, 0, 0], [0, math.cos(tilt), -math.sin(tilt)], [0, math.sin(tilt), math.cos(tilt)]])
    table = fit_table(pts @ R.T, PerceptionConfig())
    assert table.normal @ (R @ [0, 0, 1]) > math.cos(math.radians(0.5))


def test_two_separate_boxes_give_pure_segments_and_proposals_on_both():
    rgb, depth, labels = render(TWO_APART)
    result = perceive(rgb, depth, K, T)
    score = score_segments(result.segments, labels)
    assert score.segments == 2 and score.purity > 0.97
    p = result.proposals
    assert set(p.segment.tolist()) == set(result.segment_ids.tolist())
    np.testing.assert_allclose(np.linalg.norm(p.direction, axis=1), 1.0)
    assert np.all(p.direction[:, 2] == 0)
    heights = p.start[:, 2] - TABLE_Z
    assert heights.min() >= 0.01 - 1e-9 and heights.max() <= 0.08 + 1e-6
    uv, z = project(p.start, K, T)
    assert np.abs(uv - p.pixel).max() <= 0.5 + 1e-9 and (z > 0).all()
    assert np.all((p.angle > -np.pi) & (p.angle <= np.pi))
    end = p.start + p.length[:, None] * p.direction
    assert result.table.contains_xy(end[:, :2]).all()
    # each push points into its segment: its start is on the outline, a little further is inside
    config = PerceptionConfig()
    for seg in result.segment_ids:
        pts = p.start[p.segment == seg]
        assert len(pts) == config.handles_per_segment * len(config.lengths)
        assert len(np.unique(pts, axis=0)) == config.handles_per_segment


def test_each_handle_gives_one_proposal_per_length_next_to_each_other():
    rgb, depth, _ = render(TWO_APART)
    one = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.2,))).proposals
    three = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.2, 0.1, 0.05))).proposals
    assert len(three) == 3 * len(one)   # the boxes stand far from the table's edge: every length fits
    np.testing.assert_array_equal(three.length, np.tile([0.2, 0.1, 0.05], len(one)))
    for name in ("pixel", "angle", "start", "direction", "segment"):
        np.testing.assert_array_equal(getattr(three, name)[::3], getattr(one, name))
        np.testing.assert_array_equal(getattr(three, name)[2::3], getattr(one, name))


def test_a_length_whose_push_leaves_the_table_is_left_out_alone():
    rgb, depth, _ = render(TWO_APART)
    p = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.5, 0.05), hull_margin=0.0)).proposals
    assert set(np.round(p.length, 3)) == {0.5, 0.05}
    per_handle = {}
    for start, length in zip(map(tuple, p.start), p.length):
        per_handle.setdefault(start, []).append(float(length))
    assert all(lengths in ([0.5, 0.05], [0.05]) for lengths in per_handle.values())
    assert any(lengths == [0.05] for lengths in per_handle.values())


def test_the_cap_keeps_a_handles_lengths_together():
    rgb, depth, _ = render(TWO_APART)
    p = perceive(rgb, depth, K, T, config=PerceptionConfig(max_proposals=9)).proposals
    assert len(p) == 9 and len(np.unique(p.start, axis=0)) == 3


def test_the_image_angle_follows_the_push_direction():
    rgb, depth, _ = render(TWO_APART)
    p = perceive(rgb, depth, K, T).proposals
    # camera looks down with image u = -y and v = -x: a push along +x goes up the image (angle -pi/2)
    expected = np.arctan2(-p.direction[:, 0], -p.direction[:, 1])
    diff = np.angle(np.exp(1j * (p.angle - expected)))
    assert np.abs(diff).max() < 0.05


def test_touching_boxes_of_one_colour_split_at_the_depth_step():
    grey = (120, 120, 120)
    rgb, depth, labels = render([(0.50, 0.60, -0.10, 0.00, 0.05, grey), (0.50, 0.60, 0.00, 0.10, 0.09, grey)])
    score = score_segments(perceive(rgb, depth, K, T).segments, labels)
    assert score.segments == 2 and score.merged == 0 and score.purity > 0.95


def test_a_handle_whose_gripper_spot_another_object_hides_is_dropped():
    # a low box against a taller one: where they touch, the low box's outline is an occlusion
    # boundary (it may go on under its neighbour), and a gripper behind a handle there would stand
    # in the tall box; the tall box's own handles there have their spots in view, over the low box
    grey = (120, 120, 120)
    rgb, depth, labels = render([(0.50, 0.60, -0.10, 0.00, 0.05, grey), (0.50, 0.60, 0.00, 0.10, 0.09, grey)])
    result = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.2,)))
    p, n = result.proposals, PerceptionConfig().handles_per_segment
    for seg in result.segment_ids:
        mine = p.segment == seg
        if np.bincount(labels[result.segments == seg]).argmax() == 1:  # the low box
            assert 0 < mine.sum() < n and not (p.direction[mine, 1] < -0.9).any()
            assert (p.direction[mine, 1] > 0.9).any()  # pushed towards the tall one from its free side
        else:
            assert mine.sum() == n


def test_touching_boxes_of_one_height_split_at_the_colour_edge():
    rgb, depth, labels = render([(0.50, 0.60, -0.10, 0.00, 0.05, (200, 40, 40)),
                                 (0.50, 0.60, 0.00, 0.10, 0.05, (40, 40, 200))])
    score = score_segments(perceive(rgb, depth, K, T).segments, labels)
    assert score.segments == 2 and score.purity > 0.95


def test_pushes_that_would_leave_the_table_are_dropped():
    # a box at the table's +y edge: pushes toward +y would end beyond it
    rgb, depth, _ = render([(0.55, 0.65, 0.36, 0.44, 0.06, (200, 40, 40))])
    result = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.2,)))
    assert 0 < len(result.proposals) < PerceptionConfig().handles_per_segment
    end = result.proposals.start + 0.2 * result.proposals.direction
    assert result.table.contains_xy(end[:, :2]).all()
    # shorter pushes of the same box stay on the table where a 20 cm one would not
    shorter = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.2, 0.05))).proposals
    assert (shorter.length == 0.05).sum() > len(result.proposals)


def test_the_cap_keeps_every_segment_represented():
    rgb, depth, _ = render(TWO_APART)
    p = perceive(rgb, depth, K, T, PerceptionConfig(max_proposals=5)).proposals
    assert len(p) == 5 and len(set(p.segment.tolist())) == 2


def test_spread_order_is_a_permutation_that_starts_far_apart():
    order = spread_order(10)
    assert sorted(order.tolist()) == list(range(10))
    assert abs(int(order[0]) - int(order[1])) >= 4


def test_masked_robot_points_get_no_segment():
    rgb, depth, labels = render(TWO_APART)
    # a capsule through the first box, as an arm lying over it would be
    arm = [(np.array([0.55, -0.2, TABLE_Z + 0.06]), np.array([0.55, 0.02, TABLE_Z + 0.06]), 0.08)]
    result = perceive(rgb, depth, K, T, robot=arm)
    assert score_segments(result.segments, labels).segments == 1
    assert not (result.segments[labels == 1] > 0).any()
    pts = np.array([[0.55, 0.0, TABLE_Z + 0.06], [0.55, 0.3, TABLE_Z]])
    assert near_capsules(pts, arm, 0.0).tolist() == [True, False]


def test_invalid_depth_is_masked():
    rgb, depth, labels = render(TWO_APART)
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.05
    depth[holes] = 0.0
    depth[:5] = np.nan
    result = perceive(rgb, depth, K, T)
    assert not (result.segments[holes | ~np.isfinite(depth)] > 0).any()
    score = score_segments(result.segments, labels)
    assert score.segments >= 2 and score.merged == 0 and score.purity > 0.95


@pytest.mark.parametrize("change, message", [
    (lambda f: f.update(depth=f["depth"].astype(np.float64)), "depth must be float32"),
    (lambda f: f.update(rgb=f["rgb"][:, :, :2]), "rgb must be uint8"),
    (lambda f: f.update(K=np.zeros((3, 3))), "pinhole"),
    (lambda f: f.update(T=np.diag([2.0, 1, 1, 1])), "rigid"),
    (lambda f: f.update(depth=np.zeros_like(f["depth"])), "no valid depth"),
    # looking level at a wall: the only plane is vertical
    (lambda f: f.update(depth=np.full_like(f["depth"], 1.0), T=LEVEL), "no table plane"),
])
def test_unusable_frames_raise_a_clear_error(change, message):
    rgb, depth, _ = render(TWO_APART)
    frame = {"rgb": rgb, "depth": depth, "K": K.copy(), "T": T.copy()}
    change(frame)
    with pytest.raises(PerceptionError, match=message):
        perceive(frame["rgb"], frame["depth"], frame["K"], frame["T"])


def test_config_overrides_are_checked():
    assert settings_from_mapping(PerceptionConfig, {"max_proposals": 50}, "perception").max_proposals == 50
    with pytest.raises(ValueError, match="unknown perception settings"):
        settings_from_mapping(PerceptionConfig, {"max_proposal": 50}, "perception")
    with pytest.raises(ValueError, match="max_proposals must be int"):
        settings_from_mapping(PerceptionConfig, {"max_proposals": [1]}, "perception")
    with pytest.raises(ValueError, match="out of range: lengths"):
        settings_from_mapping(PerceptionConfig, {"lengths": [0]}, "perception")
    with pytest.raises(ValueError, match="out of range: lengths"):
        settings_from_mapping(PerceptionConfig, {"lengths": [0.1, 0.1]}, "perception")
    with pytest.raises(ValueError, match="out of range: lengths"):
        settings_from_mapping(PerceptionConfig, {"lengths": []}, "perception")
    with pytest.raises(ValueError, match="must be a list of numbers"):
        settings_from_mapping(PerceptionConfig, {"lengths": 0.2}, "perception")
    assert settings_from_mapping(PerceptionConfig, {"lengths": [0.2, 0.05]}, "perception").lengths == (0.2, 0.05)
    with pytest.raises(ValueError, match="expected a map"):
        settings_from_mapping(PerceptionConfig, ["lengths", 0.1], "perception")


# sha256 of these frames' proposals (every column, rounded to 1e-9) as the perception of commit
# 5282176, before pushes had several lengths, made them: ``lengths: [0.2]`` must give them exactly
PAPER_LENGTH_PROPOSALS = "e114b9290d238041ea7290f826113416521d3c6fc85ef837b351971ee634e682"


def test_the_paper_length_alone_gives_the_proposals_of_before_exactly():
    import hashlib

    grey = (120, 120, 120)
    frames = [TWO_APART, [(0.50, 0.60, -0.10, 0.00, 0.05, grey), (0.50, 0.60, 0.00, 0.10, 0.09, grey)],
              [(0.55, 0.65, 0.36, 0.44, 0.06, (200, 40, 40))]]
    digest = hashlib.sha256()
    for boxes in frames:
        rgb, depth, _ = render(boxes)
        p = perceive(rgb, depth, K, T, config=PerceptionConfig(lengths=(0.2,))).proposals
        for name in ("pixel", "angle", "start", "direction", "length", "segment"):
            digest.update(np.ascontiguousarray(np.round(getattr(p, name), 9)).tobytes())
    assert digest.hexdigest() == PAPER_LENGTH_PROPOSALS
