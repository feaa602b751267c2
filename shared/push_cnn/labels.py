"""The labeller: a push's binary label from simulator ground truth, by the four criteria the
paper's expert used (its Fig. "training data"). Pure functions, no I/O.

A push is positive when all of these hold (thresholds in ``LabelRules``, docs/push_cnn.md):
1. the pushed object got singulated: afterwards it is at least ``singulated`` from every other
   object (surface distance, as the referee measures it) and still on the table;
2. the push did not move several objects: no other object moved more than ``moved``;
3. the push was close to the object's centre of mass: the centre lies within ``com_offset`` of
   the push line, seen from above;
4. the pushed object was not already singulated before the push.
The pushed object is the one most of the pushed segment's pixels see (at least ``min_share``
of them); a segment on no object (or on the robot) makes the push negative.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from shared.singulation import FALLEN_DEPTH, SUCCESS_DISTANCE, pairwise_distances
from shared.wire import Body

# how a counterfactual push is made (privileged/counterfactual.py), recorded in dense collections:
# the planner's push line since TOOL_PATH; "table-height" before it (fingers down, 1.2 cm up, always),
# kept to measure what the change did (analyses/stack_labels.py)
TOOL_PATH = "planner-push-line"
OLD_TOOL_PATH = "table-height"
TOOL_PATHS = (TOOL_PATH, OLD_TOOL_PATH)


def collection_tool_path(collection: Body) -> str | None:
    """A collection.json's counterfactual tool path: recorded, else the old one for a dense
    collection made before it was recorded, None for one without dense labels."""
    return collection.get("counterfactual_tool_path", OLD_TOOL_PATH if collection.get("dense") else None)


@dataclass(frozen=True)
class LabelRules:
    singulated: float = SUCCESS_DISTANCE   # m, criteria 1 and 4 (the success check's 3 cm)
    moved: float = 0.02                    # m an object's centre may move and still count as unmoved
    com_offset: float = 0.03               # m from the push line to the object's centre
    min_share: float = 0.5                 # of the segment's pixels on its object


def pushed_object(segments: np.ndarray, labels: np.ndarray, segment: int, min_share: float) -> tuple[int | None, float]:
    """(index of the object the segment lies on, or None; the share of its pixels on it), from
    the ground-truth label image (object index + 1 per pixel, 0 none, -1 robot)."""
    on = labels[segments == segment]
    if on.size == 0:
        return None, 0.0
    ids, counts = np.unique(on, return_counts=True)
    best = int(np.argmax(counts))
    share = float(counts[best] / on.size)
    return (int(ids[best]) - 1 if ids[best] > 0 and share >= min_share else None), round(share, 4)


def _nearest_other(dist: np.ndarray, i: int) -> float:
    others = np.delete(dist[i], i)
    return float(others.min()) if others.size else float("inf")


def label_push(before: list[Body], after: list[Body], specs: dict[str, Body], table_top: float, target: int | None,
               start: np.ndarray, direction: np.ndarray, rules: LabelRules = LabelRules(),
               distances: tuple[np.ndarray, np.ndarray] | None = None) -> Body:
    """The label and every criterion's value for one push. ``before``/``after``: ground-truth
    objects (name, position, quaternion) in the same order; ``target``: the pushed object's index;
    ``distances``: their pairwise surface distances before and after, when already known."""
    if target is None:
        return {"label": False, "object": None, "failed": ["on_an_object"]}
    name = before[target]["name"]
    if distances is None:
        distances = pairwise_distances(before, specs), pairwise_distances(after, specs)
    d_before, d_after = _nearest_other(distances[0], target), _nearest_other(distances[1], target)
    on_table = float(after[target]["position"][2]) >= table_top - FALLEN_DEPTH
    moves = [float(np.linalg.norm(np.subtract(a["position"], b["position"]))) for b, a in zip(before, after)]
    others_moved = [before[j]["name"] for j, m in enumerate(moves) if j != target and m > rules.moved]
    d = np.asarray(direction, np.float64)[:2]
    d = d / max(np.linalg.norm(d), 1e-12)
    rel = np.asarray(before[target]["position"], np.float64)[:2] - np.asarray(start, np.float64)[:2]
    com_offset = abs(float(d[0] * rel[1] - d[1] * rel[0]))
    criteria = {
        "singulated": bool(d_after >= rules.singulated and on_table),
        "one_object_moved": not others_moved,
        "near_centre": com_offset <= rules.com_offset,
        "not_already_singulated": bool(d_before < rules.singulated),
    }
    failed = [c for c, ok in criteria.items() if not ok]
    return {
        "label": not failed, "object": name, "criteria": criteria, "failed": failed,
        "distance_before": round(d_before, 5) if np.isfinite(d_before) else None,
        "distance_after": round(d_after, 5) if np.isfinite(d_after) else None,
        "on_table": on_table, "moved": round(moves[target], 5), "others_moved": others_moved,
        "com_offset": round(com_offset, 5),
    }


def rules_document(rules: LabelRules = LabelRules()) -> Body:
    return asdict(rules)
