"""Pictures of perception output for people: segment colours and proposal arrows (BGR, for cv2)."""

from __future__ import annotations

import cv2
import numpy as np

from shared.viz import arrow_vectors


def segment_colours(count: int) -> np.ndarray:
    """(count + 1, 3) uint8 BGR: black for 0, then well-separated hues, the same on every run."""
    hues = (np.arange(count) * 0.618033988749895) % 1.0
    hsv = np.stack([hues * 179, np.full(count, 200), np.full(count, 230)], axis=1).astype(np.uint8)
    bgr = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2BGR)[0]
    return np.vstack([np.zeros((1, 3), np.uint8), bgr])


def draw_segments(segments: np.ndarray) -> np.ndarray:
    return segment_colours(int(segments.max(initial=0)))[segments]


def draw_overlay(rgb: np.ndarray, segments: np.ndarray, pixel: np.ndarray, angle: np.ndarray,
                 segment: np.ndarray) -> np.ndarray:
    """The colour image, segments tinted over it, each proposal an arrow from its start pixel."""
    colours = segment_colours(int(segments.max(initial=0)))
    image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    tint = colours[segments]
    on = segments > 0
    image[on] = (0.55 * image[on] + 0.45 * tint[on]).astype(np.uint8)
    for (u, v), (du, dv), s in zip(pixel.tolist(), arrow_vectors(angle).tolist(), segment.tolist()):
        tip = (int(round(u + du)), int(round(v + dv)))
        colour = tuple(int(c) for c in colours[s]) if s < len(colours) else (255, 255, 255)
        cv2.arrowedLine(image, (u, v), tip, (0, 0, 0), 3, cv2.LINE_AA, tipLength=0.3)
        cv2.arrowedLine(image, (u, v), tip, colour, 1, cv2.LINE_AA, tipLength=0.3)
    return image
