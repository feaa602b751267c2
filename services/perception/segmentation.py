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
    n = np.empty_like(points)  # the cross product, written out: np.cross is several times slower
    n[..., 0] = dx[..., 1] * dy[..., 2] - dx[..., 2] * dy[..., 1]
    n[..., 1] = dx[..., 2] * dy[..., 0] - dx[..., 0] * dy[..., 2]
    n[..., 2] = dx[..., 0] * dy[..., 1] - dx[..., 1] * dy[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.sqrt((n * n).sum(axis=-1, keepdims=True))
    return n


def segment(points: np.ndarray, rgb: np.ndarray, ranges: np.ndarray, mask: np.ndarray,
            config: PerceptionConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, w) int32 segment ids (0 = none, 1..L) of the ``mask`` pixels of a working-resolution frame:
    the segments' cores (no pixel on a discontinuity), and the cores grown over the discontinuities;
    and (L + 1,) the piece of each segment id (segments of one piece belong to one surface with no
    depth gap or colour edge between them: one object, or objects touching flush).

    ``points`` are (h, w, 3) in any metric frame, ``ranges`` (h, w) the camera depth (to scale the
    depth-jump threshold), ``rgb`` (h, w, 3) uint8.
    """
    normals = surface_normals(points)
    # a normal is trusted only where its whole stencil lies on the mask: one taken across the
    # outline mixes in the table behind and would cut thin strips of an object to pieces
    smooth = np.isfinite(normals[..., 0]) & mask
    smooth[:, 1:-1] &= mask[:, :-2] & mask[:, 2:]
    smooth[1:-1] &= mask[:-2] & mask[2:]
    cos_jump = np.cos(config.normal_jump)
    colour = rgb.astype(np.float32)
    # cuts between a pixel and its right / lower neighbour: (depth gap or colour edge, crease)
    hard_right, crease_right = _cuts(points[:, :-1], points[:, 1:], normals[:, :-1], normals[:, 1:],
                                     colour[:, :-1], colour[:, 1:], ranges[:, :-1], mask[:, :-1] & mask[:, 1:],
                                     smooth[:, :-1] & smooth[:, 1:], cos_jump, config)
    hard_down, crease_down = _cuts(points[:-1], points[1:], normals[:-1], normals[1:], colour[:-1], colour[1:],
                                   ranges[:-1], mask[:-1] & mask[1:], smooth[:-1] & smooth[1:], cos_jump, config)
    patches = _regions(mask, hard_right | crease_right, hard_down | crease_down)
    # pieces: regions bounded by depth gaps and colour edges only (an object, or the visible part
    # of one). A patch too small to carry handles joins the biggest patch of its piece; a piece
    # made only of small patches (an object peeking out behind others) becomes one segment.
    pieces = _regions(mask, hard_right, hard_down)
    core, piece_of = _merge_small(patches, pieces, config)
    return core, _grow(core, mask, config.grow_pixels), piece_of


def _regions(mask: np.ndarray, cut_right: np.ndarray, cut_down: np.ndarray) -> np.ndarray:
    """4-connected regions of the mask pixels that touch no cut (0 = a cut or off the mask)."""
    interior = mask.copy()
    interior[:, :-1] &= ~cut_right
    interior[:, 1:] &= ~cut_right
    interior[:-1] &= ~cut_down
    interior[1:] &= ~cut_down
    return cv2.connectedComponents(interior.astype(np.uint8), connectivity=4)[1]


def _merge_small(patches: np.ndarray, pieces: np.ndarray, config: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Segment ids 1..L: big patches, small patches folded into their piece's biggest patch; and
    the piece of each segment id."""
    n_patches, n_pieces = int(patches.max()) + 1, int(pieces.max()) + 1
    area = np.bincount(patches.ravel(), minlength=n_patches)
    big = area >= config.min_segment_pixels
    big[0] = False
    # the piece each patch lies in (patches never straddle pieces: piece cuts are patch cuts)
    on = patches > 0
    piece_of = np.zeros(n_patches, np.int64)
    piece_of[patches[on]] = pieces[on]
    # biggest big patch of every piece
    target = np.zeros(n_pieces, np.int64)
    order = np.argsort(np.where(big, area, -1))  # ascending: the biggest one is written last
    order = order[big[order]]
    target[piece_of[order]] = order
    piece_area = np.bincount(pieces.ravel(), minlength=n_pieces)
    new_id = np.zeros(n_patches, np.int32)
    new_id[big] = np.arange(1, int(big.sum()) + 1)
    next_id = int(big.sum()) + 1
    for patch in np.flatnonzero(~big[1:]) + 1:
        piece = piece_of[patch]
        if piece == 0:
            continue
        if target[piece] > 0:
            new_id[patch] = new_id[target[piece]]
        elif piece_area[piece] >= config.min_piece_pixels:
            target[piece] = patch  # the first small patch of an all-small piece names it
            new_id[patch] = next_id
            next_id += 1
    piece_of_segment = np.zeros(next_id, np.int64)
    piece_of_segment[new_id] = piece_of  # a segment's patches all lie in its piece
    piece_of_segment[0] = 0
    return new_id[patches], piece_of_segment


def _cuts(pa, pb, na, nb, ca, cb, range_a, both, smooth, cos_jump,
          config: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(invalid="ignore"):
        gap = np.sqrt(((pa - pb) ** 2).sum(axis=-1)) > config.depth_jump * np.maximum(range_a, 0.3)
        crease = smooth & ((na * nb).sum(axis=-1) < cos_jump)
        edge = np.sqrt(((ca - cb) ** 2).sum(axis=-1)) > config.colour_jump
    return both & (gap | edge), both & crease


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
