"""What failed trials leave on the table: how many objects are singulated when a trial ends unsuccessfully.

    python benchmarks/failed_trials_left.py runs/exp-f5clear/exp3-cnn-dense-f3 [RUN_DIR ...]

For each run directory (``singulate bench --out``), every failed trial's recorded final poses
(the referee's ground truth, ``final_poses``) are measured as the success check does
(shared/singulation.py): an object is singulated when its surface is at least 3 cm from every
other object's. Prints one JSON line per run: failed trials by "singulated/objects" at the end,
and how many ended with exactly one touching pair left (every other object singulated).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared.scene import load_scene  # noqa: E402
from shared.singulation import SUCCESS_DISTANCE, pairwise_distances  # noqa: E402


def singulated_at_end(record: dict) -> tuple[int, int]:
    """(objects singulated, objects) by the record's final poses."""
    specs = {o["name"]: o for o in load_scene(Path(record["scene_file"]))["objects"]}
    objects = [{"name": name} | pose for name, pose in record["final_poses"].items()]
    dist = pairwise_distances(objects, specs)
    np.fill_diagonal(dist, np.inf)
    return int((dist.min(axis=1) >= SUCCESS_DISTANCE).sum()), len(objects)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    for run in args.runs:
        left, pairs, failed = Counter(), 0, 0
        for line in (run / "results.jsonl").read_text().splitlines():
            record = json.loads(line)
            if record.get("success") or not record.get("final_poses"):
                continue
            singulated, n = singulated_at_end(record)
            left[f"{singulated}/{n}"] += 1
            pairs += singulated == n - 2
            failed += 1
        print(json.dumps({"run": str(run), "failed": failed, "singulated_at_end": dict(sorted(left.items())),
                          "one_touching_pair_left": pairs}))


if __name__ == "__main__":
    main()
