"""Which proposals no gripper can make, and why: the object its way down passes through.

For the start frame of each scene (as simrobot's reset gives it, seen by perception with its
default settings), every proposal is pushed counterfactually (privileged) and its ``blocked``
objects compared with the object it aims at. A proposal blocked by its own object starts inside
that object's true outline: perception's handle lies on the outline of one segment of an object
that it split into several, or on a footprint cut short by what the camera cannot see.

With ``--plan``, each proposal is also planned alone by the planner (as bench_favourites.py
plans), to set the two models of what the gripper can do side by side.

    python analyses/blocked_proposals.py scenes/exp4 [--trials 10] [--plan]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from privileged.counterfactual import Counterfactual
from privileged.lookahead import Seen, Sight
from services.planner.config import PlannerConfig
from services.planner.core import plan_ranked
from services.planner.world import build_world
from shared.robot import pr2
from shared.scene import load_scene
from shared.seeding import request_seed


def planned(state: Seen, i: int, config: PlannerConfig) -> str:
    """"plan", or the planner's refusal code, for proposal ``i`` planned alone."""
    f, seen = state.frame, state.seen
    joints = dict(zip(f.joint_names, f.joint_positions.tolist()))
    world = build_world(f.depth, f.K, f.T_base_camera, seen.table.normal, seen.table.offset, seen.table.hull,
                        pr2.reported_arm_capsules(joints), config)
    p, alone = seen.proposals, np.zeros(len(seen.proposals))
    alone[i] = 1.0
    seed = request_seed(config.seed, {"trial_id": state.scene["name"], "push": 0, "seed": 0})
    result = plan_ranked(p.start, p.direction, p.length, alone, world, joints, config, seed=seed)
    return "plan" if result.plan is not None else (result.attempts[0].code if result.attempts else "none")


def scene_counts(path: Path, sight: Sight, plan: bool = False) -> dict[str, int]:
    scene = load_scene(path)
    seen = sight.start(scene)
    copy = Counterfactual(scene)
    palm = Counterfactual(scene, blocking=("palm",)) if plan else None   # its way down alone, to explain refusals
    names = [o["name"] for o in scene["objects"]]
    segments: dict[int | None, set[int]] = {}
    for p, t in zip(seen.proposals, seen.targets):
        segments.setdefault(t, set()).add(p.segment)
    counts = {"proposals": len(seen.proposals), "blocked": 0, "own": 0, "own_split": 0, "other": 0}
    config = PlannerConfig()
    for i, (p, t) in enumerate(zip(seen.proposals, seen.targets)):
        blocked = copy.label(seen.physx, p, t, later=False)["blocked"]
        if plan:
            verdict = planned(seen, i, config)
            grazed = palm.label(seen.physx, p, t, later=False)["blocked"]
            beside = any(t is None or name != names[t] for name in grazed)
            key = f"{'blocked' if blocked else 'free'} {verdict}{' palm-on-another' if beside and not blocked else ''}"
            counts[key] = counts.get(key, 0) + 1
        if not blocked:
            continue
        counts["blocked"] += 1
        own = t is not None and names[t] in blocked
        counts["own"] += own
        counts["own_split"] += own and len(segments.get(t, ())) > 1
        counts["other"] += any(t is None or name != names[t] for name in blocked)
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scenes", type=Path)
    parser.add_argument("--trials", type=int, default=10, help="the first N scenes of the folder")
    parser.add_argument("--plan", action="store_true", help="also plan each proposal alone")
    args = parser.parse_args()
    sight, total = Sight(), {}
    for path in sorted(args.scenes.glob("*.json"))[:args.trials]:
        counts = scene_counts(path, sight, args.plan)
        total = {k: total.get(k, 0) + v for k, v in counts.items()}
        print(path.name, counts, flush=True)
    n = max(total["proposals"], 1)
    print(f"all: {total}; blocked {total['blocked'] / n:.3f} of proposals; by their own object "
          f"{total['own'] / n:.3f} ({total['own_split'] / max(total['own'], 1):.2f} of those on an object "
          f"perception split into several segments); by another {total['other'] / n:.3f}")


if __name__ == "__main__":
    main()
