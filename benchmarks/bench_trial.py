"""Trial benchmark: wall time per push, by stage, through the services over Zenoh, and the same
trials in one process without Zenoh, so the cost of the service split is a measured ratio.

    python benchmarks/bench_trial.py [--scenes 5] [--ranker baseline]

Both runs take the first ``--scenes`` exp1 scenes with the same ranker and the same trial rules
(services/orchestrator/trial.py). Over Zenoh the stack runs as local processes on loopback,
without a Rerun sink (visualisation is not part of the comparison). Per push means the stage
times of a trial (its reset left out) over its pushes: each push gets its frame rendered and
perceived, ranked, planned, executed and settled, and checked by the referee. ``transport`` is
what the wall time of each request has beyond the work its service reports: encoding, routing,
decoding. ``wall`` is each trial's wall time less its reset, over its pushes; the overhead ratio
is the Zenoh wall time per push over the in-process one. The paths of the two runs differ a
little (OMPL is randomised), so per push times are compared, not trial totals. Prints the
figures, then one line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.orchestrator.trial import TrialSpec, run_trial  # noqa: E402
from services.ranker.rankers import make_ranker  # noqa: E402
from shared.client import request  # noqa: E402
from shared.messages import TRIAL_RECORD, TRIAL_REQUEST  # noqa: E402
from shared.protocol import DEFAULT_STOP_RULE, positive_threshold  # noqa: E402
from shared.scene import load_scene  # noqa: E402
from shared.session import open_session  # noqa: E402
from singulate.bench import ROLES, experiment_scenes, ranker_env  # noqa: E402
from singulate.inprocess import InProcessPorts  # noqa: E402
from singulate.launcher import Stack, StackOptions  # noqa: E402

STAGES = ("render", "perception", "ranking", "planning", "execution", "transport", "referee")
TARGET_S = 5.0


def per_push(records: list[dict]) -> tuple[dict[str, float], int, float]:
    """(stage seconds per push, pushes, wall seconds per push: each trial's total less its reset)."""
    pushes = sum(r["pushes"] for r in records)
    totals = {stage: sum(r["time"].get(stage, 0.0) for r in records) for stage in STAGES}
    wall = sum(r["time"]["total"] - r["time"].get("reset", 0.0) for r in records)
    return {stage: t / max(pushes, 1) for stage, t in totals.items()}, pushes, wall / max(pushes, 1)


def over_zenoh(scenes: list[dict], ranker: str) -> list[dict]:
    options = StackOptions(namespace="bench", router_port=0, rerun=False, only=ROLES,
                           extra_env=ranker_env(ranker, None))
    records = []
    with Stack(options) as stack:
        stack.wait_ready(timeout=180)
        with open_session(stack.session_config) as session:
            for scene in scenes:
                body = {"trial_id": scene["name"], "experiment": "exp1", "method": ranker, "scene": scene,
                        "referee_stop": True}
                records.append(request(session, stack.session_config.keys.trial, TRIAL_REQUEST, body, TRIAL_RECORD,
                                       timeout=1800))
                print(f"  zenoh      {scene['name']}: {records[-1]['termination']}, {records[-1]['pushes']} pushes",
                      flush=True)
    return records


def in_process(scenes: list[dict], ranker: str) -> list[dict]:
    ports = InProcessPorts(make_ranker(ranker))
    records = []
    for scene in scenes:
        spec = TrialSpec(scene["name"], scene, "exp1", ranker, positive_threshold=positive_threshold(),
                         stop_rule=DEFAULT_STOP_RULE)   # the orchestrator service's default
        records.append(run_trial(ports, spec))
        print(f"  in process {scene['name']}: {records[-1]['termination']}, {records[-1]['pushes']} pushes", flush=True)
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=5)
    parser.add_argument("--ranker", default="baseline")
    args = parser.parse_args()
    scenes = [load_scene(p) for p in experiment_scenes(1, args.scenes)]

    zenoh_records = over_zenoh(scenes, args.ranker)
    local_records = in_process(scenes, args.ranker)
    aborted = [r["trial_id"] for r in zenoh_records + local_records if r["termination"] == "aborted"]
    z, z_pushes, z_wall = per_push(zenoh_records)
    local, local_pushes, local_wall = per_push(local_records)
    z_total, local_total = sum(z.values()), sum(local.values())
    ratio = z_wall / local_wall if local_wall else float("nan")

    print(f"\nper push over Zenoh ({z_pushes} pushes in {len(scenes)} trials) vs in one process ({local_pushes}):")
    for stage in STAGES:
        print(f"  {stage:<11} {z[stage]:6.3f} s   {local[stage]:6.3f} s")
    print(f"  {'sum':<11} {z_total:6.3f} s   {local_total:6.3f} s")
    print(f"  {'wall':<11} {z_wall:6.3f} s   {local_wall:6.3f} s   (target <= {TARGET_S:.0f} s per push over Zenoh)")
    print(f"service split overhead: {ratio:.3f} x the in-process wall time per push"
          + (f"; aborted: {aborted}" if aborted else ""))
    print(json.dumps({
        "benchmark": "trial", "set": "exp1", "ranker": args.ranker, "trials": len(scenes),
        "pushes": {"zenoh": z_pushes, "in_process": local_pushes},
        "per_push_s": {"zenoh": {k: round(v, 4) for k, v in z.items()} | {"sum": round(z_total, 3),
                                                                           "wall": round(z_wall, 3)},
                       "in_process": {k: round(v, 4) for k, v in local.items()} | {"sum": round(local_total, 3),
                                                                                   "wall": round(local_wall, 3)}},
        "overhead_ratio": round(ratio, 4), "target_per_push_s": TARGET_S, "aborted": aborted,
    }))


if __name__ == "__main__":
    main()
