"""Planner benchmark: how many proposals the arm can push, why the others are refused, what the
planned pushes do, and whether plans repeat.

    python benchmarks/bench_planner.py [--sets exp1,exp4] [--limit N] [--pushes 2] [--seed 0] [--config FILE]

Frames: the start frame of every scene of the sets (all 25 of exp1 and 10 of exp4 by default)
and the frames after one and after two executed pushes (``--pushes``). On each frame **every**
proposal is planned alone, one plan request each, with the service's own settings and seeding
(the request's context is the scene and push). Then one planned proposal drawn at random
(seeded) is executed with physics from the frame's exact state, which is restored after it, and
the scene goes on with the push the service's rule picks under the stand-in ranking (the first
plannable in rank order); both executions count. An executed push is *clean* when it ran to its
end, no robot link touched the table and no object but the pushed one moved more than 1 cm
before the push part began; it *has an effect* when its object moved at least a quarter of the
push's length (5 cm of a 20 cm push, 1.25 cm of a 5 cm one) within 30 degrees of the push. Proposals
come in perception's own lengths (``--lengths`` overrides them). Last, 20 requests that got a
plan are planned again in the reverse order beside two busy processes, and must give the same
trajectories (to 1e-9).

Prints progress, then one JSON line with ``frames``, ``proposals``, ``proposal_plan_rate``,
``in_region_refusals`` (share refused for a code other than ``object_collision`` among
proposals starting within x <= 0.75 m, |y| <= 0.40 m), ``reasons``, ``median_plan_s``,
``p95_plan_s``, ``executed``, ``executed_clean_rate``, ``clean_but_for_moving_objects`` (the
same with the other objects' motion measured against an idle rollout of the reach, so that an
object still rolling from the push before does not count), ``push_effect_rate``,
``table_contact_pushes``, ``without_effect`` (executed pushes without effect: aimed away from their
object's centre by perception, pushed off the table, other), ``deterministic``, and
``by_length``: the proposals, plan rate, reasons and executed figures of each push length.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.perception.config import PerceptionConfig  # noqa: E402
from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import PlanResult, plan_ranked  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from shared.scene import SCENES_ROOT, load_scene  # noqa: E402
from shared.seeding import request_seed  # noqa: E402
from shared.settings import settings_from_yaml  # noqa: E402
from singulate.push_check import CLEAN_DISTURBANCE, Observation, PushOutcome, execute, observe  # noqa: E402

REGION_X, REGION_Y = 0.75, 0.40


@dataclass
class Request:
    """One single-proposal request that got a plan, to plan again."""
    seen: Observation
    index: int
    seed: int
    result: PlanResult


def plan_alone(seen: Observation, i: int, config: PlannerConfig, seed: int) -> PlanResult:
    p = seen.seen.proposals
    scores = np.zeros(len(p))
    scores[i] = 1.0
    return plan_ranked(p.start, p.direction, p.length, scores, seen.world, seen.joints, config, seed=seed)


def same_plan(a: PlanResult, b: PlanResult) -> bool:
    if (a.plan is None) != (b.plan is None) or a.plan is None:
        return a.plan is None and b.plan is None
    return a.plan.arm == b.plan.arm and len(a.plan.parts) == len(b.plan.parts) and all(
        x.positions.shape == y.positions.shape and np.allclose(x.positions, y.positions, rtol=0, atol=1e-9)
        and np.allclose(x.times, y.times, rtol=0, atol=1e-9) for x, y in zip(a.plan.parts, b.plan.parts))


def idle_positions(sim: Simulation, seconds: float) -> list[np.ndarray]:
    """Where the objects are after ``seconds`` with the arms still, from the current state, which is
    then put back: what moves here moves by itself (still rolling from the push before)."""
    state, clock = sim.scene.physx_system.pack(), sim.time
    sim.step(int(round(seconds / sim.exec_config.timestep)))
    positions = [s["position"].copy() for s in sim.object_states()]
    sim.scene.physx_system.unpack(state)
    sim.time = clock
    return positions


def executed(sim: Simulation, seen: Observation, i: int, result: PlanResult) -> PushOutcome:
    """Execute a plan, and measure how far the robot itself (not objects still moving) moved the
    other objects before the push began: against an idle rollout of the reach's length."""
    idle = idle_positions(sim, float(result.plan.parts[0].times[-1]))
    outcome = execute(sim, seen, i, result.plan, PushOutcome(True, result, seen.world_s))
    outcome.robot_disturbance = max((float(np.linalg.norm(a - b)) for k, (a, b) in
                                     enumerate(zip(outcome.after_reach, idle)) if k != outcome.target), default=0.0)
    return outcome


def run_executed(sim: Simulation, seen: Observation, i: int, result: PlanResult) -> PushOutcome:
    """Execute a plan from the frame's state, then put the physics back as it was."""
    state, clock = sim.scene.physx_system.pack(), sim.time
    outcome = executed(sim, seen, i, result)
    sim.scene.physx_system.unpack(state)
    sim.time = clock
    return outcome


class Tally:
    def __init__(self) -> None:
        self.plan_s: list[float] = []
        self.codes: Counter[str] = Counter()
        self.planned = self.in_region = self.in_region_refused = self.frames = 0
        self.executed: list[tuple[str, PushOutcome]] = []   # (where, what it did)
        self.requests: list[Request] = []
        self.lengths: dict[float, Counter[str]] = {}        # proposal length -> "plan" or the refusal's code

    def add(self, seen: Observation, i: int, result: PlanResult, seed: int) -> None:
        attempt = result.attempts[0]
        self.plan_s.append(attempt.elapsed)
        length = round(float(seen.seen.proposals.length[i]), 4)
        self.lengths.setdefault(length, Counter())["plan" if result.plan is not None else attempt.code] += 1
        start = seen.seen.proposals.start[i]
        region = bool(start[0] <= REGION_X and abs(start[1]) <= REGION_Y and seen.world.over_table(start[None, :2])[0])
        self.in_region += region
        if result.plan is not None:
            self.planned += 1
            if len(self.requests) < 20 and len(self.requests) * 25 <= len(self.plan_s):
                self.requests.append(Request(seen, i, seed, result))
        else:
            self.codes[attempt.code] += 1
            self.in_region_refused += region and attempt.code != "object_collision"


def frame_pass(sim: Simulation, seen: Observation, config: PlannerConfig, seed: int, tally: Tally,
               rng: np.random.Generator, where: str) -> dict[int, PlanResult]:
    """Plan every proposal alone, execute one planned at random; returns the plans."""
    tally.frames += 1
    results = {}
    for i in range(len(seen.seen.proposals)):
        results[i] = plan_alone(seen, i, config, seed)
        tally.add(seen, i, results[i], seed)
    planned = [i for i, r in results.items() if r.plan is not None]
    if planned:
        i = planned[int(rng.integers(len(planned)))]
        tally.executed.append((f"{where} proposal {i} (drawn)", run_executed(sim, seen, i, results[i])))
    return results


def chain_push(sim: Simulation, seen: Observation, results: dict[int, PlanResult], tally: Tally, where: str) -> bool:
    """The push the service's rule picks under the stand-in ranking, executed for good."""
    for i in np.argsort(-seen.scores, kind="stable"):
        if results[int(i)].plan is not None:
            result = results[int(i)]
            tally.executed.append((f"{where} proposal {i} (chain)", executed(sim, seen, int(i), result)))
            return True
    return False


def determinism(requests: list[Request], config: PlannerConfig) -> bool:
    """The saved requests planned again, in reverse order, beside two busy processes."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        return all(same_plan(r.result, plan_alone(r.seen, r.index, config, r.seed)) for r in reversed(requests))
    finally:
        for b in burners:
            b.kill()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", default="exp1,exp4", help="scene sets (comma-separated)")
    parser.add_argument("--limit", type=int, default=0, help="scenes per set (0: all)")
    parser.add_argument("--pushes", type=int, default=2, help="executed pushes per scene (frames: pushes + 1)")
    parser.add_argument("--seed", type=int, default=0, help="the run's seed (plans and the executed draw)")
    parser.add_argument("--config", help="YAML map of PlannerConfig fields to override, as for the service")
    parser.add_argument("--lengths", type=float, nargs="+", metavar="M",
                        help="perception's push lengths, m (default its own)")
    args = parser.parse_args()
    perception = PerceptionConfig(lengths=tuple(args.lengths)) if args.lengths else PerceptionConfig()

    config = settings_from_yaml(PlannerConfig, args.config, "planner") if args.config else PlannerConfig()
    tally, began = Tally(), time.perf_counter()
    rng = np.random.default_rng(args.seed)
    sim = Simulation()
    paths = [p for name in args.sets.split(",")
             for p in sorted((SCENES_ROOT / name).glob("*.json"))[: args.limit or None]]
    for path in paths:
        scene = load_scene(path)
        sim.load(scene)
        sim.settle(3.0)
        for k in range(args.pushes + 1):
            seen = observe(sim, config, perception)
            where = f"{scene['name']} frame {k}"
            seed = request_seed(config.seed, {"trial_id": scene["name"], "push": k, "seed": args.seed})
            results = frame_pass(sim, seen, config, seed, tally, rng, where)
            n_planned = sum(r.plan is not None for r in results.values())
            print(f"{scene['name']} frame {k}: {n_planned}/{len(results)} planned", flush=True)
            if k == args.pushes or not chain_push(sim, seen, results, tally, where):
                break
    report(tally, determinism(tally.requests, config), time.perf_counter() - began)


def executed_figures(done: list[PushOutcome]) -> dict:
    """The executed pushes' figures: how many, clean, with an effect (a quarter of their length),
    touching the table."""
    return {"executed": len(done), "executed_clean_rate": round(sum(o.clean for o in done) / max(len(done), 1), 4),
            "push_effect_rate": round(sum(o.effective for o in done) / max(len(done), 1), 4),
            "table_contact_pushes": sum(bool(o.table_contacts) for o in done)}


def by_length(tally: Tally) -> dict:
    """Every figure by the proposals' push length."""
    out = {}
    for length, verdicts in sorted(tally.lengths.items(), reverse=True):
        total = sum(verdicts.values())
        done = [o for _, o in tally.executed if round(o.length, 4) == length]
        out[f"{100 * length:g} cm"] = {"proposals": total, "proposal_plan_rate": round(verdicts["plan"] / total, 4),
                                       "reasons": {k: v for k, v in verdicts.most_common() if k != "plan"},
                                       **executed_figures(done)}
    return out


def report(tally: Tally, deterministic: bool, wall: float) -> None:
    proposals = len(tally.plan_s)
    p50, p95 = np.percentile(tally.plan_s, [50, 95]) if proposals else (0.0, 0.0)
    done = [o for _, o in tally.executed]
    missed = [o for o in done if o.executed and not o.effective]
    for where, o in tally.executed:
        if not o.clean or not o.effective:
            print(f"{where}, {o.plan.plan.arm} arm, {o.plan.plan.stance.name}: clean {o.clean} ({o.failed or 'ran'}, "
                  f"table {o.table_contacts}, others moved {100 * o.others_moved_in_reach:.1f} cm, by the robot "
                  f"{100 * o.robot_disturbance:.1f} cm), "
                  f"moved {100 * o.distance:.1f} cm at {o.angle:.0f} deg" + (", aimed away" if o.aimed_away else "")
                  + (", fell off" if o.fell else ""), flush=True)
    print(json.dumps({
        "benchmark": "planner", "frames": tally.frames, "proposals": proposals,
        "proposal_plan_rate": round(tally.planned / max(proposals, 1), 4),
        "in_region_proposals": tally.in_region,
        "in_region_refusals": round(tally.in_region_refused / max(tally.in_region, 1), 4),
        "reasons": dict(tally.codes.most_common()),
        "median_plan_s": round(float(p50), 4), "p95_plan_s": round(float(p95), 4),
        **executed_figures(done),
        "clean_but_for_moving_objects": round(sum(o.executed and not o.table_contacts and o.robot_disturbance
                                                  <= CLEAN_DISTURBANCE for o in done) / max(len(done), 1), 4),
        "without_effect": {"aimed_away": sum(o.aimed_away for o in missed), "fell_off": sum(o.fell for o in missed),
                           "other": sum(not (o.aimed_away or o.fell) for o in missed)},
        "tracking_failures": sum(not o.executed for o in done),
        "deterministic": deterministic, "wall_s": round(wall, 1), "by_length": by_length(tally),
    }))


if __name__ == "__main__":
    main()
