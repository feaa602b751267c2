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


# the input's cell offsets in full-resolution pixels: a along the push (columns), b across it (rows)
_CELLS = (np.arange(INPUT_SIZE) - (INPUT_SIZE - 1) / 2.0) * CELL
_REACH = CELL * INPUT_SIZE   # px: a start pixel this far beyond the frame sees none of it


def encode(scene: SceneImage, pixels: np.ndarray, angles: np.ndarray, pushed: np.ndarray) -> np.ndarray:
    """(M, 64, 64) uint8 inputs for M proposals: start pixels (M, 2) as (u, v) of the full frame,
    image angles (M,) (perception's alpha = atan2(dv, du)) and pushed segment ids (M,)."""
    h, w = scene.grey.shape
    # clipping a start pixel far beyond the frame keeps every cell of it beyond the frame, and
    # keeps the cells' coordinates within int32
    pixels = np.clip(np.asarray(pixels, np.float64).reshape(-1, 2), -_REACH, (max(h, w) + 1) * STRIDE + _REACH)
    angles = np.asarray(angles, np.float64).reshape(-1)
    pushed = np.asarray(pushed, np.int64).reshape(-1)
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    # u + cos a - sin b, in the order (and so with the rounding) the data sets were encoded with;
    # the terms in a vary along a row only and those in b along a column only
    cols = _grid_index((pixels[:, 0, None] + cos * _CELLS)[:, None, :] - (sin * _CELLS)[:, :, None], w)
    rows = _grid_index((pixels[:, 1, None] + sin * _CELLS)[:, None, :] + (cos * _CELLS)[:, :, None], h)
    # one gather of a packed table, segment id << 16 | pushed level << 8 | level, with a border
    # (off the table, no segment) which every cell beyond the frame reads
    packed = np.full((h + 2, w + 2), OFF_TABLE, np.uint32)
    packed[1:-1, 1:-1] = (scene.segments.astype(np.uint32) << 16) | (scene.pushed_grey.astype(np.uint32) << 8) \
        | scene.grey
    rows *= w + 2
    rows += cols
    g = packed.ravel()[rows]
    # the pushed segment's id as the table holds it; 1 << 16 (none) for 0, the border's
    mine = np.where((pushed > 0) & (pushed < 1 << 16), pushed, 1 << 16).astype(np.uint32)[:, None, None]
    return np.where((g >> 16) == mine, g >> 8, g).astype(np.uint8)


def _grid_index(coordinate: np.ndarray, size: int) -> np.ndarray:
    """Full-resolution coordinates -> the padded table's index along that axis: 0 and size + 1
    are the border (beyond the frame)."""
    coordinate /= STRIDE
    index = np.rint(coordinate, out=coordinate).astype(np.int32)
    index += 1
    return np.clip(index, 0, size + 1, out=index)


def encode_frame(segments: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
                 table: dict, proposals: dict) -> np.ndarray:
    """Every proposal of a frame (perception's ``segments``, ``table`` and proposal columns)."""
    scene = scene_image(segments, depth, K, T_base_camera, table["normal"], table["offset"], table["hull"])
    return encode(scene, proposals["pixel"], proposals["angle"], proposals["segment"])


LENGTH_SCALE = 0.2   # m: a push's length as push-cnn-2 reads it, length / LENGTH_SCALE (the longest push: 1)
LEGACY_LENGTH = 0.2  # m: the one length every collection before push lengths pushed


def as_network_input(images: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """uint8 inputs (M, 64, 64) -> float32 (M, 1, 64, 64) in [0, 1], the network's input; with
    ``lengths`` (M,) in m, (M, 2, 64, 64) whose second plane holds length / LENGTH_SCALE
    everywhere (push-cnn-2's input: so that mirroring and batching treat it as any input)."""
    x = (np.asarray(images, np.float32) / 255.0)[:, None]
    if lengths is None:
        return x
    return np.concatenate([x, length_planes(np.asarray(lengths, np.float32), x.shape[-1])], axis=1)


def length_planes(lengths: np.ndarray, size: int = INPUT_SIZE) -> np.ndarray:
    """(M,) lengths in m -> (M, 1, size, size) float32 planes of length / LENGTH_SCALE."""
    planes = np.asarray(lengths, np.float32).reshape(-1, 1, 1, 1) / np.float32(LENGTH_SCALE)
    return np.broadcast_to(planes, (len(planes), 1, size, size)).astype(np.float32)
