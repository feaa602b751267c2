"""The exact convex distances the referee and the labeller use, and the labeller's cheap view of the
planner's start world."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.planner.config import PlannerConfig
from services.planner.world import Clearance, World
from shared.geometry import convex_distance, gjk_distance


def _box(rng: np.random.Generator) -> np.ndarray:
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return corners * rng.uniform(0.01, 0.08, 3)


def _cylinder(rng: np.random.Generator, segments: int = 64) -> np.ndarray:
    t = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    r, h = rng.uniform(0.02, 0.05), rng.uniform(0.02, 0.07)
    ring = np.stack([r * np.cos(t), r * np.sin(t)], 1)
    return np.vstack([np.column_stack([ring, np.full(segments, z)]) for z in (-h, h)])


@pytest.mark.parametrize("upright", [False, True])
def test_gjk_gives_the_exact_distance_of_convex_hulls(upright):
    rng = np.random.default_rng(3)
    shapes = (_box, _cylinder, lambda g: g.normal(size=(20, 3)) * 0.04)
    for _ in range(150):
        a, b = shapes[rng.integers(3)](rng), shapes[rng.integers(3)](rng)
        if upright:   # standing on a table: faces parallel, the degenerate case
            ra, rb = (Rotation.from_euler("z", rng.uniform(0, 6)).as_matrix() for _ in range(2))
            shift = np.append(rng.normal(size=2), 0.0)
        else:
            ra, rb = (Rotation.random(random_state=int(rng.integers(1e9))).as_matrix() for _ in range(2))
            shift = rng.normal(size=3)
        shift *= rng.uniform(0.0, 0.16) / np.linalg.norm(shift)
        A, B = a @ ra.T, b @ rb.T + shift
        assert gjk_distance(A, B) == pytest.approx(convex_distance(A, B), abs=1e-9)


def test_gjk_of_touching_and_overlapping_hulls_is_zero():
    cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float) * 0.1
    assert gjk_distance(cube, cube + [0.05, 0.02, 0.0]) == 0.0
    assert gjk_distance(cube, cube + [0.1, 0.0, 0.0]) == pytest.approx(0.0, abs=1e-12)
    assert gjk_distance(cube, cube + [0.13, 0.0, 0.04]) == pytest.approx(0.03, abs=1e-12)
    assert gjk_distance(cube[:1], cube[1:2] + [0.0, 0.0, 0.2]) == pytest.approx(0.3)


def test_the_start_view_finds_what_the_start_world_finds():
    rng = np.random.default_rng(0)
    cloud = rng.uniform([0.3, -0.3, 0.0], [0.8, 0.3, 0.12], (4000, 3))
    world = World(np.array([0.0, 0.0, 1.0]), 0.0, np.zeros((0, 2)), cloud, Clearance(cloud))
    config = PlannerConfig()
    R = Rotation.from_euler("z", 0.3).as_matrix()
    for _ in range(30):
        start, angle = rng.uniform([0.4, -0.2, 0.02], [0.7, 0.2, 0.08]), rng.uniform(-np.pi, np.pi)
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        args = (start, direction, 0.2, config.corridor_half_width, config.pre_push_gap)
        full, view = world.start_world(*args), world.start_view(*args)
        centre, halves = start - 0.02 * direction, np.array([0.03, 0.02, 0.01])
        a, b = full.field.near_box(centre, R, halves, 0.006), view.field.near_box(centre, R, halves, 0.006)
        assert sorted(map(tuple, a)) == sorted(map(tuple, b))
        np.testing.assert_array_equal(full.height(a), view.height(a))
