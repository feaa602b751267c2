"""The Push-CNN's input encoding (shared/push_cnn/input.py) on a synthetic top-down frame."""

import numpy as np
import pytest

from shared.push_cnn import input as pi

H, W = 200, 320
K = np.array([[200.0, 0, W / 2], [0, 200.0, H / 2], [0, 0, 1]])
# camera 1 m above the table looking straight down: u right = base +x, v down = base -y
T = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]])
HULL = np.array([[-1.0, -1.0, 0], [1.0, -1.0, 0], [1.0, 1.0, 0], [-1.0, 1.0, 0]])  # all of the view


def frame(height: float = 0.1):
    """A 10 cm tall block (segment 1) right of the centre, a second block (2) below it."""
    depth = np.ones((H, W), np.float32)
    segments = np.zeros((H, W), np.int32)
    segments[90:110, 170:200] = 1
    segments[130:150, 170:200] = 2
    depth[segments > 0] = 1.0 - height
    return segments, depth


def scene(**kw):
    segments, depth = frame(**kw)
    return pi.scene_image(segments, depth, K, T, np.array([0, 0, 1.0]), 0.0, HULL)


def mean_column_of(image: np.ndarray, low: int, high: int) -> float:
    rows, cols = np.nonzero((image >= low) & (image <= high))
    assert len(cols), "no pixels in that range"
    return float(cols.mean()), float(rows.mean())


def test_pushed_segment_lies_ahead_whatever_the_angle():
    s = scene()
    # segment 1 is right of (160, 100); segment 2 is below-right of (185, 120)
    images = pi.encode(s, np.array([[160, 100], [185, 120]]), np.array([0.0, np.pi / 2]), np.array([1, 2]))
    assert images.shape == (2, pi.INPUT_SIZE, pi.INPUT_SIZE) and images.dtype == np.uint8
    c = (pi.INPUT_SIZE - 1) / 2
    for image in images:
        col, row = mean_column_of(image, pi.PUSHED_LOW, pi.PUSHED_HIGH)
        assert col > c + 2 and abs(row - c) < 3   # ahead of the start, on the push line


def test_levels_encode_segment_class_and_height():
    s = scene(height=0.1)
    image = pi.encode(s, np.array([[160, 100]]), np.array([0.0]), np.array([1]))[0]
    values = set(np.unique(image).tolist())
    pushed = pi._levels(pi.PUSHED_LOW, pi.PUSHED_HIGH, np.array([0.1]))[0]
    other = pi._levels(pi.OTHER_LOW, pi.OTHER_HIGH, np.array([0.1]))[0]
    assert pushed in values and other in values and pi.TABLE in values
    taller = pi.encode(scene(height=0.15), np.array([[160, 100]]), np.array([0.0]), np.array([1]))[0]
    assert taller.max() > image.max()


def test_touching_segments_keep_a_border():
    segments, depth = frame()
    segments[110:130, 170:200] = 3      # fills the gap: 1, 3 and 2 now touch
    depth[segments > 0] = 0.9
    s = pi.scene_image(segments, depth, K, T, np.array([0, 0, 1.0]), 0.0, HULL)
    column = s.grey[:, 185 // pi.STRIDE]
    inside = column[90 // pi.STRIDE:150 // pi.STRIDE]
    assert (inside == pi.TABLE).sum() >= 2   # the two borders between 1|3 and 3|2


def test_outside_the_table_and_the_image_is_dark():
    segments, depth = frame()
    hull = np.array([[0.0, -1.0, 0], [1.0, -1.0, 0], [1.0, 1.0, 0], [0.0, 1.0, 0]])  # right half only
    s = pi.scene_image(segments, depth, K, T, np.array([0, 0, 1.0]), 0.0, hull)
    assert (s.grey[:, : W // pi.STRIDE // 2 - 2] == pi.OFF_TABLE).all()
    assert (s.grey[:, W // pi.STRIDE // 2 + 2:] != pi.OFF_TABLE).all()
    image = pi.encode(s, np.array([[5, 5]]), np.array([np.pi]), np.array([1]))[0]   # mostly beyond the frame
    assert (image == pi.OFF_TABLE).mean() > 0.7


def test_encode_frame_matches_per_proposal_encoding_and_handles_none():
    segments, depth = frame()
    table = {"normal": np.array([0, 0, 1.0]), "offset": 0.0, "hull": HULL}
    rng = np.random.default_rng(0)
    proposals = {"pixel": rng.integers(0, [W, H], size=(30, 2)), "angle": rng.uniform(-np.pi, np.pi, 30),
                 "segment": rng.integers(1, 3, 30).astype(np.int32)}
    together = pi.encode_frame(segments, depth, K, T, table, proposals)
    s = scene()
    for i in (0, 7, 29):
        alone = pi.encode(s, proposals["pixel"][i:i + 1], proposals["angle"][i:i + 1], proposals["segment"][i:i + 1])
        assert np.array_equal(alone[0], together[i])
    empty = {"pixel": np.zeros((0, 2), np.int32), "angle": np.zeros(0), "segment": np.zeros(0, np.int32)}
    assert pi.encode_frame(segments, depth, K, T, table, empty).shape == (0, 64, 64)


def test_network_input_is_scaled():
    x = pi.as_network_input(np.full((3, 64, 64), 255, np.uint8))
    assert x.shape == (3, 1, 64, 64) and x.dtype == np.float32 and x.max() == pytest.approx(1.0)


def reference_encode(s: pi.SceneImage, pixels: np.ndarray, angles: np.ndarray, pushed: np.ndarray) -> np.ndarray:
    """The encoding as docs/push_cnn.md defines it, cell by cell over (M, 64, 64) and in the data
    sets' float64 arithmetic: pi.encode's faster gather must give exactly this."""
    a, b = np.meshgrid(*[(np.arange(pi.INPUT_SIZE) - (pi.INPUT_SIZE - 1) / 2.0) * pi.CELL] * 2)
    cos, sin = np.cos(angles)[:, None, None], np.sin(angles)[:, None, None]
    cols = np.rint((pixels[:, 0, None, None] + cos * a - sin * b) / pi.STRIDE)
    rows = np.rint((pixels[:, 1, None, None] + sin * a + cos * b) / pi.STRIDE)
    h, w = s.grey.shape
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    r, c = np.where(inside, rows, 0).astype(int), np.where(inside, cols, 0).astype(int)
    mine = (s.segments[r, c] == pushed[:, None, None]) & (pushed[:, None, None] > 0)
    return np.where(inside, np.where(mine, s.pushed_grey[r, c], s.grey[r, c]), pi.OFF_TABLE).astype(np.uint8)


def test_encode_is_the_cell_by_cell_definition_even_far_beyond_the_frame():
    s = scene()
    rng = np.random.default_rng(3)
    near = rng.uniform(-100, [W + 100, H + 100], size=(40, 2))
    far = np.array([[-5e6, 30.0], [W + 1e9, H / 2], [W / 2, -4e5], [np.inf, 0.0], [400.0, 300.0]])
    pixels = np.concatenate([near, far, rng.integers(0, [W, H], size=(20, 2)).astype(float)])
    angles = rng.uniform(-7, 7, len(pixels))
    pushed = rng.integers(0, 3, len(pixels))
    pushed[:3] = [-1, (1 << 32) + 1, (1 << 16) + 2]   # no segment has these ids
    got = pi.encode(s, pixels, angles, pushed)
    assert np.array_equal(got, reference_encode(s, pixels, angles, pushed))
    assert (got[40:44] == pi.OFF_TABLE).all() and (got[:3] < pi.PUSHED_LOW).all()
