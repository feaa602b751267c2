"""Soak benchmark: N trials while services are killed K times; nothing may be lost or wrong.

    python benchmarks/soak.py --trials 20 --faults 5 [--seed 0] [--ranker baseline] [--out DIR]
    python benchmarks/soak.py --lanes 3 --trials 500 --faults 50 --router-restarts 5 --partitions 1

The second form, over lanes in network namespaces with router restarts and a partition, is
benchmarks/soak_lanes.py (its docstring says what it measures). The first:

A private stack (router and the five services, no Rerun sink) runs the first N scenes of
scenes/exp1..exp4 through ``singulate bench``'s own trial loop. K trials, drawn with the seed,
each get one SIGKILL of a service (the five in a shuffled turn, so five faults kill each once),
0.2 to 3 s after the trial's reset, so it lands in the middle of a push. The stack restarts the
killed service; the orchestrator (or, for the orchestrator itself, the bench) aborts the attempt,
waits and runs the trial again.

After each trial the harness asks simrobot for the ground truth itself (its own query, not the
orchestrator's) and compares it with the record: every final pose within 1 mm, and the success
recomputed from those poses. It samples each service's resident memory after every trial (so the
start is a warm service) and writes the samples to ``OUT/memory.json``.

Prints one line per fault, then a final line of JSON: ``trials_completed``, ``faults_injected``,
``trials_aborted_and_rerun``, ``results_lost`` (trials without exactly one final, non-aborted
record), ``wrong_results``, ``unverified`` (no ground truth to compare with), the time from each
kill to its detection (the lost service's liveliness loss, as the record that aborted names it),
and each service's memory growth over the life of its longest-running process.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared.client import RequestError, request  # noqa: E402
from shared.memory import resident_mb  # noqa: E402
from shared.messages import GROUND_TRUTH, GROUND_TRUTH_REQUEST, PROGRESS  # noqa: E402
from shared.scene import load_scene, table_top_height  # noqa: E402
from shared.session import open_session  # noqa: E402
from shared.singulation import check_singulation  # noqa: E402
from singulate import runs  # noqa: E402
from singulate.bench import ROLES, BenchOptions, ranker_env, run_trials  # noqa: E402
from singulate.compose import REPO_ROOT  # noqa: E402
from singulate.launcher import Stack, StackOptions  # noqa: E402

POSE_TOLERANCE_M = 1e-3


def all_scenes() -> list[Path]:
    return [p for k in (1, 2, 3, 4) for p in sorted((REPO_ROOT / "scenes" / f"exp{k}").glob("*.json"))]


class Faults:
    """Kills one service in each chosen trial, a moment after that trial's (first) reset."""

    def __init__(self, stack: Stack, trial_ids: list[str], count: int, rng: random.Random):
        self.stack, self.rng = stack, rng
        chosen = sorted(rng.sample(range(len(trial_ids)), min(count, len(trial_ids))))
        roles = [role for _ in range(0, len(chosen), len(ROLES)) for role in rng.sample(ROLES, len(ROLES))]
        self.plan = {trial_ids[i]: role for i, role in zip(chosen, roles)}   # every service in turn
        self.done: list[dict[str, Any]] = []
        self._lock = threading.Lock()

    def on_progress(self, event: dict[str, Any]) -> None:
        if event["event"] != "reset":
            return
        with self._lock:
            role = self.plan.pop(event["trial_id"], None)
        if role is not None:
            threading.Thread(target=self._kill, args=(event["trial_id"], role), daemon=True).start()

    def _kill(self, trial_id: str, role: str) -> None:
        time.sleep(self.rng.uniform(0.2, 3.0))
        killed_at = self.stack.kill(role)
        self.done.append({"trial_id": trial_id, "role": role, "killed_at": killed_at})
        print(f"fault {len(self.done)}: killed {role} during {trial_id}", flush=True)


def detection_times(faults: list[dict[str, Any]], aborted: list[dict[str, Any]]) -> None:
    """Each fault's detection: the first aborted attempt after the kill that names its service."""
    for fault in faults:
        lost = [a["lost_at"] for a in aborted if a.get("missing") == fault["role"] and a.get("lost_at")
                and a["lost_at"] >= fault["killed_at"] - 0.01]
        fault["detected_s"] = round(min(lost) - fault["killed_at"], 4) if lost else None


def verify(session: Any, keys: Any, record: dict[str, Any], scene: dict[str, Any]) -> str | None:
    """What is wrong with a final record, against simrobot's ground truth; "unverified" if none."""
    try:
        truth = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH, timeout=30.0)
    except RequestError as exc:
        return f"unverified: {exc}"
    objects = {o["name"]: o for o in truth["objects"]}
    if truth["scene"] != scene["name"] or set(objects) != set(record["final_poses"]):
        return f"the robot holds scene {truth['scene']} with {sorted(objects)}, the record {scene['name']}"
    for name, pose in record["final_poses"].items():
        off = float(np.linalg.norm(np.asarray(pose["position"]) - objects[name]["position"]))
        if off > POSE_TOLERANCE_M:
            return f"{name} is {1000 * off:.1f} mm from its recorded final position"
    specs = {o["name"]: o for o in scene["objects"]}
    check = check_singulation(truth["objects"], specs, table_top_height(scene))
    if check.success != record["success"]:
        return f"success is {check.success} by the ground truth, {record['success']} in the record"
    return None


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, help="default 20; with --lanes 500")
    parser.add_argument("--faults", type=int, help="service kills (default 5; with --lanes 50)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ranker", default="baseline")
    parser.add_argument("--out", type=Path, default=None)
    lanes = parser.add_argument_group("multi-lane mode (benchmarks/soak_lanes.py; root, for ip netns)")
    lanes.add_argument("--lanes", type=int, help="N lanes, each in its own network namespace")
    lanes.add_argument("--router-restarts", type=int, default=5)
    lanes.add_argument("--partitions", type=int, default=1, help="cuts of one lane from the router")
    lanes.add_argument("--partition-s", type=float, default=10.0, help="how long a cut lasts")
    lanes.add_argument("--phases", nargs="+", choices=("reference", "faults"), default=["reference", "faults"])
    return parser.parse_args()


def main() -> int:
    args = arguments()
    if args.lanes:
        import soak_lanes

        args.trials, args.kills = args.trials or 500, 50 if args.faults is None else args.faults
        return soak_lanes.main(args)
    args.trials, args.faults = args.trials or 20, 5 if args.faults is None else args.faults
    scene_paths = all_scenes()[:args.trials]
    scenes = {load_scene(p)["name"]: load_scene(p) for p in scene_paths}
    out = args.out or REPO_ROOT / "runs" / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"
    if runs.ResultsLog(out / runs.RESULTS).records():
        raise SystemExit(f"{out} already has results: pass a new --out")
    options = BenchOptions(experiment=None, scenes=scene_paths, ranker=args.ranker, out=out, record=False)
    rng = random.Random(args.seed)
    verdicts: list[str | None] = []
    memory: dict[str, list[tuple[int, float]]] = {role: [] for role in ROLES}
    began = time.monotonic()
    stack_options = StackOptions(namespace="soak", router_port=0, rerun=False, only=ROLES, run_dir=out,
                                 extra_env=ranker_env(args.ranker, None))
    with Stack(stack_options) as stack:
        stack.wait_ready(timeout=300)
        config = stack.session_config
        faults = Faults(stack, list(scenes), args.faults, rng)

        def sample_memory() -> None:
            for role, pid in stack.pids().items():
                if role in memory and (mb := resident_mb(pid)) is not None:
                    memory[role].append((pid, mb))

        def after_trial(record: dict[str, Any]) -> None:
            verdict = None if record["termination"] == "aborted" else verify(session, config.keys, record,
                                                                            scenes[record["trial_id"]])
            if verdict:
                print(f"{record['trial_id']}: {verdict}", flush=True)
            verdicts.append(verdict)
            sample_memory()

        with open_session(config) as session:
            sub = session.declare_subscriber(config.keys.progress, lambda sample: faults.on_progress(
                PROGRESS.decode(sample.payload.to_bytes(), config.keys.progress)))
            runs.write_manifest(out, {"benchmark": "soak", "trials": args.trials, "faults": args.faults,
                                      "seed": args.seed, "ranker": args.ranker, "experiment": None,
                                      "weights": None, "referee_stop": True})
            run_trials(session, config, options, out, after_trial=after_trial)
            sub.undeclare()
        restarts = stack.restarts()
    print_summary(args, out, scenes, faults.done, verdicts, memory, restarts, time.monotonic() - began)
    return 0


def print_summary(args: argparse.Namespace, out: Path, scenes: dict[str, Any], faults: list[dict[str, Any]],
                  verdicts: list[str | None], memory: dict[str, list[tuple[int, float]]],
                  restarts: dict[str, int], wall: float) -> None:
    records = runs.ResultsLog(out / runs.RESULTS).records()
    aborted = runs.ResultsLog(out / runs.ABORTED).records()
    finals = Counter(r["trial_id"] for r in records if r["termination"] != "aborted")
    lost = sum(1 for name in scenes if finals[name] != 1)
    rerun = {a["trial_id"] for a in aborted} & set(finals)
    detection_times(faults, aborted)
    detected = [f["detected_s"] for f in faults if f["detected_s"] is not None]
    growth = {}
    for role, samples in memory.items():
        by_pid: dict[int, list[float]] = {}
        for pid, mb in samples:
            by_pid.setdefault(pid, []).append(mb)
        longest = max(by_pid.values(), key=len, default=[])
        half = longest[len(longest) // 2:]   # a plateau grows little in its second half
        growth[role] = {"start_mb": round(longest[0], 1) if longest else None,
                        "end_mb": round(longest[-1], 1) if longest else None,
                        "growth_mb": round(longest[-1] - longest[0], 1) if longest else None,
                        "second_half_growth_mb": round(half[-1] - half[0], 1) if half else None,
                        "trials_sampled": len(longest), "restarts": restarts.get(role, 0)}
    summary = {
        "benchmark": "soak", "trials": len(scenes), "trials_completed": sum(finals.values()),
        "faults_injected": len(faults), "faults": [{k: f[k] for k in ("trial_id", "role", "detected_s")}
                                                   for f in faults],
        "trials_aborted_and_rerun": len(rerun), "aborted_attempts": len(aborted), "results_lost": lost,
        "wrong_results": sum(1 for v in verdicts if v and not v.startswith("unverified")),
        "unverified": sum(1 for v in verdicts if v and v.startswith("unverified")),
        "detection_s": {"p50": round(float(np.median(detected)), 4) if detected else None,
                        "max": round(max(detected), 4) if detected else None, "n": len(detected)},
        "memory": growth, "terminations": dict(Counter(r["termination"] for r in records)),
        "wall_s": round(wall, 1), "run_dir": str(out), "seed": args.seed,
    }
    # every sample, for a plot of memory against trials: {role: [[pid, MB], ...]} in trial order
    (out / "memory.json").write_text(json.dumps({role: [[pid, round(mb, 1)] for pid, mb in samples]
                                                 for role, samples in memory.items()}))
    for role, m in growth.items():
        print(f"{role:>12}: {m['start_mb']} -> {m['end_mb']} MB over {m['trials_sampled']} trials, "
              f"{m['second_half_growth_mb']} MB of it in the second half ({m['restarts']} restarts)")
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    sys.exit(main())
