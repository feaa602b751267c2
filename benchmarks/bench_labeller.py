"""Counterfactual labeller benchmark: how fast it labels every proposal of a frame, and how well its
labels agree with those of the same pushes really executed by the simulated arm.

    python benchmarks/bench_labeller.py [--scenes 60] [--pushes 4] [--speed-frames 20] [--workers 2] [--seed 0]

Scenes: generated ones of the training family (``singulate collect``'s, seed ``--seed``). On each
frame (the start and after each executed push, ``--pushes`` at most): render and perceive, pack
the physics. Speed, on the first ``--speed-frames`` frames: every proposal labelled by
counterfactual push (privileged/counterfactual.py) over ``--workers`` processes; labels per minute
of wall time; then, apart and at their own rate (one process), the planner's verdict on each
proposal alone (a plan, or the refusal's reason code). Agreement: the planner plans the proposals
in the stand-in ranking's order (pushes through their segment's centroid first, as ``singulate
push``) and the first with a plan is executed by the arm with physics, then labelled from ground
truth by shared/push_cnn/labels.py as the collector does; its counterfactual label, with the plan's
stance, is computed from the packed state of its frame before it. Prints one JSON line with
``labels_per_minute``, ``executed``, ``executed_positive``, the confusion matrix (counterfactual
vs executed), ``kappa`` (Cohen's), ``positive_recall`` (executed positives the counterfactual
calls positive) and ``precision``; ``by_tool_path`` gives the same agreement for each way the
counterfactual can push (privileged/counterfactual.TOOL_PATHS: the planner's push line, and
the table height of collections before it), on the same executed pushes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from privileged.counterfactual import TOOL_PATH, TOOL_PATHS, Counterfactual, Proposal, targets  # noqa: E402
from privileged.pool import LabelPool  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import Budget, plan_proposal, plan_ranked, proposal_seed  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from shared.push_cnn.labels import label_push  # noqa: E402
from shared.scene import table_top_height  # noqa: E402
from shared.seeding import request_seed  # noqa: E402
from singulate.collect import scene_for  # noqa: E402
from singulate.push_check import Observation, PushOutcome, execute, observe  # noqa: E402


def frame_proposals(seen: Observation) -> list[Proposal]:
    p = seen.seen.proposals
    return [Proposal(p.start[i], p.direction[i], float(p.length[i]), int(p.segment[i])) for i in range(len(p))]


def truth(sim: Simulation) -> list[dict]:
    return [{"name": s["spec"]["name"], "position": np.asarray(s["position"]),
             "quaternion": np.asarray(s["quaternion"])} for s in sim.object_states()]


def verdicts(seen: Observation, config: PlannerConfig, seed: int) -> list[str]:
    """The planner's verdict on each proposal of a frame alone: "plan", or its refusal's code."""
    p, out = seen.seen.proposals, []
    for i in range(len(p)):
        request = [config.request_checks]
        deadline = time.perf_counter() + config.safety_time
        plan, refusal = plan_proposal(p.start[i], p.direction[i], float(p.length[i]), seen.world, seen.joints, config,
                                      proposal_seed(seed, i), Budget(config, request, deadline))
        out.append("plan" if plan is not None else refusal.code)
    return out


def kappa(matrix: np.ndarray) -> float:
    """Cohen's kappa of a 2 x 2 confusion matrix."""
    n = matrix.sum()
    observed = np.trace(matrix) / n
    expected = float(matrix.sum(axis=0) @ matrix.sum(axis=1)) / n ** 2
    return float((observed - expected) / (1 - expected)) if expected < 1 else 1.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=60)
    parser.add_argument("--pushes", type=int, default=4, help="executed pushes per scene at most")
    parser.add_argument("--speed-frames", type=int, default=20, help="frames whose every proposal is labelled")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config, sim, pool = PlannerConfig(), Simulation(), LabelPool(args.workers)
    matrices = {path: np.zeros((2, 2), int) for path in TOOL_PATHS}   # rows: counterfactual -/+; columns: executed
    matrix = matrices[TOOL_PATH]
    labelled, label_s, frames = 0, 0.0, 0
    verdict_s, codes = 0.0, {}
    try:
        for index in range(args.scenes):
            scene = scene_for(index, args.seed)
            sim.load(scene)
            sim.settle(3.0)
            copies = {path: Counterfactual(scene, path=path) for path in TOOL_PATHS}
            for push in range(args.pushes):
                seen, physx = observe(sim, config), sim.scene.physx_system.pack()
                proposals = frame_proposals(seen)
                aims = targets(proposals, seen.seen.segments, seen.frame.labels)
                if frames < args.speed_frames and proposals:
                    began = time.perf_counter()
                    pool.label(f"{scene['name']}", scene, physx, proposals, aims, later=False)
                    label_s += time.perf_counter() - began
                    labelled += len(proposals)
                    began = time.perf_counter()
                    for code in verdicts(seen, config, push):
                        codes[code] = codes.get(code, 0) + 1
                    verdict_s += time.perf_counter() - began
                frames += 1
                done = executed_push(sim, seen, config, copies, physx, proposals, aims, scene,
                                     request_seed(0, {"trial_id": scene["name"], "push": push, "seed": args.seed}))
                if done is None:
                    break
                for path, counterfactual in done[0].items():
                    matrices[path][int(counterfactual), int(done[1])] += 1
            print(f"{scene['name']}: {frames} frames; executed {matrix.sum()}, positive {matrix[:, 1].sum()}; "
                  f"agree {np.trace(matrix)}", flush=True)
    finally:
        pool.close()
    print(json.dumps({
        "benchmark": "labeller", "workers": args.workers, "frames": frames, "labelled": labelled,
        "labels_per_minute": round(60 * labelled / max(label_s, 1e-9), 1),
        "planner_verdicts_per_minute": round(60 * sum(codes.values()) / max(verdict_s, 1e-9), 1),
        "planner_verdicts": dict(sorted(codes.items(), key=lambda kv: -kv[1])),
        "executed": int(matrix.sum()), "executed_positive": int(matrix[:, 1].sum()),
        **agreement(matrix), "tool_path": TOOL_PATH,
        "by_tool_path": {path: agreement(m) for path, m in matrices.items()},
    }))


def agreement(matrix: np.ndarray) -> dict:
    """The confusion matrix (counterfactual vs executed), Cohen's kappa, recall and precision."""
    return {"confusion": {"cf_neg_exec_neg": int(matrix[0, 0]), "cf_neg_exec_pos": int(matrix[0, 1]),
                          "cf_pos_exec_neg": int(matrix[1, 0]), "cf_pos_exec_pos": int(matrix[1, 1])},
            "kappa": round(kappa(matrix), 3) if matrix.sum() else None,
            "positive_recall": round(matrix[1, 1] / max(matrix[:, 1].sum(), 1), 3),
            "precision": round(matrix[1, 1] / max(matrix[1, :].sum(), 1), 3)}


def executed_push(sim: Simulation, seen: Observation, config: PlannerConfig, copies: dict[str, Counterfactual],
                  physx: bytes, proposals: list[Proposal], aims: list[int | None], scene: dict,
                  seed: int) -> tuple[dict[str, bool], bool] | None:
    """Plan and execute the stand-in's first plannable proposal; its counterfactual label by
    each copy (tool path), and its executed label."""
    p = seen.seen.proposals
    result = plan_ranked(p.start, p.direction, p.length, seen.scores, seen.world, seen.joints, config, seed=seed)
    if result.plan is None:
        return None
    i = int(result.index)
    as_planned = Proposal(proposals[i].start, proposals[i].direction, result.plan.length, proposals[i].segment)
    counterfactual = {path: bool(copy.label(physx, as_planned, aims[i], result.plan.stance, later=False)["label"])
                      for path, copy in copies.items()}
    before = truth(sim)
    execute(sim, seen, i, result.plan, PushOutcome(True, result, seen.world_s))
    real = label_push(before, truth(sim), {o["name"]: o for o in scene["objects"]}, table_top_height(scene), aims[i],
                      proposals[i].start, proposals[i].direction)["label"]
    return counterfactual, bool(real)


if __name__ == "__main__":
    main()
