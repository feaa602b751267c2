"""Push-CNN ranker benchmark: the time to score 200 proposals of one 960 x 540 frame, inputs
included (the ``cnn`` ranker's whole ``rank`` call), and the validation accuracy and average
precision of the shipped weights on the held-out scenes of the collected data.

    python benchmarks/bench_ranker.py [--proposals 200] [--repeat 30] [--weights W ...] [--clearance auto|on|off]
                                      [--data DIR ... | --no-validation]

The frame is a generated training-family scene, rendered and perceived in this process; its
proposals are repeated (angles jittered) up to ``--proposals``. Validation uses every scene of
the data directories in the validation split (docs/push_cnn.md); by default the directories the
aggregated weights were trained on. The timing is of the last ``--weights``, with the ranker's
clearance check as ``--clearance`` says (auto: on for weights of executed pushes, off for dense
ones). Prints the figures, then one line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from services.perception.codec import proposals_body  # noqa: E402
from services.perception.core import perceive  # noqa: E402
from services.ranker.config import CLEARANCE_MODES  # noqa: E402
from services.ranker.rankers import RankerOptions, make_ranker  # noqa: E402
from services.simrobot.codec import frame_body  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from shared.push_cnn.input import encode_frame  # noqa: E402
from shared.push_cnn.network import load_network, resolve_weights  # noqa: E402
from shared.push_cnn.training import evaluate, load_data  # noqa: E402
from shared.robot import pr2  # noqa: E402
from singulate.collect import scene_for  # noqa: E402

TARGET_MS = 50.0


def rank_request(m: int) -> dict:
    sim = Simulation()
    sim.load(scene_for(0, seed=999))
    sim.settle(2.0)
    frame = sim.render()
    body = frame_body(frame, "bench.000001", "bench", None)
    joints = dict(zip(frame.joint_names, frame.joint_positions.tolist()))
    seen = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera, robot=pr2.arm_capsules(joints))
    p = proposals_body(body, seen, 0.0)
    columns = p["proposals"]
    n = len(columns["angle"])
    if n == 0:
        raise SystemExit("the benchmark frame has no proposals")
    pick = np.arange(m) % n
    jitter = np.random.default_rng(0).uniform(-0.2, 0.2, m) * (np.arange(m) >= n)
    tiled = {name: np.asarray(column)[pick] for name, column in columns.items()}
    tiled["angle"] = tiled["angle"] + jitter
    return {"frame_id": body["frame_id"], "trial": {"trial_id": "bench", "push": 0}, "rgb": body["rgb"],
            "depth": body["depth"], "K": body["K"], "T_base_camera": body["T_base_camera"], "table": p["table"],
            "segments": p["segments"], "proposals": tiled, "original": n}


def timing(ranker, request: dict, repeat: int) -> dict[str, float]:
    """p50 and p95 of the whole rank call, and p50 of the inputs alone, in ms."""
    for _ in range(3):
        ranker.rank(request)
    total, inputs = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        encode_frame(request["segments"], request["depth"], request["K"], request["T_base_camera"],
                     request["table"], request["proposals"])
        t1 = time.perf_counter()
        ranker.rank(request)
        t2 = time.perf_counter()
        inputs.append(t1 - t0)
        total.append(t2 - t1)
    return {"p50": round(1000 * float(np.median(total)), 2), "p95": round(1000 * float(np.percentile(total, 95)), 2),
            "inputs_p50": round(1000 * float(np.median(inputs)), 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--proposals", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=30)
    parser.add_argument("--weights", nargs="+", default=["vanilla", "aggregated"])
    parser.add_argument("--clearance", choices=CLEARANCE_MODES, default="auto")
    parser.add_argument("--data", nargs="*", help="data directories (default: the aggregated weights' own)")
    parser.add_argument("--no-validation", action="store_true", help="the timing only")
    args = parser.parse_args()

    request = rank_request(args.proposals)
    ranker = make_ranker("cnn", RankerOptions(weights=args.weights[-1], clearance=args.clearance))
    ms = timing(ranker, request, args.repeat)
    print(f"score {args.proposals} proposals ({request['original']} perceived, repeated), inputs included, "
          f"{args.weights[-1]}, clearance check {'on' if ranker.clearance_check else 'off'}, "
          f"{torch.get_num_threads()} threads: p50 {ms['p50']:.1f} ms, p95 {ms['p95']:.1f} ms "
          f"(inputs alone {ms['inputs_p50']:.1f} ms; target <= {TARGET_MS:.0f} ms)")

    if args.no_validation:
        dirs = []
    elif args.data:
        dirs = [Path(d) for d in args.data]
    else:   # the last weights' own data directories (relative ones are the repository's)
        dirs = [ROOT / d["directory"] for d in ranker.manifest["dataset"]["directories"]]
    validation = {}
    for name in args.weights if dirs else []:
        net, digest, _ = load_network(name)
        present = [d for d in dirs if (d / "interactions.jsonl").exists()]
        if not present:
            print(f"{name}: none of its data directories is here ({[str(d) for d in dirs]}): no validation figures")
            continue
        data = load_data(present)
        val = np.flatnonzero(data.split == "val")
        figures = evaluate(net, data.inputs[val], data.labels[val], data.lengths[val])
        rows = {}
        for policy in sorted({line["policy"] for line in data.lines}):
            mine = np.array([i for i in val if data.lines[i]["policy"] == policy])
            if len(mine):
                rows[policy] = evaluate(net, data.inputs[mine], data.labels[mine], data.lengths[mine])
        validation[name] = {"sha256": digest, "all": figures, "by_policy": rows}
        print(f"{name} ({resolve_weights(name).name}, sha256 {digest[:12]}): validation {figures['n']} pushes "
              f"({int(data.labels[val].sum())} positive): accuracy {figures['accuracy']:.3f}, average precision "
              f"{figures['average_precision']:.3f}, precision {figures['precision']:.3f}, "
              f"recall {figures['recall']:.3f}"
              + "".join(f"; {p}: acc {r['accuracy']:.3f} AP {r['average_precision']:.3f} (n {r['n']})"
                        for p, r in rows.items()))
    print(json.dumps({"benchmark": "ranker", "proposals": args.proposals, "threads": torch.get_num_threads(),
                      "weights": args.weights[-1], "clearance_check": ranker.clearance_check,
                      "score_ms": ms, "target_ms": TARGET_MS, "validation": validation}))


if __name__ == "__main__":
    main()
