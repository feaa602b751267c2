"""Where a ranker's regret on a dense data set comes from: the outcome class of each frame's best
proposal and of the ranker's first choice, by the one-push oracle's values (privileged/oracle.py).

    python analyses/regret_anatomy.py data/convex-val-f9m --weights convex-g1-sharpm [more weights]

Classes of a value v: ``all`` (1.0, every object singulated), ``singulates`` (0.75-0.99),
``clearance`` (0.6-0.7, room gained), ``nothing`` (0.5), ``blocked`` (0.4 and ``proposal_blocked``:
the fingers' way down passes through an object, no gripper can make it), ``closes`` (0.4
otherwise: clearance lost), ``harm`` (0.3 or 0.45: fewer objects singulated) and ``off_table``
(0.1). The first choice is the highest score, with no planner (the data has no verdicts): a
blocked choice, which a planner might refuse, counts at 0.4 as in ``dataset validate``'s
``mean_regret``. Prints one JSON line per weights: the best proposals' classes, the first
choices' classes, the mean regret by the best's class (they add up to the mean regret), and the
mean regret were every blocked proposal left out of both (a privileged stand-in for "the first
choice with a plan", for comparison only).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from privileged.oracle import BLOCKED_SCORE as BLOCKED  # noqa: E402  (also a push that closes clearance)
from shared.push_cnn.dense import dense_frames  # noqa: E402
from shared.push_cnn.network import load_network, probabilities  # noqa: E402


def outcome_class(v: float, blocked: bool = False) -> str:
    if blocked:
        return "blocked"
    if v >= 0.999:
        return "all"
    if v >= 0.75:
        return "singulates"
    if v >= 0.6:
        return "clearance"
    if v >= 0.5:
        return "nothing"
    if abs(v - BLOCKED) < 1e-6:
        return "closes"
    return "off_table" if v <= 0.1001 else "harm"


def anatomy(frames: list, net) -> dict:
    best, chosen, by_best = Counter(), Counter(), Counter()
    unblocked = []
    for f in frames:
        v = f.values.astype(np.float64)
        blocked = np.zeros(len(v), bool) if f.blocked is None else f.blocked > 0
        p = probabilities(net, f.inputs, f.lengths)
        k, top = int(np.argmax(p)), int(np.argmax(v))
        best[outcome_class(v[top], blocked[top])] += 1
        chosen[outcome_class(v[k], blocked[k])] += 1
        by_best[outcome_class(v[top], blocked[top])] += v[top] - v[k]
        free = ~blocked
        if free.any():
            unblocked.append(v[free].max() - v[free][int(np.argmax(p[free]))])
    n = len(frames)
    return {"frames": n, "best": dict(best), "first_choice": dict(chosen),
            "mean_regret": round(sum(by_best.values()) / n, 4),
            "mean_regret_by_best": {k: round(x / n, 4) for k, x in by_best.items()},
            "mean_regret_unblocked": round(float(np.mean(unblocked)), 4) if unblocked else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", type=Path, help="a dense collection with proposal values")
    parser.add_argument("--weights", nargs="+", required=True)
    args = parser.parse_args()
    frames = [f for f in dense_frames(args.data) if f.values is not None]
    for weights in args.weights:
        net = load_network(weights)[0]
        print(json.dumps({"data": str(args.data), "weights": weights} | anatomy(frames, net)), flush=True)


if __name__ == "__main__":
    main()
