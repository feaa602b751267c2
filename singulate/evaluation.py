"""Scoring perception against simulator ground truth (tests and benchmarks only: a service never
sees ground truth)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.geometry import min_distance, pose_matrix, surface_points, transform_points


@dataclass(frozen=True)
class SegmentationScore:
    purity: float               # mean over segments of the share of its pixels on its main object
    segments_per_object: float
    merged: int                 # segments whose pixels are < 50% one object
    segments: int
    objects: int


def score_segments(segments: np.ndarray, labels: np.ndarray) -> SegmentationScore:
    """Compare a segment image with per-pixel ground-truth object ids (0 = no object)."""
    ids = np.unique(segments)
    ids = ids[ids > 0]
    objects = int((np.unique(labels) > 0).sum())
    purities = []
    for seg_id in ids:
        _, counts = np.unique(labels[segments == seg_id], return_counts=True)
        purities.append(counts.max() / counts.sum())
    purity = float(np.mean(purities)) if purities else 0.0
    return SegmentationScore(purity=purity, segments_per_object=len(ids) / max(objects, 1),
                             merged=int(sum(p < 0.5 for p in purities)), segments=len(ids), objects=objects)


def object_surface(spec: dict[str, Any], position: Any, quaternion: Any, spacing: float = 0.004) -> np.ndarray:
    """Points on a scene object's surface at a pose, in base_footprint."""
    return transform_points(pose_matrix(position, quaternion), surface_points(spec, spacing))


def covered_objects(starts: np.ndarray, surfaces: dict[str, np.ndarray]) -> dict[str, float]:
    """For each object, the distance from its surface to the nearest proposal start (inf if none)."""
    return {name: min_distance(starts, surface) for name, surface in surfaces.items()}
