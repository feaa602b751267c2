"""The Push-CNN's input: one push-centric 64 x 64 grayscale image per push proposal.

o_res = T_r(alpha) T_t(c) o (the paper's "Push Proposal Network and Input"): the frame's
over-segmented image is translated so that the push's start pixel c sits at the centre, and
rotated by the push's image angle alpha so that the push points right (+u of the input). The
encoding, in full in docs/push_cnn.md:

- a scene image is made once per frame at half resolution: 0 where there is no table (beyond
  the table's hull, or no depth), ``TABLE`` on the bare table and on segment borders (so that two
  touching segments stay apart), and ``OTHER_LOW .. OTHER_HIGH`` on segments, brighter the higher
  the pixel stands above the table (up to ``HEIGHT_RANGE``);
- every proposal samples it on a 64 x 64 grid of ``CELL`` full-resolution pixels (256 x 256
  pixels of the frame), nearest neighbour, and pixels of the pushed segment get
  ``PUSHED_LOW .. PUSHED_HIGH`` instead, by the same height scale.

All of a frame's proposals are built in one vectorised gather (``encode_frame``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from shared.geometry import back_project_pixels, project

INPUT_SIZE = 64          # px, the network's input is INPUT_SIZE x INPUT_SIZE
STRIDE = 2               # the scene image keeps every STRIDE-th frame pixel
CELL = 4                 # frame pixels per input pixel: the input covers 256 x 256 frame pixels
HEIGHT_RANGE = 0.20      # m above the table mapped onto each segment class's grey levels
OFF_TABLE = 0
TABLE = 40
OTHER_LOW, OTHER_HIGH = 80, 160
PUSHED_LOW, PUSHED_HIGH = 176, 255
ENCODING_VERSION = "1.0"  # stored with data sets and weights: inputs of another version do not mix


@dataclass(frozen=True)
class SceneImage:
    """A frame reduced for encoding: segment ids and grey levels at half resolution."""
    segments: np.ndarray    # (h, w) int32, 0 = no segment; borders are 0 too
    grey: np.ndarray        # (h, w) uint8, the scene's levels (segments as "other")
    pushed_grey: np.ndarray  # (h, w) uint8, the level of each segment pixel were its segment pushed


def _levels(low: int, high: int, height: np.ndarray) -> np.ndarray:
    return (low + (high - low) * np.clip(height / HEIGHT_RANGE, 0.0, 1.0)).round().astype(np.uint8)


def scene_image(segments: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
                table_normal: np.ndarray, table_offset: float, table_hull: np.ndarray) -> SceneImage:
    """The per-frame part of the encoding (segments (H, W) ids as perception's, depth in m)."""
    seg = np.asarray(segments)[::STRIDE, ::STRIDE].astype(np.int32)
    reduced = np.asarray(depth, dtype=np.float32)[::STRIDE, ::STRIDE]
    valid = reduced > 0          # NaN compares false: invalid too
    border = ndimage.maximum_filter(seg, size=3) != ndimage.minimum_filter(seg, size=3)
    seg = np.where(border | ~valid, 0, seg)
    on = seg > 0
    rows, cols = np.nonzero(on)  # only segment pixels need a height
    points = back_project_pixels(np.asarray(depth, dtype=np.float32), np.asarray(K, np.float64),
                                 np.asarray(T_base_camera, np.float64), rows * STRIDE, cols * STRIDE)
    height = points @ np.asarray(table_normal, np.float64) + float(table_offset)
    grey = np.where(_table_mask(seg.shape, K, T_base_camera, table_hull) & valid, TABLE, OFF_TABLE).astype(np.uint8)
    grey[rows, cols] = _levels(OTHER_LOW, OTHER_HIGH, height)
    pushed_grey = np.zeros_like(grey)
    pushed_grey[rows, cols] = _levels(PUSHED_LOW, PUSHED_HIGH, height)
    return SceneImage(seg, grey, pushed_grey)


def _table_mask(shape: tuple[int, int], K: np.ndarray, T_base_camera: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """Pixels (of the reduced image) that see the inside of the table's hull: the hull's
    corners projected into the image and filled (a plane's convex polygon stays convex)."""
    uv, z = project(np.asarray(hull, np.float64), np.asarray(K, np.float64), np.asarray(T_base_camera, np.float64))
    mask = np.zeros(shape, np.uint8)
    uv = uv[z > 1e-3] / STRIDE
    if len(uv) >= 3:
        cv2.fillConvexPoly(mask, np.rint(uv * 16).astype(np.int32), 1, shift=4)
    return mask.astype(bool)


def _offsets() -> tuple[np.ndarray, np.ndarray]:
    offsets = (np.arange(INPUT_SIZE) - (INPUT_SIZE - 1) / 2.0) * CELL
    return np.meshgrid(offsets, offsets)   # a along the push (columns), b across it (rows)


_A, _B = _offsets()


def encode(scene: SceneImage, pixels: np.ndarray, angles: np.ndarray, pushed: np.ndarray) -> np.ndarray:
    """(M, 64, 64) uint8 inputs for M proposals: start pixels (M, 2) as (u, v) of the full frame,
    image angles (M,) (perception's alpha = atan2(dv, du)) and pushed segment ids (M,)."""
    pixels = np.asarray(pixels, np.float64).reshape(-1, 2)
    angles = np.asarray(angles, np.float64).reshape(-1)
    pushed = np.asarray(pushed, np.int64).reshape(-1)
    h, w = scene.grey.shape
    cos = np.cos(angles)[:, None, None]
    sin = np.sin(angles)[:, None, None]
    # the same float64 arithmetic as the data sets were encoded with: a cell on a .5 boundary
    # rounds the same way
    cols = np.rint((pixels[:, 0, None, None] + cos * _A - sin * _B) / STRIDE).astype(np.int32)
    rows = np.rint((pixels[:, 1, None, None] + sin * _A + cos * _B) / STRIDE).astype(np.int32)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    # one gather of a packed table: segment id << 16 | pushed level << 8 | level, and a last
    # entry (0: off the table, no segment) for every cell beyond the frame
    packed = (scene.segments.astype(np.uint32) << 16) | (scene.pushed_grey.astype(np.uint32) << 8) | scene.grey
    lut = np.append(packed.ravel(), np.uint32(OFF_TABLE))
    g = lut[np.where(inside, rows * w + cols, h * w)]
    is_pushed = ((g >> 16) == pushed[:, None, None]) & (pushed[:, None, None] > 0)
    return np.where(is_pushed, g >> 8, g).astype(np.uint8)


def encode_frame(segments: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
                 table: dict, proposals: dict) -> np.ndarray:
    """Every proposal of a frame (perception's ``segments``, ``table`` and proposal columns)."""
    scene = scene_image(segments, depth, K, T_base_camera, table["normal"], table["offset"], table["hull"])
    return encode(scene, proposals["pixel"], proposals["angle"], proposals["segment"])


def as_network_input(images: np.ndarray) -> np.ndarray:
    """uint8 inputs (M, 64, 64) -> float32 (M, 1, 64, 64) in [0, 1], the network's input."""
    return (np.asarray(images, np.float32) / 255.0)[:, None]
