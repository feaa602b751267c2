"""Choosing the separation stop rule's hidden depth and gap on training piles (never on the
validation families or exp1-exp4).

    python analyses/separation_tuning.py collect OUT --weights W SCENE.json ...   # in one process
    python analyses/separation_tuning.py evaluate OUT

``collect`` runs each scene's trial in one process (singulate/inprocess.py) with the referee's
stop and a robot that never stops by itself (the "scores" rule at threshold 1e-6), and saves each
frame's points standing on the table (perception's ``object_points``), the camera, the table and
the referee's check, from the start to the first success. ``evaluate`` replays the rule on them
for every hidden depth and gap of the grid and prints one JSON line each: ``false_stop`` counts
the trials it would have stopped before the referee's first success (or on a pile never
singulated), ``seen_at_success`` the singulated trials it sees apart at that very frame. The
rule: the least errors (``false_stop`` + singulated trials not seen apart at success); ties to
the larger gap, then the smaller hidden depth. It was written after a first pass of the same
kind (other trajectories, the arms not masked from the points) had picked 3 cm and 3 cm by it,
and before these frames were collected.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from analyses.separation_stop import stop_outcome, tally  # noqa: E402
from services.orchestrator.trial import TrialSpec, run_trial  # noqa: E402
from services.perception.separation import View, gaps  # noqa: E402
from services.ranker.rankers import RankerOptions, make_ranker  # noqa: E402
from shared.protocol import groups_apart  # noqa: E402
from shared.scene import load_scene, table_top_height  # noqa: E402
from shared.singulation import check_singulation  # noqa: E402
from singulate.inprocess import InProcessPorts  # noqa: E402

HIDDEN_DEPTHS = (0.0, 0.02, 0.03, 0.04)
GAPS = (0.03, 0.035, 0.04, 0.05)


class SavingPorts(InProcessPorts):
    """In-process ports that save every frame's separation inputs with the referee's check."""

    def __init__(self, ranker, out: Path):
        super().__init__(ranker)
        self.out, self.scene, self.frame = out, None, 0

    def _save(self) -> None:
        objects, _ = self.ground_truth()
        scene = self.scene
        check = check_singulation(objects, {o["name"]: o for o in scene["objects"]}, table_top_height(scene))
        seen = self.perceived
        np.savez_compressed(self.out / f"{scene['name'].replace('/', '_')}_{self.frame:02d}.npz",
                            points=seen.object_points.astype(np.float32), camera=self.camera,
                            normal=seen.table.normal, offset=seen.table.offset, n=len(scene["objects"]),
                            success=check.success, min_distance=check.min_distance)
        self.frame += 1

    def reset(self, scene, context):
        observation = super().reset(scene, context)
        self.scene, self.frame = scene, 0
        self.camera = np.asarray(observation.frame["T_base_camera"])[:3, 3]
        self._save()
        return observation

    def execute(self, trajectory, context):
        reply, observation, timing = super().execute(trajectory, context)
        self.camera = np.asarray(observation.frame["T_base_camera"])[:3, 3]
        self._save()
        return reply, observation, timing


def collect(out: Path, weights: str, scenes: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    ports = SavingPorts(make_ranker("cnn", RankerOptions(weights=weights)), out)
    for path in scenes:
        scene = load_scene(path)
        record = run_trial(ports, TrialSpec(scene["name"], scene, stop_rule="scores", positive_threshold=1e-6))
        print(f"{scene['name']}: {record['termination']} after {record['pushes']} pushes", flush=True)


def replay(frames: dict[str, list[dict]], hidden_depth: float, gap: float) -> dict:
    outcomes = []
    for zs in frames.values():
        success = [bool(z["success"]) for z in zs]
        if success[0]:
            continue
        n = int(zs[0]["n"])
        apart = [groups_apart(gaps(z["points"].astype(np.float64), View(z["camera"], z["normal"], float(z["offset"])),
                                   hidden_depth=hidden_depth), gap) >= n for z in zs]
        outcomes.append(stop_outcome(apart, success))
    counts = tally(outcomes)
    return {"hidden_depth": hidden_depth, "gap": gap, **counts,
            "errors": counts["false_stop"] + counts["singulated"] - counts["seen_at_success"]}


def evaluate(out: Path) -> None:
    frames: dict[str, list[dict]] = defaultdict(list)
    for path in sorted(out.glob("*.npz")):
        frames[path.stem.rsplit("_", 1)[0]].append(dict(np.load(path)))
    rows = [replay(frames, depth, gap) for depth in HIDDEN_DEPTHS for gap in GAPS]
    for row in rows:
        print(json.dumps(row))
    best = min(rows, key=lambda r: (r["errors"], -r["gap"], r["hidden_depth"]))
    print(json.dumps({"chosen": {"hidden_depth": best["hidden_depth"], "gap": best["gap"]}}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect")
    c.add_argument("out", type=Path)
    c.add_argument("scenes", nargs="+")
    c.add_argument("--weights", required=True)
    e = sub.add_parser("evaluate")
    e.add_argument("out", type=Path)
    args = parser.parse_args()
    if args.command == "collect":
        collect(args.out, args.weights, args.scenes)
    else:
        evaluate(args.out)


if __name__ == "__main__":
    main()
