"""How often the executor has a plan for a push that would singulate, by pile size.

    python benchmarks/executable_positives.py data/dense-f4-5 [more dense collections]

Reads the held-out frames of dense collections made with ``--verdicts`` (the planner's verdict on
every proposal alone) and counts, for piles of 3-4, 5-6 and 7-8 objects: frames with a proposal
whose counterfactual label is positive, frames where one of those has a plan, the share of
positive proposals with a plan, and the refusal codes of the others. Reads collected labels only
(no simulation). Prints a line per pile size, then one line of JSON.
"""

from __future__ import annotations

import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import records  # noqa: E402
from shared.push_cnn.dense import TRIALS, dense_frames  # noqa: E402
from singulate.collect import VERDICTS  # noqa: E402

NOT_ASKED = 255
PLAN = VERDICTS.index("plan")


def pile(n_objects: int) -> str:
    return "3-4" if n_objects <= 4 else "5-6" if n_objects <= 6 else "7-8"


def count(directories: list[Path]) -> dict[str, dict]:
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
    return {size: dict(figures[size]) | {"refusals_of_positives": dict(refusals[size].most_common())}
            for size in sorted(figures)}


def main() -> None:
    directories = [Path(d) for d in sys.argv[1:]] or [Path("data/dense-f4-5")]
    result = count(directories)
    for size, f in result.items():
        print(f"{size} objects: {f['frames']} frames; a positive proposal in {f['frames_with_a_positive']}, "
              f"a positive with a plan in {f['frames_with_a_planned_positive']}; "
              f"{f['positive_planned']}/{f['positive']} positives have a plan; "
              f"refusals of the others: {f['refusals_of_positives']}")
    print(json.dumps({"benchmark": "executable_positives", "directories": [str(d) for d in directories],
                      "by_pile": result}))


if __name__ == "__main__":
    main()
