"""Planner benchmark over the exp1 scenes (4 objects each): planning time per proposal, how many
of the top-ranked reachable proposals get a plan, and what the planned pushes do.

    python benchmarks/bench_planner.py [--limit N] [--pushes 2] [--top 5]

For every scene, ``--pushes`` pushes in a row, as in a trial. Before each, the ``--top`` best
proposals of the stand-in ranking (``singulate.evaluation.centred_push_scores``) are planned one
by one: a proposal is *reachable* when some arm has an IK solution for its pre-push pose within
the joint limits that keeps the arm off the table and the body (the objects aside); the plan
success rate is the share of reachable ones that get a full reach-push-retract plan. (The share
with any IK solution at all is printed too.) Then the service's own rule picks the push (the first
positive proposal in rank order with a plan), it is executed with physics, and it *has an
effect* when the object it was aimed at moves at least 5 cm within 30 degrees of the push
direction. Prints the figures, then one line of JSON with ``plan_success_rate``,
``median_plan_s`` and ``push_effect_rate``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.planner import core, motion  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from shared.scene import SCENES_ROOT, load_scene  # noqa: E402
from singulate.push_check import observe, push_once  # noqa: E402

_lbkpiece_calls = [0]
_plan_joint_path = core.plan_joint_path


def _counting_plan_joint_path(*args, **kwargs):  # how often the straight joint motion was blocked
    _lbkpiece_calls[0] += 1
    return _plan_joint_path(*args, **kwargs)


core.plan_joint_path = _counting_plan_joint_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--limit", type=int, default=0, help="scenes (0: all 25)")
    parser.add_argument("--pushes", type=int, default=2, help="pushes per scene")
    parser.add_argument("--top", type=int, default=5, help="top-ranked proposals planned one by one per push")
    args = parser.parse_args()

    config = PlannerConfig()
    motion.seed(config.seed)
    sim = Simulation()
    plan_s, reachable, planned, world_s, request_s = [], 0, 0, [], []
    in_ik, planned_in_ik, tried = 0, 0, 0
    pushes = effective = no_plan = contacts = 0
    paths = sorted((SCENES_ROOT / "exp1").glob("*.json"))[: args.limit or None]
    for path in paths:
        sim.load(load_scene(path))
        sim.settle(3.0)
        for k in range(args.pushes):
            seen = observe(sim, config)
            world_s.append(seen.world_s)
            p = seen.seen.proposals
            for i in np.argsort(-seen.scores, kind="stable")[: args.top]:
                began = time.perf_counter()
                plan, _ = core.plan_proposal(p.start[i], p.direction[i], float(p.length[i]), seen.world, seen.joints,
                                             config, began + config.time_per_proposal)
                plan_s.append(time.perf_counter() - began)
                tried += 1
                if core.pre_push_reachable(p.start[i], p.direction[i], seen.world, seen.joints, config, False):
                    in_ik += 1
                    planned_in_ik += plan is not None
                if core.pre_push_reachable(p.start[i], p.direction[i], seen.world, seen.joints, config):
                    reachable += 1
                    planned += plan is not None
            outcome = push_once(sim, config, seen)
            request_s.append(outcome.plan.elapsed)
            if not outcome.planned:
                no_plan += 1
                print(f"{path.parent.name}/{path.stem} push {k + 1}: no plan ({outcome.plan.reason})", flush=True)
                continue
            pushes += 1
            effective += outcome.effective
            contacts += bool(outcome.table_contacts)
            print(f"{path.parent.name}/{path.stem} push {k + 1}: proposal {outcome.plan.index} "
                  f"({len(outcome.plan.attempts)} tried, {outcome.plan.elapsed:.2f} s), target moved "
                  f"{100 * outcome.distance:.1f} cm at {outcome.angle:.0f} deg"
                  + (f", FAILED {outcome.failed}" if outcome.failed else "")
                  + (f", table contact {outcome.table_contacts}" if outcome.table_contacts else ""), flush=True)

    p50, p95 = np.percentile(plan_s, [50, 95])
    success = planned / max(reachable, 1)
    effect = effective / max(pushes + no_plan, 1)  # a request without a plan is a push without effect
    print(f"planning per proposal: p50 {p50:.3f} s, p95 {p95:.3f} s (target p50 <= 0.5 s), {len(plan_s)} proposals; "
          f"collision world {1000 * np.median(world_s):.0f} ms per frame; LBKPIECE1 ran {_lbkpiece_calls[0]} times")
    print(f"plan success of top-{args.top} reachable proposals: {planned} / {reachable} = {success:.3f} "
          f"(of {tried} top proposals {in_ik} have an IK solution, {planned_in_ik} of those a plan)")
    print(f"push effect: {effective} / {pushes + no_plan} requests ({no_plan} without a plan) = {effect:.3f}; "
          f"table contacts in {contacts} pushes; request time p50 {np.median(request_s):.2f} s")
    print(json.dumps({
        "benchmark": "planner", "set": "exp1", "scenes": len(paths), "pushes_per_scene": args.pushes,
        "proposals_timed": len(plan_s), "plan_s": {"p50": round(float(p50), 3), "p95": round(float(p95), 3)},
        "median_plan_s": round(float(p50), 3), "top_proposals": tried, "with_ik": in_ik,
        "reachable": reachable, "planned": planned,
        "plan_success_rate": round(success, 4), "requests": pushes + no_plan, "no_plan": no_plan,
        "push_effect_rate": round(effect, 4), "table_contact_pushes": contacts,
        "world_ms": round(1000 * float(np.median(world_s)), 1), "lbkpiece1_calls": _lbkpiece_calls[0],
    }))


if __name__ == "__main__":
    main()
