"""Counterfactual labeller benchmark: how fast it labels every proposal of a frame, and how well its
labels agree with those of the same pushes really executed by the simulated arm.

    python benchmarks/bench_labeller.py [--scenes 60] [--pushes 4] [--speed-frames 20] [--workers 2] [--seed 0]
                                        [--against REV]

Scenes: generated ones of the training family (``singulate collect``'s, seed ``--seed``). On each
frame (the start and after each executed push, ``--pushes`` at most): render and perceive, pack
the physics. Speed, on the first ``--speed-frames`` frames, with 20 cm pushes only (perception's
``lengths: [0.2]``, the proposals of the labeller before several lengths): the frames are saved
(``--frames-file``) and every proposal of them labelled by counterfactual push
(privileged/counterfactual.py) over ``--workers`` processes, by ``label_frames.py`` in a process of
its own; labels per minute of wall time, and CPU milliseconds per label (the workers' and the
process's, which load beside it does not change). ``--against REV`` labels the same frames with the
labeller of git revision REV too (a temporary worktree), in alternating rounds (``--rounds``), and
reports the speed-up and how many labels (and oracle figures) are the same. Then, apart and at
their own rate (one process), the planner's verdict on each proposal alone (a plan, or the
refusal's reason code). Agreement, with perception's own lengths: the planner plans the
proposals in the stand-in ranking's order (pushes through their segment's centroid first, as
``singulate push``) and the first with a plan is executed by the arm with physics, then
labelled from ground truth by shared/push_cnn/labels.py as the collector does; its
counterfactual label, with the plan's stance, is computed from the packed state of its frame
before it. Prints one JSON line with ``labels_per_minute``, ``executed``, ``executed_positive``,
the confusion matrix (counterfactual vs executed), ``kappa`` (Cohen's), ``positive_recall``
(executed positives the counterfactual calls positive) and ``precision``, each also by the
executed push's length; ``by_tool_path`` gives the same agreement for each way the
counterfactual can push (privileged/counterfactual.TOOL_PATHS: the planner's push line, and the
table height of collections before it), on the same executed pushes.
"""

from __future__ import annotations

import argparse
import json
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from privileged.counterfactual import TOOL_PATH, TOOL_PATHS, Counterfactual, Proposal, targets  # noqa: E402
from services.perception.config import PerceptionConfig  # noqa: E402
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


SPEED_LENGTHS = (0.2,)   # the speed frames' push lengths: the labeller's before several lengths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=int, default=60, help="generated scenes (default 60)")
    parser.add_argument("--pushes", type=int, default=4, help="executed pushes per scene at most (default 4)")
    parser.add_argument("--speed-frames", type=int, default=20, help="frames whose every proposal is labelled "
                        "for speed (default 20)")
    parser.add_argument("--workers", type=int, default=2, help="labelling processes (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="the scenes' seed (default 0)")
    parser.add_argument("--against", metavar="REV", help="also time the labeller of this git revision on the "
                        "same frames, and compare their labels")
    parser.add_argument("--rounds", type=int, default=4, help="timed rounds of each labeller, alternating (default 4)")
    parser.add_argument("--frames-file", type=Path, default=Path("runs/bench-labeller/frames.pkl"),
                        help="where the speed frames are saved (default runs/bench-labeller/frames.pkl)")
    args = parser.parse_args()
    config, sim = PlannerConfig(), Simulation()
    matrices = {path: np.zeros((2, 2), int) for path in TOOL_PATHS}   # rows: counterfactual -/+; columns: executed
    by_length: dict[float, np.ndarray] = {}
    speed_frames: list[dict] = []
    frames, verdict_s, codes = 0, 0.0, {}
    for index in range(args.scenes):
        scene = scene_for(index, args.seed)
        sim.load(scene)
        sim.settle(3.0)
        copies = {path: Counterfactual(scene, path=path) for path in TOOL_PATHS}
        for push in range(args.pushes):
            seen, physx = observe(sim, config), sim.scene.physx_system.pack()
            if len(speed_frames) < args.speed_frames:
                short = observe(sim, config, PerceptionConfig(lengths=SPEED_LENGTHS))
                speed_frames.append(saved_frame(scene, physx, short))
                began = time.perf_counter()
                for code in verdicts(short, config, push):
                    codes[code] = codes.get(code, 0) + 1
                verdict_s += time.perf_counter() - began
            frames += 1
            proposals = frame_proposals(seen)
            aims = targets(proposals, seen.seen.segments, seen.frame.labels)
            done = executed_push(sim, seen, config, copies, physx, proposals, aims, scene,
                                 request_seed(0, {"trial_id": scene["name"], "push": push, "seed": args.seed}))
            if done is None:
                break
            for path, counterfactual in done[0].items():
                matrices[path][int(counterfactual), int(done[1])] += 1
            by_length.setdefault(done[2], np.zeros((2, 2), int))[int(done[0][TOOL_PATH]), int(done[1])] += 1
        matrix = matrices[TOOL_PATH]
        print(f"{scene['name']}: {frames} frames; executed {matrix.sum()}, positive {matrix[:, 1].sum()}; "
              f"agree {np.trace(matrix)}", flush=True)
    matrix = matrices[TOOL_PATH]
    print(json.dumps({
        "benchmark": "labeller", "workers": args.workers, "frames": frames,
        **speed(speed_frames, args), "speed_lengths": list(SPEED_LENGTHS),
        "planner_verdicts_per_minute": round(60 * sum(codes.values()) / max(verdict_s, 1e-9), 1),
        "planner_verdicts": dict(sorted(codes.items(), key=lambda kv: -kv[1])),
        "executed": int(matrix.sum()), "executed_positive": int(matrix[:, 1].sum()),
        **agreement(matrix), "tool_path": TOOL_PATH,
        "by_length": {f"{100 * length:g} cm": agreement(m) | {"executed": int(m.sum())}
                      for length, m in sorted(by_length.items(), reverse=True)},
        "by_tool_path": {path: agreement(m) for path, m in matrices.items()},
    }))


def saved_frame(scene: dict, physx: bytes, seen: Observation) -> dict:
    """A speed frame as label_frames.py reads it."""
    p = seen.seen.proposals
    proposals = frame_proposals(seen)
    return {"key": scene["name"], "scene": scene, "physx": physx, "start": p.start, "direction": p.direction,
            "length": p.length, "segment": p.segment,
            "targets": targets(proposals, seen.seen.segments, seen.frame.labels)}


def speed(frames: list[dict], args: argparse.Namespace) -> dict:
    """Labels per minute on the saved frames, by label_frames.py in a process of its own; with
    ``--against``, the other revision's too, in alternating rounds, and how many labels agree."""
    args.frames_file.parent.mkdir(parents=True, exist_ok=True)
    args.frames_file.write_bytes(pickle.dumps(frames))
    here = Path(__file__).resolve().parent.parent
    trees = {"this": here}
    with tempfile.TemporaryDirectory() as tmp:
        if args.against:
            trees["against"] = Path(tmp) / "tree"
            subprocess.run(["git", "-C", str(here), "worktree", "add", "--detach", str(trees["against"]), args.against],
                           check=True, capture_output=True)
        try:
            runs = {name: [label_frames(tree, args, Path(tmp) / f"{name}-{k}.json") for k in range(args.rounds)]
                    for name, tree in trees.items()} if not args.against else _alternating(trees, args, Path(tmp))
        finally:
            if args.against:
                subprocess.run(["git", "-C", str(here), "worktree", "remove", "--force", str(trees["against"])],
                               capture_output=True)
    rates = {name: [r["labels_per_minute"] for r in done] for name, done in runs.items()}
    cpu = {name: [r["cpu_ms_per_label"] for r in done] for name, done in runs.items()}
    out = {"labelled": runs["this"][0]["labelled"], "labels_per_minute": round(float(np.mean(rates["this"])), 1),
           "labels_per_minute_rounds": [round(r, 1) for r in rates["this"]],
           "cpu_ms_per_label": round(float(np.median(cpu["this"])), 2)}
    if args.against:
        mine, theirs = runs["this"][0]["outcomes"], runs["against"][0]["outcomes"]
        out |= {"against": args.against, "against_labels_per_minute": round(float(np.mean(rates["against"])), 1),
                "against_rounds": [round(r, 1) for r in rates["against"]],
                "speed_up": round(float(np.mean(rates["this"]) / np.mean(rates["against"])), 3),
                "against_cpu_ms_per_label": round(float(np.median(cpu["against"])), 2),
                "cpu_speed_up": round(float(np.median(cpu["against"]) / np.median(cpu["this"])), 3),
                "same_labels": sum(a["label"] == b["label"] for a, b in zip(mine, theirs)),
                "same_outcomes": sum(a == b for a, b in zip(mine, theirs)), "compared": len(mine)}
    return out


def _alternating(trees: dict[str, Path], args: argparse.Namespace, tmp: Path) -> dict[str, list[dict]]:
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for k in range(args.rounds):
        for name in (("against", "this") if k % 2 == 0 else ("this", "against")):
            runs[name].append(label_frames(trees[name], args, tmp / f"{name}-{k}.json"))
            print(f"{name} round {k}: {runs[name][-1]['labels_per_minute']:.0f} labels/min", flush=True)
    return runs


def label_frames(tree: Path, args: argparse.Namespace, out: Path) -> dict:
    script = Path(__file__).resolve().parent / "label_frames.py"
    subprocess.run([sys.executable, str(script), "--frames", str(args.frames_file), "--tree", str(tree),
                    "--workers", str(args.workers), "--out", str(out)], check=True)
    return json.loads(out.read_text())


def agreement(matrix: np.ndarray) -> dict:
    """The confusion matrix (counterfactual vs executed), Cohen's kappa, recall and precision."""
    return {"confusion": {"cf_neg_exec_neg": int(matrix[0, 0]), "cf_neg_exec_pos": int(matrix[0, 1]),
                          "cf_pos_exec_neg": int(matrix[1, 0]), "cf_pos_exec_pos": int(matrix[1, 1])},
            "kappa": round(kappa(matrix), 3) if matrix.sum() else None,
            "positive_recall": round(matrix[1, 1] / max(matrix[:, 1].sum(), 1), 3),
            "precision": round(matrix[1, 1] / max(matrix[1, :].sum(), 1), 3)}


def executed_push(sim: Simulation, seen: Observation, config: PlannerConfig, copies: dict[str, Counterfactual],
                  physx: bytes, proposals: list[Proposal], aims: list[int | None], scene: dict,
                  seed: int) -> tuple[dict[str, bool], bool, float] | None:
    """Plan and execute the stand-in's first plannable proposal; its counterfactual label by
    each copy (tool path), its executed label and the proposal's length."""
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
    return counterfactual, bool(real), round(float(proposals[i].length), 4)


if __name__ == "__main__":
    main()
