"""How the "separation" stop rule would have done, at each gap, on trials run without it.

    python analyses/separation_stop.py RUN_DIR [more run directories]

The runs must be made with the referee stop and a robot that never stops by itself
(``SINGULATE_STOP_RULE=scores SINGULATE_POSITIVE_THRESHOLD=1e-6``): each push's record then holds
the gaps perception saw after it (``seen_gaps``) beside the referee's check, up to the first
success. For each gap t the rule (stop at the first push after which perception sees n_objects
groups at least t apart) is replayed per trial:
- ``false_stop``: it would have stopped before the referee's first success (at the start's frame
  too, where the record has it), or on a pile that was never singulated (a trial lost: "gave up
  on a pile not singulated"; ``stop_outcome``, shared with analyses/separation_tuning.py);
- ``seen_at_success``: of the trials singulated, it sees the pile apart at that very push (the
  robot stops at once instead of pushing on).
Prints one JSON line per gap.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared.protocol import groups_apart  # noqa: E402
from singulate.runs import final_records  # noqa: E402

GAPS = (0.03, 0.035, 0.04, 0.045, 0.05, 0.06)


def stop_outcome(apart: list[bool], success: list[bool]) -> tuple[bool, bool | None]:
    """One trial's frames in order (perception sees the pile apart; the referee says singulated):
    whether the rule stops before the first success (or on a pile never singulated), and whether
    it sees the pile apart at that first success (None: never singulated)."""
    first_success = next((k for k, ok in enumerate(success) if ok), None)
    first_apart = next((k for k, ok in enumerate(apart) if ok), None)
    false_stop = first_apart is not None and (first_success is None or first_apart < first_success)
    return false_stop, None if first_success is None else apart[first_success]


def tally(outcomes: list[tuple[bool, bool | None]]) -> dict:
    """The counts of ``stop_outcome`` over trials."""
    singulated = [seen for _, seen in outcomes if seen is not None]
    return {"trials": len(outcomes), "false_stop": sum(f for f, _ in outcomes), "singulated": len(singulated),
            "seen_at_success": sum(singulated)}


def replay(records: list[dict], gap: float) -> dict:
    outcomes = []
    for r in records:
        pushes = r.get("after_push") or []
        if r.get("termination") == "aborted" or r.get("initial_success") or not pushes:
            continue
        if any(p.get("seen_gaps") is None for p in pushes):
            raise SystemExit(f"{r['trial_id']}: pushes without seen_gaps (a run before the separation rule?)")
        n = r["n_objects"]
        frames = [p["seen_gaps"] for p in pushes]
        success = [bool(p["success"]) for p in pushes]
        if r.get("initial_seen_gaps") is not None:   # the start's frame, where the run recorded it
            frames, success = [r["initial_seen_gaps"], *frames], [False, *success]
        outcomes.append(stop_outcome([groups_apart(g, gap) >= n for g in frames], success))
    counts = tally(outcomes)
    trials, singulated = counts["trials"], counts["singulated"]
    return {"gap": gap, **counts, "false_stop_share": round(counts["false_stop"] / trials, 4) if trials else None,
            "seen_at_success_share": round(counts["seen_at_success"] / singulated, 4) if singulated else None}


def main(argv: list[str]) -> None:
    records = [r for run in argv for r in final_records(Path(run))]
    for gap in GAPS:
        print(json.dumps(replay(records, gap)))


if __name__ == "__main__":
    main(sys.argv[1:])
