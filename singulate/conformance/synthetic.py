"""Inputs the checks send: a synthetic top-down frame of two boxes on a table, a rank request
over a smaller view, and small scene documents. All built from ``shared/`` alone."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.robot import pr2
from shared.wire import Body

TABLE_Z = 0.72                    # m: the synthetic table's top in base_footprint
CAMERA_XYZ = (0.55, 0.0, 1.5)     # the synthetic camera, looking straight down
IMAGE = (320, 240, 260.0)         # width, height, focal length (px)
# the visible table's outline (counter-clockwise seen from above), for plan requests
TABLE_HULL = np.array([[0.25, -0.45, TABLE_Z], [0.85, -0.45, TABLE_Z], [0.85, 0.45, TABLE_Z],
                       [0.25, 0.45, TABLE_Z]])


@dataclass(frozen=True)
class Box:
    centre: tuple[float, float]   # m, on the table
    size: tuple[float, float]     # m, footprint along x and y
    height: float                 # m
    colour: tuple[int, int, int]

    @property
    def top(self) -> float:
        return TABLE_Z + self.height


BOXES = (Box((0.50, 0.12), (0.06, 0.06), 0.08, (200, 40, 40)),
         Box((0.52, -0.10), (0.10, 0.06), 0.05, (40, 60, 200)))


def camera() -> tuple[np.ndarray, np.ndarray]:
    """(K, T_base_camera) of the synthetic view: optical z down, image u along -y, v along -x."""
    w, h, f = IMAGE
    K = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
    T[:3, 3] = CAMERA_XYZ
    return K, T


def project(K: np.ndarray, T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (u, v) of base_footprint points: K * (T^-1 * p)."""
    R, t = T[:3, :3], T[:3, 3]
    cam = (np.asarray(points, dtype=float) - t) @ R
    pix = cam @ K.T
    return pix[:, :2] / pix[:, 2:3]


def _ground(K: np.ndarray, T: np.ndarray, height: float) -> np.ndarray:
    """(h, w, 2) base x, y where each pixel's ray meets the plane z = ``height``."""
    w, h, _ = IMAGE
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    along = rays @ T[:3, :3].T   # base-frame offset per metre of optical depth
    return T[:2, 3] + (T[2, 3] - height) * along[..., :2]


def _footprint(xy: np.ndarray, box: Box, grow: float = 0.0) -> np.ndarray:
    return ((np.abs(xy[..., 0] - box.centre[0]) <= box.size[0] / 2 + grow)
            & (np.abs(xy[..., 1] - box.centre[1]) <= box.size[1] / 2 + grow))


def bare_table(K: np.ndarray, T: np.ndarray, clearance: float = 0.03) -> np.ndarray:
    """(h, w) pixels that see the table at least ``clearance`` from every box."""
    xy = _ground(K, T, TABLE_Z)
    near = np.zeros(xy.shape[:2], bool)
    for box in BOXES:
        near |= _footprint(xy, box, clearance)
    return ~near


def synthetic_frame(frame_id: str, context: Body | None = None, valid_depth: bool = True) -> Body:
    """A singulate/frame body: the boxes' tops and the table seen from above, the PR2's joints at
    home (``valid_depth=False``: every depth pixel 0, nothing usable)."""
    w, h, _ = IMAGE
    K, T = camera()
    depth = np.full((h, w), T[2, 3] - TABLE_Z, np.float32)
    rgb = np.full((h, w, 3), 150, np.uint8)
    for box in BOXES:
        top = _footprint(_ground(K, T, box.top), box)
        depth[top], rgb[top] = T[2, 3] - box.top, box.colour
    if not valid_depth:
        depth[:] = 0.0
    joints = pr2.default_joint_positions()
    return {"frame_id": frame_id, "scene": "conformance/synthetic", "stamp": 1.0, "width": w, "height": h,
            "rgb": rgb, "depth": depth, "K": K, "T_base_camera": T, "joint_names": list(joints),
            "joint_positions": np.array(list(joints.values()), dtype=np.float64), "context": context}


def synthetic_request(m: int = 12, frame_id: str = "conformance.0000.000001", push: int = 0,
                      previous: Body | None = None, seed: int = 0) -> Body:
    """A small, valid rank request: a 96 x 64 top-down view of two box segments on a table."""
    rng = np.random.default_rng(seed)
    h, w, f = 64, 96, 80.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], dtype=float).T
    T[:3, 3] = [0.6, 0.0, 1.5]
    depth = np.full((h, w), 0.78, np.float32)
    segments = np.zeros((h, w), np.int32)
    segments[20:40, 20:40], segments[25:45, 55:75] = 1, 2
    depth[segments > 0] = 0.72
    rgb = np.full((h, w, 3), 150, np.uint8)
    angle = rng.uniform(-np.pi, np.pi, m)
    direction = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(m)])
    trial: Body = {"trial_id": "conformance", "push": push}
    if previous:
        trial["previous"] = previous
    return {
        "frame_id": frame_id, "trial": trial, "width": w, "height": h, "rgb": rgb, "depth": depth, "K": K,
        "T_base_camera": T,
        "table": {"normal": np.array([0.0, 0.0, 1.0]), "offset": -0.72,
                  "hull": np.array([[0.3, -0.4, 0.72], [0.9, -0.4, 0.72], [0.9, 0.4, 0.72], [0.3, 0.4, 0.72]])},
        "segments": segments,
        "proposals": {"pixel": rng.integers(0, [w, h], (m, 2)).astype(np.int32), "angle": angle,
                      "start": np.column_stack([rng.uniform(0.5, 0.7, m), rng.uniform(-0.1, 0.1, m),
                                                np.full(m, 0.75)]),
                      "direction": direction, "length": np.full(m, 0.2),
                      "segment": rng.integers(1, 3, m).astype(np.int32)},
    }


# ---------------------------------------------------------------- scenes (docs/scenes.md)


def _box(name: str, x: float, y: float, size: tuple[float, float, float], colour: list[float]) -> Body:
    return {"name": name, "shape": "box", "size": list(size), "mass": 0.3, "color": colour,
            "pose": {"position": [x, y, TABLE_Z + size[2] / 2], "quaternion": [1.0, 0.0, 0.0, 0.0]}}


def scene(name: str, objects: list[Body]) -> Body:
    """A scene document on the usual table (its top at ``TABLE_Z``, front edge 0.28 m ahead)."""
    return {"format": "singulate.scene", "version": "1.0", "name": name, "object_family": "test",
            "table": {"size": [0.8, 1.2], "height": TABLE_Z, "thickness": 0.04,
                      "pose": {"position": [0.68, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0]}},
            "objects": objects}


def one_box_scene() -> Body:
    return scene("conformance/one_box", [_box("box", 0.55, 0.0, (0.06, 0.06, 0.08), [0.8, 0.2, 0.2])])


def two_boxes_scene() -> Body:
    """Two boxes side by side, 1 mm apart: not singulated at the start."""
    return scene("conformance/two_boxes", [_box("box_0", 0.5, -0.0255, (0.08, 0.05, 0.09), [0.8, 0.2, 0.2]),
                                           _box("box_1", 0.5, 0.0255, (0.08, 0.05, 0.09), [0.2, 0.3, 0.8])])


def bad_scene() -> Body:
    """A scene that fails validation: a shape the format does not have."""
    doc = one_box_scene()
    doc["objects"][0]["shape"] = "sphere"
    return doc
