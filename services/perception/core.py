"""Perception's pure core: one RGB-D frame in, table, segments and push proposals out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.perception.config import PerceptionConfig
from services.perception.proposals import Proposals, make_proposals
from services.perception.segmentation import segment
from services.perception.separation import View, gaps
from services.perception.table import PerceptionError, Table, fit_table
from shared.geometry import Capsule, back_project, back_project_pixels, near_capsules, project


@dataclass(frozen=True)
class Perception:
    table: Table
    segments: np.ndarray     # (H, W) int32 full resolution, 0 = not a segment
    segment_ids: np.ndarray  # (L,) int32 ids of the segments found (before the arm mask)
    proposals: Proposals
    gaps: np.ndarray         # (k - 1,) m between the groups of points on the table (separation.py)
    object_points: np.ndarray  # (M, 3) the points counted as standing on the table, that the gaps are of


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
             config: PerceptionConfig | None = None, robot: list[Capsule] = (), seed: int | None = None) -> Perception:
    """Table, over-segmentation and proposals of one frame; ``robot`` masks the arms' links;
    ``seed`` fixes RANSAC's draws (default: the configuration's seed)."""
    config = config or PerceptionConfig()
    check_inputs(rgb, depth, K, T_base_camera)
    depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
    s = config.stride
    points = back_project(depth, K, T_base_camera, s)
    table = fit_table(points[::2, ::2], config, seed)  # the plane needs far fewer points than the segments
    valid = np.isfinite(points[..., 0])
    safe = np.where(valid[..., None], points, 0.0)
    height = np.where(valid, safe @ table.normal + table.offset, -np.inf)
    objects = valid & (height > config.min_height) & (height < config.max_height)
    rows, cols = np.nonzero(objects)  # the hull and arm tests are costly: only on the candidates
    keep = table.contains_xy(safe[rows, cols, :2])
    if robot:
        keep &= ~near_capsules(safe[rows, cols], robot, config.robot_margin)
    objects[rows, cols] = keep
    object_points = safe[objects]
    separation = gaps(object_points, View(T_base_camera[:3, 3], table.normal, table.offset))
    labels = np.zeros(objects.shape, np.int32)
    cores = np.zeros(objects.shape, np.int32)
    piece_of = np.zeros(1, np.int64)
    if keep.any():  # segment only the box around what stands on the table
        pad = 2
        r0, r1 = max(rows[keep].min() - pad, 0), rows[keep].max() + pad + 1
        c0, c1 = max(cols[keep].min() - pad, 0), cols[keep].max() + pad + 1
        box = (slice(r0, r1), slice(c0, c1))
        cores[box], labels[box], piece_of = segment(points[box], rgb[::s, ::s][box], depth[::s, ::s][box],
                                                    objects[box], config)
    # handles come from the cores: pixels on a discontinuity may belong to the neighbour
    segment_points = {int(i): points[cores == i] for i in np.unique(cores) if i > 0}

    def sees_arm(pixel: np.ndarray) -> np.ndarray:  # full-resolution pixels whose depth is on an arm
        u, v = pixel[:, 0], pixel[:, 1]
        seen = back_project_pixels(depth, K, T_base_camera, v, u)
        return near_capsules(seen, robot, config.robot_margin) & (depth[v, u] > 0)

    full = _upsample(labels, depth.shape, s)
    full[depth <= 0] = 0  # an invalid pixel is never part of a segment, at any resolution
    if robot:
        rows, cols = np.nonzero(full)
        arm = sees_arm(np.column_stack([cols, rows]))
        full[rows[arm], cols[arm]] = 0

    def hidden(spots: np.ndarray, seg: np.ndarray) -> np.ndarray:
        return hidden_by_another(spots, seg, depth, K, T_base_camera, full, piece_of, config)

    proposals = make_proposals(segment_points, table, K, T_base_camera, (depth.shape[1], depth.shape[0]),
                               config, exclude=sees_arm if robot else None, hidden=hidden)
    return Perception(table=table, segments=full, segment_ids=np.array(sorted(segment_points), np.int32),
                      proposals=proposals, gaps=separation, object_points=object_points)


def hidden_by_another(spots: np.ndarray, seg: np.ndarray, depth: np.ndarray, K: np.ndarray,
                      T_base_camera: np.ndarray, segments: np.ndarray, piece_of: np.ndarray,
                      config: PerceptionConfig) -> np.ndarray:
    """(M,) bool: which (M, 3) points the frame sees behind another object than segment ``seg[i]``'s:
    the depth at the point's pixel is nearer than the point by more than a depth jump, and that
    pixel is on a segment of another piece. A point behind its own object (the far side of what a
    handle pushes) or in view is not hidden."""
    pixel_f, z = project(spots, K, T_base_camera)
    pixel = np.rint(pixel_f).astype(np.int64)
    height, width = depth.shape
    idx = np.flatnonzero((z > 0) & (pixel[:, 0] >= 0) & (pixel[:, 0] < width)
                         & (pixel[:, 1] >= 0) & (pixel[:, 1] < height))
    u, v = pixel[idx, 0], pixel[idx, 1]
    seen, owner = depth[v, u], segments[v, u]
    nearer = (seen > 0) & (seen < z[idx] - config.depth_jump * np.maximum(z[idx], 0.3))
    out = np.zeros(len(spots), bool)
    out[idx] = nearer & (owner > 0) & (piece_of[owner] != piece_of[seg[idx]])
    return out


def _upsample(labels: np.ndarray, shape: tuple[int, int], stride: int) -> np.ndarray:
    if stride == 1:
        return labels
    big = np.repeat(np.repeat(labels, stride, axis=0), stride, axis=1)
    return np.ascontiguousarray(big[: shape[0], : shape[1]])
