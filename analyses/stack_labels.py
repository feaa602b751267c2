"""Pushes on the top object of a stack: the counterfactual labeller's labels, by tool path, against
the same pushes planned and executed by the arm (privileged: reads ground truth).

    python analyses/stack_labels.py [--set exp3] [--scenes 20]

For each scene of the set whose start has a stack (an object resting on another, as
``failed_trials_left.py`` tells it), the start frame is rendered and perceived; every proposal on
a top object is labelled by counterfactual push with each tool path of
``privileged/counterfactual.TOOL_PATHS`` (the planner's push line, and the table height of the
collections made before it), then planned alone and, where it has a plan, executed by the arm
from the same start and labelled from ground truth as the collector does. Prints one JSON line
per scene and a last one with the confusion matrices (counterfactual vs executed) by tool path.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_labeller import agreement, frame_proposals, truth  # noqa: E402
from failed_trials_left import resting  # noqa: E402

from privileged.counterfactual import TOOL_PATHS, Counterfactual, targets  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import PlanResult, plan_proposal, proposal_seed  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from shared.push_cnn.labels import label_push  # noqa: E402
from shared.scene import SCENES_ROOT, load_scene, table_top_height  # noqa: E402
from singulate.push_check import PushOutcome, execute, observe  # noqa: E402


def start(sim: Simulation, scene: dict) -> None:
    sim.load(scene)
    sim.settle(3.0)


def scene_pushes(sim: Simulation, scene: dict, config: PlannerConfig, matrices: dict[str, np.ndarray]) -> dict:
    """Every top-object proposal of the scene's start frame, counted into ``matrices``."""
    specs = {o["name"]: o for o in scene["objects"]}
    start(sim, scene)
    on_top = resting(truth(sim), specs)
    line = {"scene": scene["name"], "tops": len(on_top), "proposals": 0, "planned": 0}
    if not on_top:
        return line
    seen, physx = observe(sim, config), sim.scene.physx_system.pack()
    proposals = frame_proposals(seen)
    aims = targets(proposals, seen.seen.segments, seen.frame.labels)
    copies = {path: Counterfactual(scene, path=path) for path in TOOL_PATHS}
    p = seen.seen.proposals
    for i, proposal in enumerate(proposals):
        if aims[i] not in on_top:
            continue
        line["proposals"] += 1
        plan, _ = plan_proposal(p.start[i], p.direction[i], float(p.length[i]), seen.world, seen.joints, config,
                                proposal_seed(0, i))
        if plan is None:
            continue
        line["planned"] += 1
        labels = {path: bool(copy.label(physx, proposal, aims[i], plan.stance, later=False)["label"])
                  for path, copy in copies.items()}
        start(sim, scene)
        before = truth(sim)
        execute(sim, seen, i, plan, PushOutcome(True, PlanResult(None, None), seen.world_s))
        real = label_push(before, truth(sim), specs, table_top_height(scene), aims[i], p.start[i], p.direction[i])
        for path, label in labels.items():
            matrices[path][int(label), int(real["label"])] += 1
    return line


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--set", default="exp3", help="a scene set under scenes/ (default exp3)")
    parser.add_argument("--scenes", type=int, default=20, help="its first N scenes")
    args = parser.parse_args()
    config, sim = PlannerConfig(), Simulation()
    matrices = {path: np.zeros((2, 2), int) for path in TOOL_PATHS}
    for path in sorted((SCENES_ROOT / args.set).glob("*.json"))[: args.scenes]:
        print(json.dumps(scene_pushes(sim, load_scene(path), config, matrices)), flush=True)
    first = next(iter(matrices.values()))
    print(json.dumps({"benchmark": "stack_labels", "set": args.set, "executed": int(first.sum()),
                      "executed_positive": int(first[:, 1].sum()),
                      "by_tool_path": {path: agreement(m) for path, m in matrices.items()}}))


if __name__ == "__main__":
    main()
