"""Perception's pure core: one RGB-D frame in, table, segments and push proposals out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.perception.config import PerceptionConfig
from services.perception.proposals import Proposals, make_proposals
from services.perception.segmentation import segment
from services.perception.table import PerceptionError, Table, back_project, back_project_pixels, fit_table

Capsule = tuple[np.ndarray, np.ndarray, float]  # segment end points (base_footprint) and radius


@dataclass(frozen=True)
class Perception:
    table: Table
    segments: np.ndarray     # (H, W) int32 full resolution, 0 = not a segment
    segment_ids: np.ndarray  # (L,) int32 ids present in ``segments``
    proposals: Proposals


def check_inputs(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray) -> None:
    """Raise PerceptionError naming what makes a frame unusable."""
    if depth.ndim != 2 or depth.dtype != np.float32:
        raise PerceptionError(f"depth must be float32 (H, W), got {depth.dtype} {list(depth.shape)}")
    if rgb.shape != (*depth.shape, 3) or rgb.dtype != np.uint8:
        raise PerceptionError(f"rgb must be uint8 {[*depth.shape, 3]}, got {rgb.dtype} {list(rgb.shape)}")
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0 \
            or abs(K[0, 1]) > 1e-9 or not np.allclose(K[2], [0, 0, 1]):
        raise PerceptionError(f"K is not a pinhole camera matrix: {K.tolist()}")
    R = T_base_camera[:3, :3]
    if T_base_camera.shape != (4, 4) or not np.isfinite(T_base_camera).all() \
            or not np.allclose(T_base_camera[3], [0, 0, 0, 1]) or not np.allclose(R @ R.T, np.eye(3), atol=1e-4) \
            or np.linalg.det(R) < 0:
        raise PerceptionError("T_base_camera is not a rigid transform (rotation must be orthonormal, det +1)")
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise PerceptionError("no valid depth pixel (all 0 or not finite)")


def perceive(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
             config: PerceptionConfig | None = None, robot: list[Capsule] = ()) -> Perception:
    """Table, over-segmentation and proposals of one frame; ``robot`` masks the arms' links."""
    config = config or PerceptionConfig()
    check_inputs(rgb, depth, K, T_base_camera)
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    s = config.stride
    points = back_project(depth, K, T_base_camera, s)
    table, _ = fit_table(points, config)
    valid = np.isfinite(points[..., 0])
    safe = np.where(valid[..., None], points, 0.0)
    height = np.where(valid, safe @ table.normal + table.offset, -np.inf)
    objects = valid & (height > config.min_height) & (height < config.max_height)
    rows, cols = np.nonzero(objects)  # the hull test is costly: only on the candidates
    objects[rows, cols] = table.contains_xy(safe[rows, cols, :2])
    if robot:
        objects &= ~near_capsules(safe, robot, config.robot_margin)
    labels = segment(points, rgb[::s, ::s], depth[::s, ::s], objects, config)
    segment_points = {int(i): points[labels == i] for i in np.unique(labels) if i > 0}
    proposals = make_proposals(segment_points, table, K, T_base_camera,
                               (depth.shape[1], depth.shape[0]), config)
    full = _upsample(labels, depth.shape, s)
    full[depth <= 0] = 0  # an invalid pixel is never part of a segment, at any resolution
    if robot:
        # full-resolution pixels that see an arm: out of the segments, and no push starts there
        rows, cols = np.nonzero(full)
        arm = near_capsules(back_project_pixels(depth, K, T_base_camera, rows, cols), robot, config.robot_margin)
        full[rows[arm], cols[arm]] = 0
        u, v = proposals.pixel[:, 0], proposals.pixel[:, 1]
        arm = near_capsules(back_project_pixels(depth, K, T_base_camera, v, u), robot, config.robot_margin)
        proposals = proposals.select(~(arm & (depth[v, u] > 0)))
    return Perception(table=table, segments=full, segment_ids=np.array(sorted(segment_points), np.int32),
                      proposals=proposals)


def near_capsules(points: np.ndarray, capsules: list[Capsule], margin: float) -> np.ndarray:
    """(...,) bool: points within a capsule's radius + margin."""
    flat = points.reshape(-1, 3)
    near = np.zeros(len(flat), bool)
    for a, b, radius in capsules:
        ab = b - a
        t = np.clip(((flat - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        near |= np.linalg.norm(flat - (a + t[:, None] * ab), axis=1) < radius + margin
    return near.reshape(points.shape[:-1])


def _upsample(labels: np.ndarray, shape: tuple[int, int], stride: int) -> np.ndarray:
    if stride == 1:
        return labels
    big = np.repeat(np.repeat(labels, stride, axis=0), stride, axis=1)
    return np.ascontiguousarray(big[: shape[0], : shape[1]])
