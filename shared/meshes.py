"""Small convex meshes the project makes itself (nothing is downloaded): OBJ read/write and
generators for prisms and ellipsoids. ``scenes/meshes/*.obj`` are written by
``python -m shared.meshes`` and shipped in the repository."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) and triangle indices (M, 3) of a Wavefront OBJ (v and f lines only).
    Cached (per-frame ground truth asks for mesh extents); the arrays are read-only."""
    return _read_obj(str(path))


@lru_cache(maxsize=64)
def _read_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces = [], []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            vertices.append([float(v) for v in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            faces += [[idx[0], idx[i], idx[i + 1]] for i in range(1, len(idx) - 1)]
    v, f = np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int64)
    v.flags.writeable = f.flags.writeable = False
    return v, f


def obj_text(vertices: np.ndarray, faces: np.ndarray, digits: int = 6) -> str:
    """A Wavefront OBJ document of v and f lines, coordinates to ``digits`` decimals (m)."""
    lines = [f"v {x:.{digits}f} {y:.{digits}f} {z:.{digits}f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    Path(path).write_text(obj_text(vertices, faces))


def prism(sides: int, radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A right prism on a regular polygon, centred at the origin, axis z."""
    angles = 2 * math.pi * np.arange(sides) / sides
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    bottom = np.hstack([ring, np.full((sides, 1), -height / 2)])
    top = np.hstack([ring, np.full((sides, 1), height / 2)])
    vertices = np.vstack([bottom, top])
    faces = []
    for i in range(sides):
        j = (i + 1) % sides
        faces += [[i, j, sides + j], [i, sides + j, sides + i]]
    for i in range(1, sides - 1):
        faces += [[0, i + 1, i], [sides, sides + i, sides + i + 1]]
    return vertices, np.array(faces)


def wedge(length: float, width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A triangular prism lying on a rectangular face (a cheese wedge), centred at the origin.
    Its faces wind counter-clockwise seen from outside, as every mesh here must: the renderer
    culls back faces, and a wedge wound inward was drawn inside out (its near faces missing)."""
    tri = np.array([[-length / 2, -height / 2], [length / 2, -height / 2], [-length / 2, height / 2]])
    v = [[x, -width / 2, z] for x, z in tri] + [[x, width / 2, z] for x, z in tri]
    faces = [[0, 1, 2], [3, 5, 4], [0, 4, 1], [0, 3, 4], [1, 5, 2], [1, 4, 5], [2, 3, 0], [2, 5, 3]]
    return np.array(v, dtype=np.float64), np.array(faces)


def ellipsoid(radii: tuple[float, float, float], rings: int = 10, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    vertices = [[0.0, 0.0, -radii[2]]]
    for r in range(1, rings):
        phi = -math.pi / 2 + math.pi * r / rings
        for s in range(segments):
            th = 2 * math.pi * s / segments
            vertices.append([radii[0] * math.cos(phi) * math.cos(th),
                             radii[1] * math.cos(phi) * math.sin(th), radii[2] * math.sin(phi)])
    vertices.append([0.0, 0.0, radii[2]])
    faces, top = [], len(vertices) - 1
    for s in range(segments):
        faces.append([0, 1 + (s + 1) % segments, 1 + s])
    for r in range(rings - 2):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        for s in range(segments):
            t = (s + 1) % segments
            faces += [[a + s, a + t, b + t], [a + s, b + t, b + s]]
    last = 1 + (rings - 2) * segments
    for s in range(segments):
        faces.append([last + s, last + (s + 1) % segments, top])
    return np.array(vertices), np.array(faces)


def hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of ``points``, centred on its bounding box, its faces wound counter-clockwise
    seen from outside (see ``wedge``)."""
    from scipy.spatial import ConvexHull

    points = np.asarray(points, dtype=np.float64)
    points = points - (points.min(axis=0) + points.max(axis=0)) / 2
    shape = ConvexHull(points)
    used = np.unique(shape.simplices)
    index = {int(old): new for new, old in enumerate(used)}
    vertices, inside = points[used], points[used].mean(axis=0)
    faces = []
    for a, b, c in shape.simplices:
        face = [index[int(a)], index[int(b)], index[int(c)]]
        normal = np.cross(vertices[face[1]] - vertices[face[0]], vertices[face[2]] - vertices[face[0]])
        faces.append(face if normal @ (vertices[face[0]] - inside) > 0 else face[::-1])
    return vertices, np.array(faces)


def frustum(bottom: float, top: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A square frustum: a ``bottom`` x ``bottom`` base, a ``top`` x ``top`` top face."""
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) / 2
    return hull(np.vstack([np.hstack([corners * bottom, np.zeros((4, 1))]),
                           np.hstack([corners * top, np.full((4, 1), height)])]))


def parallelogram_prism(length: float, width: float, skew: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A prism on a parallelogram with sides ``length`` (along x) and ``width``, leaning ``skew`` rad."""
    base = np.array([[0, 0], [length, 0], [length + width * math.sin(skew), width * math.cos(skew)],
                     [width * math.sin(skew), width * math.cos(skew)]])
    return hull(np.vstack([np.hstack([base, np.zeros((4, 1))]), np.hstack([base, np.full((4, 1), height)])]))


def chamfered_box(size: tuple[float, float, float], chamfer: float) -> tuple[np.ndarray, np.ndarray]:
    """A box whose twelve edges are cut at 45 degrees, ``chamfer`` deep."""
    half, points = np.asarray(size) / 2, []
    for axis in range(3):   # each corner, pulled in along two of its three axes
        for signs in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
            corner = signs * half
            corner[[a for a in range(3) if a != axis]] -= signs[[a for a in range(3) if a != axis]] * chamfer
            points.append(corner)
    return hull(np.array(points))


def dome(radii: tuple[float, float, float], rings: int = 6, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """The upper half of an ellipsoid, on its flat face."""
    points = [[0.0, 0.0, radii[2]]]
    for r in range(rings):
        phi = math.pi / 2 * r / rings
        for s in range(segments):
            th = 2 * math.pi * s / segments
            points.append([radii[0] * math.cos(phi) * math.cos(th), radii[1] * math.cos(phi) * math.sin(th),
                           radii[2] * math.sin(phi)])
    return hull(np.array(points))


# The meshes shipped in scenes/meshes/: name -> (generator, arguments). Test family first; the
# val_ meshes are the shapes-held-out validation family's (services/simrobot/scenegen.py), which
# neither training nor the experiments use.
MESHES = {
    "test_hex_box": (prism, (6, 0.05, 0.06)),
    "test_wedge": (wedge, (0.12, 0.07, 0.06)),
    "train_oct_box": (prism, (8, 0.045, 0.07)),
    "train_tri_prism": (prism, (3, 0.055, 0.06)),
    "train_pebble": (ellipsoid, ((0.06, 0.04, 0.03),)),
    "val_frustum": (frustum, (0.09, 0.05, 0.07)),
    "val_parallelogram": (parallelogram_prism, (0.11, 0.065, 0.5, 0.05)),
    "val_pentagon": (prism, (5, 0.045, 0.08)),
    "val_chamfered_box": (chamfered_box, ((0.10, 0.07, 0.06), 0.015)),
    "val_dome": (dome, ((0.055, 0.045, 0.04),)),
}


def main() -> None:
    out = Path(__file__).resolve().parent.parent / "scenes" / "meshes"
    out.mkdir(parents=True, exist_ok=True)
    for name, (make, args) in MESHES.items():
        write_obj(out / f"{name}.obj", *make(*args))
        print(out / f"{name}.obj")


if __name__ == "__main__":
    main()
