"""What limits the oracle: its failed trials, and each of their pushes, by cause.

    python analyses/oracle_limits.py runs/experiments/exp1-oracle [more run directories]

A failed trial ends ``no_positive_proposal`` (every push would do harm), ``no_plan`` (none of
the pushes worth making has a plan) or ``budget``. The pushes of a failed trial are counted as
``top_choice_planned`` (the oracle's favourite was executed), ``top_choice_unplannable`` (the
planner refused the higher-ranked ones: the executed push was the k-th tried, k > 1), and, by the
executed push's oracle score, ``would_help`` (>= 0.6: it was to singulate or open clearance) or
``nothing_helps`` (0.5: no push the planner could make was to change anything for the better).
Prints one JSON line per run directory.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from singulate.runs import final_records  # noqa: E402


def limits(run_dir: Path) -> dict:
    records = final_records(run_dir)
    failed = [r for r in records if not r.get("success")]
    ends: dict[str, int] = {}
    pushes = {"top_choice_planned": 0, "top_choice_unplannable": 0, "would_help": 0, "nothing_helps": 0}
    for r in failed:
        ends[r["termination"]] = ends.get(r["termination"], 0) + 1
        for p in r.get("after_push", []):
            pushes["top_choice_planned" if p.get("plan_attempts", 1) <= 1 else "top_choice_unplannable"] += 1
            pushes["would_help" if p.get("score", 0.0) >= 0.6 else "nothing_helps"] += 1
    return {"run": str(run_dir), "trials": len(records), "success": len(records) - len(failed),
            "failed_by_termination": ends, "pushes_of_failed_trials": pushes}


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(json.dumps(limits(Path(arg))))
