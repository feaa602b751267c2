"""Rendered frames are geometrically true: depth back-projected with K and T_base_camera lands on
the table plane and on the objects' surfaces, and the arms stay out of view."""

import numpy as np
import pytest

from services.simrobot.sim import Simulation
from shared.geometry import min_distance, pose_matrix, surface_points, transform_points
from shared.scene import SCENES_ROOT, load_scene, table_top_height


@pytest.fixture(scope="module")
def rendered():
    sim = Simulation()
    scene = load_scene(SCENES_ROOT / "exp1" / "000.json")
    sim.load(scene)
    sim.settle(1.0)
    return sim, scene, sim.render()


def _back_project(frame, mask):
    v, u = np.nonzero(mask)
    z = frame.depth[v, u].astype(np.float64)
    K = frame.K
    cam = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1)
    return transform_points(frame.T_base_camera, cam)


def test_frame_has_the_declared_layout(rendered):
    _, _, frame = rendered
    assert frame.rgb.shape == (540, 960, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (540, 960) and frame.depth.dtype == np.float32
    assert (frame.depth > 0).mean() > 0.5  # the table fills most of the view
    np.testing.assert_allclose(frame.T_base_camera[3], [0, 0, 0, 1])
    R = frame.T_base_camera[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
    assert R[2, 2] < -0.3  # camera z (forward) points down toward the table


def test_table_pixels_lie_on_the_table_plane(rendered):
    _, scene, frame = rendered
    points = _back_project(frame, (frame.labels == 0) & (frame.depth > 0))
    table = scene["table"]
    cx, cy = table["pose"]["position"][:2]
    sx, sy = table["size"]
    on_top = (np.abs(points[:, 0] - cx) < sx / 2 - 0.02) & (np.abs(points[:, 1] - cy) < sy / 2 - 0.02) \
        & (points[:, 2] > table_top_height(scene) - 0.1)  # not the legs below
    assert on_top.sum() > 50_000
    assert np.abs(points[on_top, 2] - table_top_height(scene)).max() < 0.005


def test_object_pixels_lie_on_their_object(rendered):
    sim, scene, frame = rendered
    for i, state in enumerate(sim.object_states(), start=1):
        mask = frame.labels == i
        assert mask.sum() > 200, f"object {i} barely visible"
        points = _back_project(frame, mask & (frame.depth > 0))[::7]
        surface = transform_points(pose_matrix(state["position"], state["quaternion"]),
                                   surface_points(state["spec"], 0.002))
        worst = max(min_distance(p[None], surface) for p in points[:300])
        assert worst < 0.005, f"{state['spec']['name']}: {worst * 1000:.1f} mm off the surface"


def test_no_robot_link_is_seen(rendered):
    sim, _, _ = rendered
    sim.camera.take_picture()
    ids = np.unique(sim.camera.get_picture("Segmentation")[..., 1])
    robot_ids = {link.entity.per_scene_id for link in sim.robot.links}
    assert not robot_ids & set(ids.tolist())
