"""The cnn ranker's clearance check, on and off: what the robot would push on held-out frames.

    python analyses/clearance_policy.py [--weights dense-f3] [--data DIR ...] [--factors 0 0.25 0.55 1]

On every held-out frame with planner verdicts (``collect --verdicts``: the planner's verdict on
each proposal alone), the stack's decision is replayed: the cnn ranker's scores (the network's p
corrected by the weights' decision threshold), the planner trying the positive ones (score >= 0.5)
in rank order, at most ``PlannerConfig.max_attempts``, and the first with a plan being pushed.
Each frame ends ``hit`` (that push singulates in the counterfactual), ``miss``, ``no_plan`` or
``stop`` (no positive score). A proposal is **blocked** where the collecting ranker scored it 0:
the collections must have been made by the cnn ranker with its clearance check on (every sitting
before the ``clearance`` setting, or one recording ``clearance_check`` true), which scores exactly
those 0; others are refused. For each factor f, a blocked proposal's p is multiplied by f: 0 is the clearance
check on, 1 is off. Prints one JSON line per factor (hits over the frames where some proposal
singulates), then one with the planner's plan rate of singulating proposals, blocked and free.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import attempt_order  # noqa: E402
from services.ranker.rankers import balanced  # noqa: E402
from shared.protocol import DEFAULT_POSITIVE_THRESHOLD  # noqa: E402
from shared.push_cnn.dense import COLLECTION, DenseFrame, dense_frames  # noqa: E402
from shared.push_cnn.network import decision_threshold, load_network, probabilities  # noqa: E402

PLAN = 0   # singulate/collect.VERDICTS[0]
DATA = ("data/dense-p1-1", "data/dense-f2-2", "data/dense-f3-3")


def outcome(p: np.ndarray, blocked: np.ndarray, frame: DenseFrame, factor: float, t: float, attempts: int) -> str:
    tried = np.array(attempt_order(balanced(np.where(blocked, p * factor, p), t), DEFAULT_POSITIVE_THRESHOLD,
                                   attempts), dtype=np.int64)
    if not len(tried):
        return "stop"
    planned = tried[frame.verdicts[tried] == PLAN]
    return "no_plan" if not len(planned) else ("hit" if frame.labels[planned[0]] else "miss")


def frames_with_verdicts(directories: list[Path]):
    for directory in directories:
        collection = json.loads((directory / COLLECTION).read_text())
        # sittings before the clearance setting record no clearance_check: the check was always on
        checked = [sitting.get("ranker", {}).get("clearance_check", True) for sitting in collection["sittings"]]
        if collection["policy"] != "cnn" or not all(checked):
            raise SystemExit(f"{directory}: not collected by the cnn ranker with its clearance check on, so its "
                             "scores do not say which proposals the check blocks")
        for frame in dense_frames(directory):
            if frame.verdicts is not None and (frame.verdicts != 255).all():
                yield frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", default="dense-f3")
    parser.add_argument("--data", nargs="+", default=list(DATA))
    parser.add_argument("--factors", nargs="+", type=float, default=[0.0, 0.25, 0.55, 1.0])
    args = parser.parse_args()
    net, _, manifest = load_network(args.weights)
    t, attempts = decision_threshold(manifest), PlannerConfig().max_attempts
    counts = {f: Counter() for f in args.factors}
    plans = Counter()
    for frame in frames_with_verdicts([Path(d) for d in args.data]):
        p, blocked, positive = probabilities(net, frame.inputs, frame.lengths), frame.scores == 0, frame.labels > 0
        for f in args.factors:
            counts[f][("with_positive" if positive.any() else "without_positive", outcome(p, blocked, frame, f, t,
                                                                                            attempts))] += 1
        for name, rows in (("blocked", positive & blocked), ("free", positive & ~blocked)):
            plans[name] += int(rows.sum())
            plans[name + "_planned"] += int((frame.verdicts[rows] == PLAN).sum())
    for f, c in counts.items():
        frames = sum(n for (kind, _), n in c.items() if kind == "with_positive")
        hits = c[("with_positive", "hit")]
        print(json.dumps({"weights": args.weights, "decision_threshold": round(t, 6), "blocked_factor": f,
                          "frames_with_positive": frames, "hits": hits, "hit_rate": round(hits / max(frames, 1), 4),
                          "outcomes": {f"{kind} {o}": n for (kind, o), n in sorted(c.items())}}))
    rates = {name: {"n": plans[name], "planned": plans[f"{name}_planned"],
                    "plan_rate": round(plans[f"{name}_planned"] / max(plans[name], 1), 4)}
             for name in ("blocked", "free")}
    print(json.dumps({"singulating_proposals": rates}))


if __name__ == "__main__":
    main()
