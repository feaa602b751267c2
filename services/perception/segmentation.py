"""Surface-based over-segmentation of what stands on the table (after Richtsfeld et al. 2012:
pre-segmentation into smooth surface patches only).

Neighbouring pixels belong to one patch unless a discontinuity separates them: a depth jump, a
crease (their surface normals differ) or a colour edge. Patches are the 4-connected regions
between discontinuities; pixels on a discontinuity join the nearest patch, and fragments too small
to carry a push handle are dropped. Over-segmenting an object into faces is fine; the thresholds
lean towards splitting, because merging two objects into one segment is the error that matters.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.perception.config import PerceptionConfig


def surface_normals(points: np.ndarray) -> np.ndarray:
    """(h, w, 3) unit normals from central differences of an organised cloud (NaN where unknown)."""
    dx = np.full_like(points, np.nan)
    dy = np.full_like(points, np.nan)
    dx[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dy[1:-1] = points[2:] - points[:-2]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    return n


def segment(points: np.ndarray, rgb: np.ndarray, ranges: np.ndarray, mask: np.ndarray,
            config: PerceptionConfig) -> np.ndarray:
    """(h, w) int32 segment ids (0 = none, 1..L) of the ``mask`` pixels of a working-resolution frame.

    ``points`` are (h, w, 3) in any metric frame, ``ranges`` (h, w) the camera depth (to scale the
    depth-jump threshold), ``rgb`` (h, w, 3) uint8.
    """
    normals = surface_normals(points)
    smooth = np.isfinite(normals[..., 0]) & mask
    cos_jump = np.cos(config.normal_jump)
    colour = rgb.astype(np.float32)
    # a "cut" between a pixel and its right / lower neighbour
    cut_right = _cuts(points[:, :-1], points[:, 1:], normals[:, :-1], normals[:, 1:],
                      colour[:, :-1], colour[:, 1:], ranges[:, :-1], mask[:, :-1] & mask[:, 1:],
                      smooth[:, :-1] & smooth[:, 1:], cos_jump, config)
    cut_down = _cuts(points[:-1], points[1:], normals[:-1], normals[1:], colour[:-1], colour[1:],
                     ranges[:-1], mask[:-1] & mask[1:], smooth[:-1] & smooth[1:], cos_jump, config)
    interior = mask.copy()
    interior[:, :-1] &= ~cut_right
    interior[:, 1:] &= ~cut_right
    interior[:-1] &= ~cut_down
    interior[1:] &= ~cut_down
    count, labels, stats, _ = cv2.connectedComponentsWithStats(interior.astype(np.uint8), connectivity=4)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= config.min_segment_pixels)
    big = big[big > 0]
    relabel = np.zeros(count, dtype=np.int32)
    relabel[big] = np.arange(1, len(big) + 1, dtype=np.int32)
    labels = relabel[labels]
    return _grow(labels, mask, config.grow_pixels)


def _cuts(pa, pb, na, nb, ca, cb, range_a, both, smooth, cos_jump, config: PerceptionConfig) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        gap = np.linalg.norm(pa - pb, axis=-1) > config.depth_jump * np.maximum(range_a, 0.3)
        crease = smooth & ((na * nb).sum(axis=-1) < cos_jump)
        edge = np.linalg.norm(ca - cb, axis=-1) > config.colour_jump
    return both & (gap | crease | edge)


def _grow(labels: np.ndarray, mask: np.ndarray, steps: int) -> np.ndarray:
    """Give unlabelled mask pixels the label of a labelled neighbour, ``steps`` pixels deep."""
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(steps):
        todo = mask & (labels == 0)
        if not todo.any():
            break
        grown = cv2.dilate(labels.astype(np.float32), kernel).astype(np.int32)
        labels = np.where(todo, grown, labels)
    return labels
