"""How often the executor has a plan for a push that would singulate, by pile size.

    python analyses/executable_positives.py data/dense-f4-5 [more dense collections] [--weights W ...]

Reads the held-out frames of dense collections made with ``--verdicts`` (the planner's verdict on
every proposal alone) and counts, for piles of 3-4, 5-6 and 7-8 objects: frames with a proposal
whose counterfactual label is positive, frames where one of those has a plan, the share of
positive proposals with a plan, and the refusal codes of the others. With ``--weights``, also
each network's top-1 hit (its best proposal with a plan would singulate) over the frames where
one with a plan would, against a random proposal with a plan (the expected count). Reads
collected labels only (no simulation). Prints a line per pile size, then one line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import records  # noqa: E402
from shared.push_cnn.dense import TRIALS, dense_frames  # noqa: E402
from shared.push_cnn.network import load_network, probabilities  # noqa: E402
from shared.push_cnn.validation import frame_top1_executable  # noqa: E402
from singulate.collect import VERDICTS  # noqa: E402

NOT_ASKED = 255
PLAN = VERDICTS.index("plan")


def pile(n_objects: int) -> str:
    return "3-4" if n_objects <= 4 else "5-6" if n_objects <= 6 else "7-8"


def count(directories: list[Path], weights: list[str]) -> dict[str, dict]:
    nets = {name: load_network(name)[0] for name in weights}
    figures: dict[str, Counter] = defaultdict(Counter)
    refusals: dict[str, Counter] = defaultdict(Counter)
    for directory in directories:
        n_objects = {t["trial_id"]: t["n_objects"] for t in records.ResultsLog(directory / TRIALS).records()}
        for frame in dense_frames(directory):
            if frame.verdicts is None or (frame.verdicts == NOT_ASKED).all():
                continue
            size = pile(n_objects[frame.line["trial_id"]])
            positive, planned = frame.labels.astype(bool), frame.verdicts == PLAN
            f = figures[size]
            f["frames"] += 1
            f["proposals"] += len(positive)
            f["positive"] += int(positive.sum())
            f["positive_planned"] += int((positive & planned).sum())
            f["frames_with_a_positive"] += int(positive.any())
            f["frames_with_a_planned_positive"] += int((positive & planned).any())
            refusals[size].update(VERDICTS[v] for v in frame.verdicts[positive & ~planned])
            if (positive & planned).any():
                f["random_top1"] += float((positive & planned).sum() / planned.sum())
                one_frame, asked = np.zeros(len(positive)), np.ones(len(positive), bool)
                for name, net in nets.items():
                    p = probabilities(net, frame.inputs, frame.lengths)
                    hits, _ = frame_top1_executable(p, frame.labels, one_frame,
                                                    planned, asked)
                    f[f"top1_{name}"] += hits
    return {size: {k: round(v, 2) for k, v in figures[size].items()}
            | {"refusals_of_positives": dict(refusals[size].most_common())}
            for size in sorted(figures)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("directories", nargs="*", default=["data/dense-f4-5"])
    parser.add_argument("--weights", nargs="*", default=[], help="networks whose top-1 hits to count")
    args = parser.parse_args()
    directories = [Path(d) for d in args.directories]
    result = count(directories, args.weights)
    for size, f in result.items():
        hits = "".join(f"; top-1 {name} {f.get(f'top1_{name}', 0)}" for name in args.weights)
        print(f"{size} objects: {f['frames']} frames; a positive proposal in {f['frames_with_a_positive']}, "
              f"a positive with a plan in {f['frames_with_a_planned_positive']}; "
              f"{f['positive_planned']}/{f['positive']} positives have a plan; "
              f"refusals of the others: {f['refusals_of_positives']}; "
              f"top-1 random {f.get('random_top1', 0):.1f}{hits}")
    print(json.dumps({"benchmark": "executable_positives", "directories": [str(d) for d in directories],
                      "by_pile": result}))


if __name__ == "__main__":
    main()
