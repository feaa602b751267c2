"""Plans for the pushes that matter: how often the one-push oracle's favourite proposal can be made.

    python benchmarks/bench_favourites.py [--exp4 10] [--generated 20] [--pushes 2] [--workers 2]
                                          [--seed 0] [--config FILE] [--reuse] [--frames-file FILE]

Frames: the start frame of the first ``--exp4`` scenes of exp4 and of ``--generated`` generated
8-object piles of the training family (seeded by ``--seed``), and the frames after one and after
two pushes (``--pushes``). Each push is the favourite of the frame before, made by the
counterfactual gripper (no arm and no planner, so the frames do not depend on the executor under
test) and seen as a trial sees its next frame: simrobot's simulation renders the state, arms
home, and perception proposes on it (privileged/lookahead.py). On each frame every proposal is
ranked by the one-push oracle (``oracle_score`` of its counterfactual outcome; the planner is
never asked), ties by proposal index. Then its top 1 and its top 3 are planned, each alone, as
the planner service plans a request (its settings, ``--config`` overriding them, and seeding).

Prints progress, then one JSON line: ``frames``, ``proposals_per_frame`` (mean, min, max),
``favourite_plan_rate`` (the share of frames whose top proposal has a plan), ``top3_plan_rate``
(the share with a plan for at least one of its top 3), ``favourite_refusals`` and
``top3_refusals`` (reason codes), both rates by the favourite's length and by frame (start,
after one push, after two), ``positive_favourites`` (frames whose favourite scores >= 0.5) and
the wall time. The frames and the oracle's scores are saved (``--frames-file``); ``--reuse``
plans the saved frames again (seen again from their poses: the same images, the same proposals)
without ranking them again, for working on the executor.
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from privileged.counterfactual import Counterfactual  # noqa: E402
from privileged.lookahead import Seen, Sight, pushed  # noqa: E402
from privileged.oracle import oracle_score  # noqa: E402
from privileged.pool import LabelPool  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import plan_ranked  # noqa: E402
from services.planner.world import build_world  # noqa: E402
from services.simrobot.scenegen import generate_scene  # noqa: E402
from shared.robot import pr2  # noqa: E402
from shared.scene import SCENES_ROOT, load_scene  # noqa: E402
from shared.seeding import request_seed  # noqa: E402
from shared.settings import settings_from_yaml  # noqa: E402

TOP = 3


def scenes(exp4: int, generated: int, seed: int) -> list[dict]:
    shipped = [load_scene(p) for p in sorted((SCENES_ROOT / "exp4").glob("*.json"))[:exp4]]
    made = [generate_scene(f"favourites-{seed}/{i:03d}", 8, "train", seed=7_000_000 + 1000 * seed + i)
            for i in range(generated)]
    return shipped + made


def oracle_scores(pool: LabelPool, state: Seen) -> np.ndarray:
    if not state.proposals:
        return np.zeros(0)
    outcomes = pool.label(state.scene["name"], state.scene, state.physx, state.proposals,
                          state.targets)
    return np.array([oracle_score(o, len(state.scene["objects"])) for o in outcomes])


def make_frames(args: argparse.Namespace, sight: Sight) -> list[dict]:
    """Every frame with its oracle scores: start, then the favourite pushed, ``--pushes`` times."""
    pool, frames = LabelPool(args.workers), []
    try:
        for scene in scenes(args.exp4, args.generated, args.seed):
            state, copy = sight.start(scene), Counterfactual(scene)
            for k in range(args.pushes + 1):
                scores = oracle_scores(pool, state)
                frames.append({"scene": scene, "push": k, "objects": state.objects, "physx": state.physx,
                               "scores": scores, "proposals": len(state.proposals)})
                print(f"{scene['name']} frame {k}: {len(scores)} proposals, best {scores.max(initial=0):.2f}",
                      flush=True)
                if k == args.pushes or not len(scores):
                    break
                best = int(np.argsort(-scores, kind="stable")[0])
                after, physx = pushed(copy, state.physx, state.proposals[best])
                state = sight.look(scene, after, physx, {"trial_id": scene["name"], "push": k + 1})
    finally:
        pool.close()
    return frames


def plan_top(sight: Sight, frame: dict, config: PlannerConfig) -> list[tuple[int, str, float]]:
    """(proposal, "plan" or the refusal's code, its length) for the frame's top proposals."""
    context = {"trial_id": frame["scene"]["name"], "push": frame["push"]}
    state = sight.look(frame["scene"], frame["objects"], frame["physx"], context)
    if len(state.proposals) != frame["proposals"]:
        raise RuntimeError(f"{context}: {len(state.proposals)} proposals seen again, {frame['proposals']} saved")
    f, seen = state.frame, state.seen
    joints = dict(zip(f.joint_names, f.joint_positions.tolist()))
    world = build_world(f.depth, f.K, f.T_base_camera, seen.table.normal, seen.table.offset, seen.table.hull,
                        pr2.reported_arm_capsules(joints), config)
    seed = request_seed(config.seed, context | {"seed": 0})
    p, out = seen.proposals, []
    for i in np.argsort(-frame["scores"], kind="stable")[:TOP]:
        alone = np.zeros(len(p))
        alone[i] = 1.0
        result = plan_ranked(p.start, p.direction, p.length, alone, world, joints, config, seed=seed)
        verdict = "plan" if result.plan is not None else (result.attempts[0].code if result.attempts else "none")
        out.append((int(i), verdict, round(float(p.length[i]), 4)))
    return out


def report(frames: list[dict], verdicts: list[list[tuple[int, str, float]]], wall: float) -> dict:
    counts = [f["proposals"] for f in frames]
    top1 = [v[0][1] == "plan" for v in verdicts if v]
    top3 = [any(x[1] == "plan" for x in v) for v in verdicts if v]
    by_length: dict[str, list[bool]] = {}
    by_frame: dict[str, list[bool]] = {}
    for f, v in zip(frames, verdicts):
        if v:
            by_length.setdefault(f"{100 * v[0][2]:g} cm", []).append(v[0][1] == "plan")
            by_frame.setdefault(f"after {f['push']} pushes", []).append(v[0][1] == "plan")
    return {
        "benchmark": "favourites", "frames": len(frames),
        "proposals_per_frame": {"mean": round(float(np.mean(counts)), 1), "min": min(counts), "max": max(counts)},
        "favourite_plan_rate": round(float(np.mean(top1)), 4), "top3_plan_rate": round(float(np.mean(top3)), 4),
        "favourite_refusals": dict(Counter(v[0][1] for v in verdicts if v and v[0][1] != "plan").most_common()),
        "top3_refusals": dict(Counter(x[1] for v in verdicts for x in v if x[1] != "plan").most_common()),
        "favourite_plan_rate_by_length": {k: [round(float(np.mean(x)), 4), len(x)] for k, x in by_length.items()},
        "favourite_plan_rate_by_frame": {k: [round(float(np.mean(x)), 4), len(x)] for k, x in sorted(by_frame.items())},
        "positive_favourites": sum(float(f["scores"].max(initial=0)) >= 0.5 for f in frames),
        "wall_s": round(wall, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--exp4", type=int, default=10, help="exp4 scenes, the first N (default 10)")
    parser.add_argument("--generated", type=int, default=20, help="generated 8-object piles (default 20)")
    parser.add_argument("--pushes", type=int, default=2, help="pushes per scene: frames per scene - 1 (default 2)")
    parser.add_argument("--workers", type=int, default=2, help="counterfactual processes (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="the generated piles' seed (default 0)")
    parser.add_argument("--config", help="YAML map of PlannerConfig fields to override, as for the service")
    parser.add_argument("--reuse", action="store_true", help="plan the saved frames again, without ranking them")
    parser.add_argument("--frames-file", type=Path, default=Path("runs/bench-favourites/frames.pkl"),
                        help="where the frames and scores are saved (default runs/bench-favourites/frames.pkl)")
    args = parser.parse_args()
    config = settings_from_yaml(PlannerConfig, args.config, "planner") if args.config else PlannerConfig()
    began, sight = time.perf_counter(), Sight()
    if args.reuse:
        frames = pickle.loads(args.frames_file.read_bytes())
    else:
        frames = make_frames(args, sight)
        args.frames_file.parent.mkdir(parents=True, exist_ok=True)
        args.frames_file.write_bytes(pickle.dumps(frames))
    verdicts = []
    for frame in frames:
        verdicts.append(plan_top(sight, frame, config) if frame["proposals"] else [])
        print(f"{frame['scene']['name']} frame {frame['push']}: " +
              ", ".join(f"#{k} {v} ({100 * n:g} cm)" for k, v, n in verdicts[-1]), flush=True)
    print(json.dumps(report(frames, verdicts, time.perf_counter() - began)))


if __name__ == "__main__":
    main()
