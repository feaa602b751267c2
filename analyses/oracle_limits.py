"""What limits the oracle: its failed trials, and each of their pushes, by cause.

    python analyses/oracle_limits.py runs/experiments/exp1-oracle [more run directories]

A failed trial ends ``no_positive_proposal`` (every push would do harm), ``no_plan`` (none of
the pushes worth making has a plan) or ``budget``. The pushes of a failed trial are counted as
``top_choice_planned`` (the oracle's favourite was executed), ``top_choice_unplannable`` (the
planner refused the higher-ranked ones: the executed push was the k-th tried, k > 1), and, by the
executed push's oracle score, ``would_help`` (>= 0.6: it was to singulate or open clearance) or
``nothing_helps`` (0.5: no push the planner could make was to change anything for the better).
``promises`` checks the oracle's word against the robot's: of the executed pushes the oracle
scored 1.0 (its counterfactual push singulated every object), how many were its favourite (planned
at the first attempt) and how many left the pile singulated when the robot made them; and of those
scored 0.95 (the look-ahead's two-push path to singulated, ``oracle2``), how many were followed by
singulation within the next push. Prints one JSON line per run directory.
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
            "failed_by_termination": ends, "pushes_of_failed_trials": pushes, "promises": promises(records)}


def promises(records: list[dict]) -> dict:
    """What the pushes promised to singulate did (the module's docstring)."""
    out = {"scored_1": 0, "scored_1_first_choice": 0, "scored_1_singulated": 0, "scored_1_cut_short": 0,
           "scored_1_min_distance_cm": {"singulated": [], "not": []},
           "scored_0_95": 0, "scored_0_95_singulated_within_one_more": 0}
    for r in records:
        pushes = r.get("after_push", [])
        for k, p in enumerate(pushes):
            score = p.get("score") or 0.0
            if score >= 0.999:
                out["scored_1"] += 1
                out["scored_1_first_choice"] += p.get("plan_attempts", 1) <= 1
                out["scored_1_singulated"] += bool(p.get("success"))
                # the planner cut the push short of the length the counterfactual pushed (the arm's reach)
                out["scored_1_cut_short"] += (p.get("push_length") or p["length"]) < 0.95 * p["length"]
                kind = "singulated" if p.get("success") else "not"
                out["scored_1_min_distance_cm"][kind].append(round(100 * (p.get("min_distance") or 0.0), 1))
            elif abs(score - 0.95) < 1e-6:
                out["scored_0_95"] += 1
                out["scored_0_95_singulated_within_one_more"] += any(bool(q.get("success")) for q in pushes[k:k + 2])
    return out


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(json.dumps(limits(Path(arg))))
