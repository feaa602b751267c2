"""How far apart the things on the table are, from the points alone: the gaps at which groups of
points join (single linkage), so that a robot can tell a singulated pile without ground truth.

The points are those above the table and off the arms (perception's object mask). They are
thinned to one per ``voxel``, linked into components where closer than ``link``, and components
of fewer than ``min_voxels`` (noise, slivers) are dropped. Each seen point first fills the 3 cm
behind it along its ray from the camera (``HIDDEN_DEPTH``): the part of its object the camera
cannot see, where an object behind may touch it. The minimum spanning tree over the components,
weighted by their smallest point-to-point distance, gives the gaps: with the pile
seen as k components, the k - 1 tree edges, longest first. The pile forms at least n groups each
at least t apart exactly when at least n - 1 gaps are >= t (``shared.protocol.groups_apart``).

A gap can still be wider than the true one where the closest parts are hidden deeper than that;
the stop rule's gap (``shared.protocol.SEPARATION_GAP``) was chosen on training piles for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

VOXEL = 0.005       # m
LINK = 0.015        # m: points this close are one component; gaps below it are not resolved
MIN_VOXELS = 20     # a component of fewer voxels (about 5 cm2 seen) is not counted
MAX_GAPS = 64       # the most gaps reported (the components beyond are the smallest)
HIDDEN_DEPTH = 0.03  # m behind each seen point, along its ray, that its object may fill unseen


def thin(points: np.ndarray, voxel: float = VOXEL) -> np.ndarray:
    """(M, 3) one point, the mean, per occupied voxel of the (N, 3) points."""
    if len(points) == 0:
        return np.zeros((0, 3))
    cells = np.floor(points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    key = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]   # in the cells' lexicographic order
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
    return sums / counts[:, None]


def components(points: np.ndarray, link: float = LINK, min_voxels: int = MIN_VOXELS) -> list[np.ndarray]:
    """The thinned points' components at ``link``, the small ones dropped, biggest first."""
    if len(points) == 0:
        return []
    pairs = cKDTree(points).query_pairs(link, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    _, label = connected_components(graph, directed=False)
    sizes = np.bincount(label)
    kept = [k for k in np.argsort(-sizes, kind="stable") if sizes[k] >= min_voxels]
    return [points[label == k] for k in kept]


@dataclass(frozen=True)
class View:
    """Where the points were seen from, and the table under them: what lies behind a seen point,
    along its ray from the camera, is hidden, and may be more of the object."""
    camera: np.ndarray         # (3,) the camera's position, base_footprint
    normal: np.ndarray         # (3,) the table plane's unit normal, up
    offset: float              # normal . p + offset is a point's height above the table


def with_hidden_depth(points: np.ndarray, view: View, depth: float = HIDDEN_DEPTH, step: float = 0.01) -> np.ndarray:
    """The points and, behind each along its ray from the camera, points every ``step`` up to
    ``depth`` further (those above the table): the room each object seen may fill unseen."""
    ray = points - view.camera
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
    more = [points]
    for d in np.arange(step, depth + 1e-9, step):
        behind = points + d * ray
        more.append(behind[behind @ view.normal + view.offset > 0.0])
    return np.concatenate(more)


def gaps(points: np.ndarray, view: View | None = None, voxel: float = VOXEL, link: float = LINK,
         min_voxels: int = MIN_VOXELS, most: int = MAX_GAPS, hidden_depth: float = HIDDEN_DEPTH) -> np.ndarray:
    """(k - 1,) float64 m: the single-linkage gaps between the components of the (N, 3) points
    above the table, longest first (empty for fewer than two components). With the ``view``, each
    point also fills ``hidden_depth`` behind it (``with_hidden_depth``): two objects whose contact
    the camera cannot see, one behind the other, are not told apart."""
    seen = thin(points, voxel)
    if view is not None and len(seen) and hidden_depth > 0:
        seen = thin(with_hidden_depth(seen, view, hidden_depth), voxel)
    parts = components(seen, link, min_voxels)[: most + 1]
    k = len(parts)
    if k < 2:
        return np.zeros(0)
    trees = [cKDTree(p) for p in parts]
    distance = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            small, big = (i, j) if len(parts[i]) <= len(parts[j]) else (j, i)
            distance[i, j] = float(trees[big].query(parts[small], k=1)[0].min())
    return np.sort(spanning_tree_edges(distance))[::-1]


def spanning_tree_edges(distance: np.ndarray) -> np.ndarray:
    """(k - 1,) the edge lengths of a minimum spanning tree of the complete graph whose (i, j), i < j,
    entries ``distance`` holds (Kruskal: k is small; zero lengths are edges too)."""
    k = len(distance)
    i, j = np.triu_indices(k, 1)
    root = list(range(k))

    def find(a: int) -> int:
        while root[a] != a:
            root[a] = root[root[a]]
            a = root[a]
        return a

    edges = []
    for e in np.argsort(distance[i, j], kind="stable"):
        a, b = find(int(i[e])), find(int(j[e]))
        if a != b:
            root[a] = b
            edges.append(distance[i[e], j[e]])
    return np.array(edges, np.float64)
