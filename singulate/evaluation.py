"""Scoring perception and pushes against simulator ground truth (tests and benchmarks only: a
service never sees ground truth), and a stand-in ranking that needs none, for the planner's
tests, its benchmark and ``singulate push`` (trials use the ranker service)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.geometry import back_project, min_distance, pose_matrix, surface_points, transform_points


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


# a push "has an effect" (the planner issue's criterion) when its object moves a quarter of the
# push's length (5 cm of a 20 cm push), within this angle of the push direction
EFFECT_SHARE = 0.25
EFFECT_DISTANCE = EFFECT_SHARE * 0.2   # m, of the paper's 20 cm push
EFFECT_ANGLE = 30.0      # degrees


def push_effect(before: np.ndarray, after: np.ndarray, direction: np.ndarray) -> tuple[float, float]:
    """(distance moved in m, angle in degrees between the motion and the push) of an object's
    position before and after a push, seen from above."""
    move = np.asarray(after[:2], dtype=np.float64) - np.asarray(before[:2], dtype=np.float64)
    d = np.asarray(direction[:2], dtype=np.float64)
    distance = float(np.linalg.norm(move))
    if distance < 1e-9:
        return 0.0, 180.0
    cos = float(move @ d) / (distance * max(float(np.linalg.norm(d)), 1e-12))
    return distance, float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def centred_push_scores(proposals: dict[str, np.ndarray], segments: np.ndarray, depth: np.ndarray,
                        K: np.ndarray, T_base_camera: np.ndarray, scale: float = 0.1) -> np.ndarray:
    """A stand-in ranking (no ranker service needed): scores in [0.5, 1] (all positive), highest for
    pushes whose line passes through their segment's centroid (less spin, a straighter push)."""
    points = back_project(depth, K, T_base_camera)
    start, direction, seg = proposals["start"], proposals["direction"], proposals["segment"]
    centroids = {int(i): np.nanmean(points[segments == i], axis=0) for i in np.unique(seg)}
    scores = np.empty(len(seg))
    for k in range(len(seg)):
        rel = centroids[int(seg[k])][:2] - start[k][:2]
        d = direction[k][:2] / max(float(np.linalg.norm(direction[k][:2])), 1e-12)
        offset = abs(float(d[0] * rel[1] - d[1] * rel[0]))
        scores[k] = 1.0 - 0.5 * min(offset / scale, 1.0)
    return scores
