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


def back_project(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, stride: int = 1) -> np.ndarray:
    """(h, w, 3) base_footprint points of every ``stride``-th pixel (NaN where depth is 0)."""
    rows, cols = np.mgrid[0:depth.shape[0]:stride, 0:depth.shape[1]:stride]
    points = back_project_pixels(depth, K, T_base_camera, rows.ravel(), cols.ravel()).reshape(*rows.shape, 3)
    points[depth[::stride, ::stride] <= 0] = np.nan
    return points


def back_project_pixels(depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
                        rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(N, 3) base_footprint points of the given pixels (at the camera where depth is 0)."""
    z = depth[rows, cols].astype(np.float64)
    cam = np.column_stack([(cols - K[0, 2]) * z / K[0, 0], (rows - K[1, 2]) * z / K[1, 1], z])
    return cam @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]


def project(points: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) float pixel coordinates (integers at pixel centres) and (N,) camera depth of base points."""
    T_camera_base = np.linalg.inv(T_base_camera)
    cam = points @ T_camera_base[:3, :3].T + T_camera_base[:3, 3]
    z = cam[:, 2]
    safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = np.column_stack([K[0, 0] * cam[:, 0] / safe + K[0, 2], K[1, 1] * cam[:, 1] / safe + K[1, 2]])
    return uv, z


Capsule = tuple[np.ndarray, np.ndarray, float]  # segment end points (base_footprint) and radius


def near_capsules(points: np.ndarray, capsules: list[Capsule], margin: float) -> np.ndarray:
    """(N,) bool: which of (N, 3) points lie within a capsule's radius + margin."""
    near = np.zeros(len(points), bool)
    for a, b, radius in capsules:
        reach = radius + margin
        lo, hi = np.minimum(a, b) - reach, np.maximum(a, b) + reach
        idx = np.flatnonzero(((points >= lo) & (points <= hi)).all(axis=1))  # cheap box test first
        if len(idx) == 0:
            continue
        pts, ab = points[idx], b - a
        t = np.clip(((pts - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        near[idx] |= np.linalg.norm(pts - (a + t[:, None] * ab), axis=1) < reach
    return near


def inside_convex(polygon: np.ndarray, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: points inside a counter-clockwise convex polygon, ``margin`` away from its edges."""
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    edge = b - a
    length = np.linalg.norm(edge, axis=1)
    keep = length > 1e-9
    a, edge, length = a[keep], edge[keep], length[keep]
    rel = xy[:, None, :] - a[None, :, :]
    cross = (edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]) / length[None]
    return (cross >= margin).all(axis=1)


def convex_vertices(obj: dict[str, Any], segments: int = 64) -> np.ndarray:
    """Vertices of a scene object's collision shape (convex for every shape), in its own frame.
    Cylinders are inscribed polygons: they understate the radius by r (1 - cos(pi / segments))."""
    if obj["shape"] == "box":
        half = np.asarray(obj["size"], dtype=np.float64) / 2
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        return corners * half
    if obj["shape"] == "cylinder":
        t = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
        ring = np.stack([obj["radius"] * np.cos(t), obj["radius"] * np.sin(t)], 1)
        h = obj["height"] / 2
        return np.vstack([np.column_stack([ring, np.full(segments, z)]) for z in (-h, h)])
    from shared.meshes import read_obj
    from shared.scene import mesh_path

    vertices, _ = read_obj(mesh_path(obj))
    return vertices * np.asarray(obj.get("scale", [1.0, 1.0, 1.0]))


def convex_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Exact distance between the convex hulls of two point sets (0 where they overlap).

    The distance from the origin to the Minkowski difference D = conv(a - b) is 1 / ||y|| for the
    least-distance problem min ||y|| s.t. d . y >= 1 for every d in D, which Lawson and Hanson's
    reduction solves with one non-negative least squares (Solving Least Squares Problems, ch. 23).
    """
    from scipy.optimize import nnls

    diff = (np.asarray(a, dtype=np.float64)[:, None, :] - np.asarray(b, dtype=np.float64)[None, :, :]).reshape(-1, 3)
    scale = max(float(np.abs(diff).max()), 1e-12)  # conditioning: solve in units of the largest offset
    E = np.vstack([(diff / scale).T, np.ones(len(diff))])
    f = np.array([0.0, 0.0, 0.0, 1.0])
    u, _ = nnls(E, f, maxiter=50 * E.shape[1])
    r = E @ u - f
    if abs(r[3]) < 1e-12 or np.linalg.norm(r) < 1e-12:
        return 0.0  # the constraints are inconsistent: the origin lies in D, the hulls overlap
    y = -r[:3] / r[3]
    return float(scale / np.linalg.norm(y))


def _closest_on_segment(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ab = b - a
    t = -float(a @ ab) / max(float(ab @ ab), 1e-300)
    if t <= 0.0:
        return a, a[None]
    if t >= 1.0:
        return b, b[None]
    return a + t * ab, np.stack([a, b])


def _closest_on_triangle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ericson's closest point of triangle abc to the origin (Real-Time Collision Detection 5.1.5)."""
    ab, ac = b - a, c - a
    d1, d2 = -float(ab @ a), -float(ac @ a)
    if d1 <= 0.0 and d2 <= 0.0:
        return a, a[None]
    d3, d4 = -float(ab @ b), -float(ac @ b)
    if d3 >= 0.0 and d4 <= d3:
        return b, b[None]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return a + d1 / (d1 - d3) * ab, np.stack([a, b])
    d5, d6 = -float(ab @ c), -float(ac @ c)
    if d6 >= 0.0 and d5 <= d6:
        return c, c[None]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return a + d2 / (d2 - d6) * ac, np.stack([a, c])
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b), np.stack([b, c])
    total = va + vb + vc
    if abs(total) < 1e-300:   # a degenerate triangle: the programme below decides
        return _closest_by_programme(np.stack([a, b, c]))
    return a + (vb / total) * ab + (vc / total) * ac, np.stack([a, b, c])


def _closest_in_hull(points: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """The point of conv(points) nearest the origin (None when the origin lies inside) and the
    points whose weights make it up: closed forms for up to three points, else convex_distance's
    least-distance programme."""
    if len(points) == 1:
        return points[0], points
    if len(points) == 2:
        return _closest_on_segment(points[0], points[1])
    if len(points) == 3:
        return _closest_on_triangle(points[0], points[1], points[2])
    return _closest_by_programme(points)


def _closest_by_programme(points: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    from scipy.optimize import nnls

    scale = max(float(np.abs(points).max()), 1e-12)
    E = np.vstack([(points / scale).T, np.ones(len(points))])
    u, _ = nnls(E, np.array([0.0, 0.0, 0.0, 1.0]), maxiter=50 * E.shape[1])
    r = E @ u
    r[3] -= 1.0
    if abs(r[3]) < 1e-12 or np.linalg.norm(r) < 1e-12:
        return None, points
    y = -r[:3] / r[3]
    return scale * y / float(y @ y), points[u > 0]


def gjk_distance(a: np.ndarray, b: np.ndarray, tolerance: float = 1e-9, max_iterations: int = 64) -> float:
    """``convex_distance`` by Gilbert, Johnson and Keerthi's algorithm: the closest point of the
    Minkowski difference conv(a - b) to the origin, grown from support points, never building the
    |a| x |b| difference. Stops when the duality gap (the distance minus its lower bound from the
    last support plane) is at most ``tolerance`` m, so its answer is within that of the exact one."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    x = a.mean(axis=0) - b.mean(axis=0)
    simplex = np.zeros((0, 3))
    for _ in range(max_iterations):
        w = a[np.argmin(a @ x)] - b[np.argmax(b @ x)]   # D's support point in direction -x
        norm = math.sqrt(float(x @ x))
        if simplex.shape[0] and norm - float(x @ w) / max(norm, 1e-300) <= tolerance:
            return norm
        closest, simplex = _closest_in_hull(np.vstack([simplex, w]))
        if closest is None:
            return 0.0
        if simplex.shape[0] >= 4 and float(closest @ closest) < 1e-24:
            return 0.0
        x = closest
    return math.sqrt(float(x @ x))
