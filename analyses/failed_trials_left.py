"""What failed trials leave on the table (privileged: the referee's ground-truth final poses).

How many objects are singulated when a trial ends unsuccessfully.

    python analyses/failed_trials_left.py runs/exp-f5clear/exp3-cnn-dense-f3 [RUN_DIR ...]

For each run directory (``singulate bench --out``), every failed trial's recorded final poses
(the referee's ground truth, ``final_poses``) are measured as the success check does
(shared/singulation.py): an object is singulated when its surface is at least 3 cm from every
other object's. Prints one JSON line per run: failed trials by "singulated/objects" at the end,
how many ended with exactly one touching pair left (every other object singulated), and how many
with a **stack** left: an object whose centre lies above the top of another and within that
one's footprint, seen from above (it rests on it). Beside them, how many of all the run's trials
started with a stack (the scene file's poses), and how many of those succeeded.

``--perceive`` (privileged: renders ground truth): for each trial that ended with one touching
pair left, the final poses are loaded into a simulation, rendered and perceived as perception
does, and the pair counts as **seen as one** when a segment has at least a fifth of its pixels on
each of the two objects.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from scipy.spatial import ConvexHull  # noqa: E402

from shared.geometry import convex_vertices, inside_convex, pose_matrix, transform_points  # noqa: E402
from shared.scene import load_scene  # noqa: E402
from shared.singulation import SUCCESS_DISTANCE, pairwise_distances  # noqa: E402


def rests_on(upper: dict, lower: dict, specs: dict) -> bool:
    """Whether ``upper``'s centre lies above ``lower``'s top and inside its footprint (xy)."""
    hull = transform_points(pose_matrix(lower["position"], lower["quaternion"]), convex_vertices(specs[lower["name"]]))
    footprint = hull[ConvexHull(hull[:, :2]).vertices, :2]   # counter-clockwise
    centre = np.asarray(upper["position"], np.float64)
    return bool(centre[2] > hull[:, 2].max()) and bool(inside_convex(footprint, centre[None, :2])[0])


def resting(objects: list[dict], specs: dict) -> set[int]:
    """Indices of the objects resting on another."""
    return {i for i, a in enumerate(objects) for b in objects if a is not b and rests_on(a, b, specs)}


def stacked(objects: list[dict], specs: dict) -> bool:
    return bool(resting(objects, specs))


def stacked_at_start(record: dict) -> bool:
    objects = load_scene(Path(record["scene_file"]))["objects"]
    return stacked([{"name": o["name"]} | o["pose"] for o in objects], {o["name"]: o for o in objects})


def final_state(record: dict) -> tuple[list[dict], dict, np.ndarray]:
    """The record's final objects, their specs by name, and their pairwise surface distances
    (infinite on the diagonal)."""
    specs = {o["name"]: o for o in load_scene(Path(record["scene_file"]))["objects"]}
    objects = [{"name": name} | pose for name, pose in record["final_poses"].items()]
    dist = pairwise_distances(objects, specs)
    np.fill_diagonal(dist, np.inf)
    return objects, specs, dist


def at_end(record: dict) -> tuple[int, int, bool]:
    """(objects singulated, objects, whether one rests on another) by the record's final poses."""
    objects, specs, dist = final_state(record)
    return int((dist.min(axis=1) >= SUCCESS_DISTANCE).sum()), len(objects), stacked(objects, specs)


MERGED_SHARE = 0.2   # of a segment's pixels on each of two objects: it covers both


class PairLook:
    """Re-renders a record's final poses and asks whether perception gives its touching pair one segment."""

    def __init__(self):
        from services.simrobot.sim import Simulation

        self.sim = Simulation()

    def seen_as_one(self, record: dict, pair: tuple[str, str]) -> bool:
        from services.perception.core import perceive
        from shared.robot import pr2

        scene = load_scene(Path(record["scene_file"]))
        for o in scene["objects"]:
            o["pose"] = {key: record["final_poses"][o["name"]][key] for key in ("position", "quaternion")}
        self.sim.load(scene)
        self.sim.settle(0.5)
        frame = self.sim.render()
        joints = dict(zip(frame.joint_names, frame.joint_positions.tolist()))
        segments = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera,
                            robot=pr2.arm_capsules(joints)).segments
        names = [state["spec"]["name"] for state in self.sim.object_states()]
        a, b = (names.index(name) + 1 for name in pair)   # label image: object index + 1
        for segment in np.unique(segments[segments > 0]):
            on = frame.labels[segments == segment]
            if (on == a).mean() >= MERGED_SHARE and (on == b).mean() >= MERGED_SHARE:
                return True
        return False


def touching_pair(record: dict) -> tuple[str, str]:
    """The one touching pair of a record whose other objects are all singulated."""
    objects, _, dist = final_state(record)
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    return objects[i]["name"], objects[j]["name"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--perceive", action="store_true", help="privileged: is a last touching pair seen as one?")
    args = parser.parse_args()
    look = PairLook() if args.perceive else None
    for run in args.runs:
        left, counts = Counter(), Counter()
        for line in (run / "results.jsonl").read_text().splitlines():
            record = json.loads(line)
            if stacked_at_start(record):
                counts["trials_starting_stacked"] += 1
                counts["of_them_successful"] += bool(record.get("success"))
            if record.get("success") or not record.get("final_poses"):
                continue
            singulated, n, stack_left = at_end(record)
            left[f"{singulated}/{n}"] += 1
            counts["failed"] += 1
            counts["one_touching_pair_left"] += singulated == n - 2
            counts["a_stack_left"] += stack_left
            if look is not None and singulated == n - 2:
                counts["pair_seen_as_one_segment"] += look.seen_as_one(record, touching_pair(record))
        print(json.dumps({"run": str(run), "singulated_at_end": dict(sorted(left.items()))} | dict(counts)))


if __name__ == "__main__":
    main()
