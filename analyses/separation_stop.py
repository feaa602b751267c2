"""How the "separation" stop rule would have done, at each gap, on trials run without it.

    python analyses/separation_stop.py RUN_DIR [more run directories]

The runs must be made with the referee stop and a robot that never stops by itself
(``SINGULATE_STOP_RULE=scores SINGULATE_POSITIVE_THRESHOLD=1e-6``): each push's record then holds
the gaps perception saw after it (``seen_gaps``) beside the referee's check, up to the first
success. For each gap t the rule (stop at the first push after which perception sees n_objects
groups at least t apart) is replayed per trial:
- ``false_stop``: it would have stopped before the referee's first success (at the start's frame
  too, where the record has it), or on a pile that was never singulated (a trial lost: "gave up
  on a pile not singulated");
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


def replay(records: list[dict], gap: float) -> dict:
    trials = false_stop = singulated = seen_at_success = 0
    for r in records:
        pushes = r.get("after_push") or []
        if r.get("termination") == "aborted" or r.get("initial_success") or not pushes:
            continue
        if any(p.get("seen_gaps") is None for p in pushes):
            raise SystemExit(f"{r['trial_id']}: pushes without seen_gaps (a run before the separation rule?)")
        trials += 1
        n = r["n_objects"]
        initial = r.get("initial_seen_gaps")   # the start's frame, where the run recorded it
        apart = [groups_apart(p["seen_gaps"], gap) >= n for p in pushes]
        if initial is not None and groups_apart(initial, gap) >= n:
            false_stop += 1   # it would not have pushed at all
            continue
        success = [bool(p["success"]) for p in pushes]
        first_success = next((k for k, ok in enumerate(success) if ok), None)
        first_apart = next((k for k, ok in enumerate(apart) if ok), None)
        if first_apart is not None and (first_success is None or first_apart < first_success):
            false_stop += 1
        if first_success is not None:
            singulated += 1
            seen_at_success += apart[first_success]
    return {"gap": gap, "trials": trials, "false_stop": false_stop,
            "false_stop_share": round(false_stop / trials, 4) if trials else None, "singulated": singulated,
            "seen_at_success": seen_at_success,
            "seen_at_success_share": round(seen_at_success / singulated, 4) if singulated else None}


def main(argv: list[str]) -> None:
    records = [r for run in argv for r in final_records(Path(run))]
    for gap in GAPS:
        print(json.dumps(replay(records, gap)))


if __name__ == "__main__":
    main(sys.argv[1:])
