"""Rigid transforms (quaternions w, x, y, z) and object surface sampling for distance checks."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def pose_matrix(position: Any, quaternion: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(np.asarray(quaternion))
    T[:3, 3] = position
    return T


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def _box_surface(size: np.ndarray, spacing: float) -> np.ndarray:
    half = np.asarray(size) / 2
    points = []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        na = max(2, int(math.ceil(size[a] / spacing)) + 1)
        nb = max(2, int(math.ceil(size[b] / spacing)) + 1)
        ga, gb = np.meshgrid(np.linspace(-half[a], half[a], na), np.linspace(-half[b], half[b], nb))
        for sign in (-1.0, 1.0):
            p = np.zeros((ga.size, 3))
            p[:, a], p[:, b], p[:, axis] = ga.ravel(), gb.ravel(), sign * half[axis]
            points.append(p)
    return np.vstack(points)


def _cylinder_surface(radius: float, height: float, spacing: float) -> np.ndarray:
    n_around = max(8, int(math.ceil(2 * math.pi * radius / spacing)))
    n_up = max(2, int(math.ceil(height / spacing)) + 1)
    th = 2 * math.pi * np.arange(n_around) / n_around
    zs = np.linspace(-height / 2, height / 2, n_up)
    side = np.stack(np.broadcast_arrays(radius * np.cos(th)[None], radius * np.sin(th)[None], zs[:, None]), -1)
    points = [side.reshape(-1, 3)]
    for r in np.arange(0.0, radius, spacing):
        k = max(1, int(math.ceil(2 * math.pi * r / spacing)))
        t = 2 * math.pi * np.arange(k) / k
        for z in (-height / 2, height / 2):
            points.append(np.stack([r * np.cos(t), r * np.sin(t), np.full(k, z)], 1))
    return np.vstack(points)


def _mesh_surface(vertices: np.ndarray, faces: np.ndarray, spacing: float, seed: int = 0) -> np.ndarray:
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    n = max(len(vertices), int(area.sum() / spacing**2 * 2))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(faces), size=n, p=area / area.sum())
    u, v = rng.random((2, n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = tri[pick]
    return np.vstack([vertices, t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])])


def surface_points(obj: dict[str, Any], spacing: float = 0.004) -> np.ndarray:
    """Points on the surface of a scene object, in its own frame, about ``spacing`` apart."""
    if obj["shape"] == "box":
        return _box_surface(np.asarray(obj["size"], dtype=np.float64), spacing)
    if obj["shape"] == "cylinder":
        return _cylinder_surface(obj["radius"], obj["height"], spacing)
    from shared.meshes import read_obj
    from shared.scene import mesh_path

    vertices, faces = read_obj(mesh_path(obj))
    vertices = vertices * np.asarray(obj.get("scale", [1.0, 1.0, 1.0]))
    return _mesh_surface(vertices, faces, spacing)


def min_distance(a: np.ndarray, b: np.ndarray, chunk: int = 2048) -> float:
    """Smallest distance between two point sets (brute force in chunks; a few thousand points)."""
    best = math.inf
    b_sq = (b * b).sum(1)
    for i in range(0, len(a), chunk):
        block = a[i:i + chunk]
        d2 = (block * block).sum(1)[:, None] + b_sq[None] - 2 * block @ b.T
        best = min(best, float(d2.min()))
    return math.sqrt(max(best, 0.0))
