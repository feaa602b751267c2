"""Perception benchmark: time per 960 x 540 frame for segmentation plus proposal sampling (the
service's pure core, robot self-filter included), and its quality against simulator ground
truth over the exp1 and exp4 scenes.

    python benchmarks/bench_perception.py [--sets exp1 exp4] [--repeat 3] [--limit N]

Prints p50 / p95 time, mean segment purity, segments per object, merged segments and object
coverage (objects with a proposal start within 1.5 cm of their surface), then one line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.perception.core import perceive  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from shared.robot import pr2  # noqa: E402
from shared.scene import SCENES_ROOT, load_scene  # noqa: E402
from singulate.evaluation import covered_objects, object_surface, score_segments  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", default=["exp1", "exp4"])
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per frame")
    parser.add_argument("--limit", type=int, default=0, help="scenes per set (0: all)")
    args = parser.parse_args()

    sim = Simulation()
    times, purity, per_object, merged, covered, objects, proposals = [], [], [], 0, 0, 0, []
    for name in args.sets:
        paths = sorted((SCENES_ROOT / name).glob("*.json"))
        for path in paths[: args.limit or None]:
            sim.load(load_scene(path))
            sim.settle(3.0)
            frame = sim.render()
            robot = pr2.arm_capsules(dict(zip(frame.joint_names, frame.joint_positions.tolist())))
            for _ in range(args.repeat):
                began = time.perf_counter()
                result = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera, robot=robot)
                times.append(time.perf_counter() - began)
            score = score_segments(result.segments, frame.labels)
            purity.append(score.purity)
            per_object.append(score.segments_per_object)
            merged += score.merged
            surfaces = {s["spec"]["name"]: object_surface(s["spec"], s["position"], s["quaternion"])
                        for s in sim.object_states()}
            distance = covered_objects(result.proposals.start, surfaces)
            covered += sum(d <= 0.015 for d in distance.values())
            for obj, d in distance.items():
                if d > 0.015:
                    print(f"{path.parent.name}/{path.stem}: {obj} has no proposal within 1.5 cm "
                          f"(nearest {100 * d:.1f} cm)")
            objects += len(distance)
            proposals.append(len(result.proposals))
    ms = 1000 * np.array(times)
    figures = {
        "benchmark": "perception", "sets": args.sets, "frames": len(purity), "width": 960, "height": 540,
        "time_ms": {"p50": round(float(np.percentile(ms, 50)), 1), "p95": round(float(np.percentile(ms, 95)), 1)},
        "purity": round(float(np.mean(purity)), 4), "segments_per_object": round(float(np.mean(per_object)), 2),
        "merged_segments": merged, "objects_covered": covered, "objects": objects,
        "coverage": round(covered / max(objects, 1), 4), "proposals_mean": round(float(np.mean(proposals)), 1),
    }
    print(f"segmentation + proposals per frame: p50 {figures['time_ms']['p50']} ms, "
          f"p95 {figures['time_ms']['p95']} ms (target p50 <= 150 ms), {len(times)} runs on {len(purity)} frames")
    print(f"segment purity {figures['purity']:.3f} (>= 0.9), segments per object {figures['segments_per_object']} "
          f"(<= 6), merged segments {merged}")
    print(f"objects with a proposal within 1.5 cm: {covered} / {objects}; proposals per frame "
          f"{figures['proposals_mean']}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
