"""Procedural convex objects (issue 35): seeded draws from many shape families, of many sizes,
aspect ratios, masses and frictions, for training scenes of any convex shape.

Two generator modes, with disjoint shape families (docs/scenes.md, "Procedural convex objects"):
``convex`` for training and ``convex-val`` for validation only, written down before any network
was trained on them. Neither uses the shapes of the test family's meshes or of ``val-shapes``.
An object is a scene object (docs/scenes.md): a native box or cylinder, or a mesh whose OBJ text
is inlined (``mesh_obj``), so a scene file carries its shapes. Pure numpy and scipy, no I/O.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from shared.meshes import hull, obj_text

Points = np.ndarray   # (N, 3) m, a convex shape's corner points (its hull is the shape)

FOOTPRINT = (0.05, 0.20)     # m: the longest side of an object's footprint
ASPECT = (1.0, 3.5)          # its length over its width
MIN_WIDTH = 0.035            # m: narrower is a stick the fingers slide off
HEIGHT = (0.025, 0.13)       # m: lower than the fingers' push height (about 2 cm) cannot be pushed
DENSITY = (150.0, 1000.0)    # kg/m^3: foam to wood; the mass is density x hull volume
MASS = (0.03, 1.0)           # kg, clipped to what the arm pushes
FRICTION = (0.3, 0.9)
CYLINDER_RADIUS = (0.02, 0.065)   # m


def _size(rng: np.random.Generator) -> tuple[float, float, float]:
    """Length, width and height of a footprint: many sizes and aspect ratios."""
    length = float(rng.uniform(*FOOTPRINT))
    width = max(MIN_WIDTH, length / float(rng.uniform(*ASPECT)))
    height = float(rng.uniform(HEIGHT[0], min(HEIGHT[1], 1.6 * width)))
    return length, width, height


def _polygon(rng: np.random.Generator, sides: int, length: float, width: float, jitter: float) -> np.ndarray:
    """A convex polygon of ``sides`` corners on an ellipse of axes ``length`` x ``width``, each
    corner's angle jittered by up to ``jitter`` of a step (0: regular)."""
    steps = (np.arange(sides) + rng.uniform(-jitter, jitter, sides)) * 2 * math.pi / sides
    return np.stack([length / 2 * np.cos(steps), width / 2 * np.sin(steps)], axis=1)


def _extrude(bottom: np.ndarray, top: np.ndarray, height: float) -> Points:
    """The corners of a solid from a ``bottom`` polygon on z = 0 to a ``top`` one at ``height``."""
    return np.vstack([np.hstack([bottom, np.zeros((len(bottom), 1))]),
                      np.hstack([top, np.full((len(top), 1), height)])])


# ---------------------------------------------------------------- training shapes (convex)

def regular_prism(rng: np.random.Generator) -> Points:
    """A right prism on a regular 3-, 7-, 8-, 9-, 10- or 12-gon (not the test's hexagon nor
    val-shapes' pentagon), stretched to an aspect ratio."""
    length, width, height = _size(rng)
    ring = _polygon(rng, int(rng.choice([3, 7, 8, 9, 10, 12])), length, width, 0.0)
    return _extrude(ring, ring, height)


def irregular_prism(rng: np.random.Generator) -> Points:
    """A right prism on an irregular convex polygon of 4 to 9 corners."""
    length, width, height = _size(rng)
    ring = _polygon(rng, int(rng.integers(4, 10)), length, width, 0.35)
    return _extrude(ring, ring, height)


def tapered(rng: np.random.Generator) -> Points:
    """A frustum on a triangle, an octagon or an ellipse, its top 35-85 % of its base."""
    length, width, height = _size(rng)
    ring = _polygon(rng, int(rng.choice([3, 8, 16])), length, width, 0.0)
    return _extrude(ring, ring * float(rng.uniform(0.35, 0.85)), height)


def ramp(rng: np.random.Generator) -> Points:
    """A wedge of any proportions: a triangular prism on a rectangular face, its ridge anywhere
    from one end to the middle."""
    length, width, height = _size(rng)
    ridge = float(rng.uniform(-0.5, 0.0)) * length
    base = np.array([[-length / 2, -width / 2], [length / 2, -width / 2], [length / 2, width / 2],
                     [-length / 2, width / 2]])
    top = np.array([[ridge, -width / 2], [ridge, width / 2]])
    return _extrude(base, top, height)


def pebble(rng: np.random.Generator) -> Points:
    """A flattened ellipsoid (it must not roll away): height at most 60 % of its width."""
    length, width, _ = _size(rng)
    height = float(rng.uniform(0.025, max(0.026, 0.6 * width)))
    rings, segments = 7, 14
    points = []
    for r in range(rings + 1):
        phi = -math.pi / 2 + math.pi * r / rings
        for s in range(segments):
            th = 2 * math.pi * s / segments
            points.append([length / 2 * math.cos(phi) * math.cos(th), width / 2 * math.cos(phi) * math.sin(th),
                           height / 2 * math.sin(phi)])
    return np.array(points)


def trapezoid_bar(rng: np.random.Generator) -> Points:
    """A prism lying along x whose cross-section is a trapezoid (narrower at the top)."""
    length, width, height = _size(rng)
    top = width * float(rng.uniform(0.3, 0.8)) / 2
    section = np.array([[-width / 2, 0.0], [width / 2, 0.0], [top, height], [-top, height]])
    return np.vstack([[[x, y, z] for y, z in section] for x in (-length / 2, length / 2)])


def bevelled_block(rng: np.random.Generator) -> Points:
    """A block whose top edges are cut at any angle, like a bar of chocolate or an eraser."""
    length, width, height = _size(rng)
    cut = float(rng.uniform(0.15, 0.45)) * min(width, height)
    base = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
    shoulder = _extrude(base, base, height - cut)
    inner = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2 - cut, width / 2 - cut]
    return np.vstack([shoulder, np.hstack([inner, np.full((4, 1), height)])])


# ---------------------------------------------------------------- validation shapes (convex-val)

def rock(rng: np.random.Generator) -> Points:
    """The hull of 10 to 20 random points in a flattened ellipsoid: a stone of many facets."""
    length, width, height = _size(rng)
    directions = rng.normal(size=(int(rng.integers(10, 21)), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * rng.uniform(0.75, 1.0, (len(directions), 1)) * [length / 2, width / 2, height / 2]
    floor = points[:, 2].min()
    flat = points[:, 2] < floor + 0.25 * height   # a flat-ish underside it rests on
    points[flat, 2] = floor
    return points


def stadium(rng: np.random.Generator) -> Points:
    """A bar of soap: a prism on two half-discs joined by straight sides."""
    length, width, height = _size(rng)
    radius, half = width / 2, max(0.0, length / 2 - width / 2)
    arc = np.linspace(-math.pi / 2, math.pi / 2, 8)
    ring = np.vstack([np.stack([half + radius * np.cos(arc), radius * np.sin(arc)], 1),
                      np.stack([-half - radius * np.cos(arc), -radius * np.sin(arc)], 1)])
    return _extrude(ring, ring, height)


def gable(rng: np.random.Generator) -> Points:
    """A house: a block with a pitched roof along its length."""
    length, width, height = _size(rng)
    eaves = height * float(rng.uniform(0.4, 0.75))
    base = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
    walls = _extrude(base, base, eaves)
    ridge = np.array([[-length / 2, 0.0, height], [length / 2, 0.0, height]])
    return np.vstack([walls, ridge])


def slanted(rng: np.random.Generator) -> Points:
    """An oblique frustum: a rectangular base, a smaller top shifted toward one side."""
    length, width, height = _size(rng)
    base = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
    shrink = float(rng.uniform(0.4, 0.8))
    shift = (1 - shrink) / 2 * np.array([length, width]) * rng.uniform(-0.9, 0.9, 2)
    return _extrude(base, base * shrink + shift, height)


def barrel(rng: np.random.Generator) -> Points:
    """An upright barrel: round ends narrower than its belly."""
    length, _, height = _size(rng)
    radius = length / 2 * 0.7
    ends = radius * float(rng.uniform(0.7, 0.9))
    ring = _polygon(rng, 14, 2.0, 2.0, 0.0)
    return np.vstack([np.hstack([ring * r, np.full((len(ring), 1), z)])
                      for r, z in ((ends, 0.0), (radius, height / 2), (ends, height))])


MESH_FAMILIES: dict[str, dict[str, Callable[[np.random.Generator], Points]]] = {
    "convex": {"regular_prism": regular_prism, "irregular_prism": irregular_prism, "tapered": tapered,
               "ramp": ramp, "pebble": pebble, "trapezoid_bar": trapezoid_bar, "bevelled_block": bevelled_block},
    "convex-val": {"rock": rock, "stadium": stadium, "gable": gable, "slanted": slanted, "barrel": barrel},
}
NATIVE = {"convex": ("box", "cylinder"), "convex-val": ()}   # SAPIEN's own shapes, drawn as often as one mesh family
MODES = tuple(MESH_FAMILIES)


def object_name(mode: str, kind: str, index: int) -> str:
    """A procedural object's name, ``<mode>_<family>_<k>`` (``convex_val_rock_3``)."""
    return f"{mode.replace('-', '_')}_{kind}_{index}"


def object_family(name: str) -> str:
    """Any object's shape family from its name: its index dropped, and a procedural one's mode:
    ``convex_val_rock_3`` -> ``rock``, ``soup_can_5`` -> ``soup_can``."""
    stem, _, index = name.rpartition("_")
    stem = stem if stem and index.isdigit() else name
    prefixes = sorted((object_name(mode, "", 0).removesuffix("_0") for mode in MODES), key=len, reverse=True)
    return next((stem[len(p):] for p in prefixes if stem.startswith(p)), stem)


def _native(kind: str, rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    length, width, height = _size(rng)
    if kind == "box":
        size = [round(length, 4), round(width, 4), round(height, 4)]
        return {"shape": "box", "size": size}, length * width * height
    radius = round(float(rng.uniform(*CYLINDER_RADIUS)), 4)   # a can or a jar, not a 20 cm drum
    return {"shape": "cylinder", "radius": radius, "height": round(height, 4)}, math.pi * radius ** 2 * height


def draw_convex(mode: str, index: int, rng: np.random.Generator) -> dict[str, Any]:
    """One object of a generator mode: its shape family, size, mass (density x volume), friction
    and colour drawn from ``rng``; named ``<mode>_<family>_<index>``."""
    from scipy.spatial import ConvexHull

    if mode not in MESH_FAMILIES:
        raise ValueError(f"unknown convex generator mode {mode!r}: one of {', '.join(MODES)}")
    kinds = [*NATIVE[mode], *MESH_FAMILIES[mode]]
    kind = kinds[int(rng.integers(len(kinds)))]
    if kind in NATIVE[mode]:
        fields, volume = _native(kind, rng)
    else:
        points = MESH_FAMILIES[mode][kind](rng)
        # a triangle or a rock spans less than the size drawn: no side under the stated minimum
        extent = points.max(axis=0) - points.min(axis=0)
        points = points * np.maximum(1.0, np.array([MIN_WIDTH, MIN_WIDTH, HEIGHT[0]]) / extent)
        vertices, faces = hull(points)
        fields = {"shape": "mesh", "mesh": f"procedural/{kind}.obj", "mesh_obj": obj_text(vertices, faces, 4)}
        volume = float(ConvexHull(vertices).volume)
    mass = float(np.clip(volume * rng.uniform(*DENSITY), *MASS))
    return {"name": object_name(mode, kind, index), **fields, "mass": round(mass, 4),
            "friction": round(float(rng.uniform(*FRICTION)), 3), "color": rng.uniform(0.1, 0.95, 3).round(3).tolist()}
