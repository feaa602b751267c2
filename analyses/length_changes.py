"""Why trials changed outcome between a run with 20 cm pushes only and one with several lengths.

    python analyses/length_changes.py runs/issue34/exp2-cnn-s0-l20 runs/issue34/exp2-cnn-s0

For each trial in both runs: its outcome in each, the first push at which the two trials chose
differently (a shorter push of the same handle, or another proposal), and the lengths the second
run executed. Runs repeat exactly, so up to that push the two trials are the same trial.
Prints one line per changed trial, then counts over all trials.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from singulate.runs import final_records  # noqa: E402


def first_divergence(before: dict, after: dict) -> tuple[int | None, str]:
    """The first push (1-based) whose executed push differs, and how: another choice, or the same
    push on a state the same push before it left otherwise (its plan drew other samples: the
    planner seeds each proposal by its index, docs/protocol.md "Seeds", and the indices move
    when a handle has three lengths)."""
    for k, (a, b) in enumerate(zip(before.get("after_push", []), after.get("after_push", [])), start=1):
        if a["start"] != b["start"] or a["direction"] != b["direction"]:
            return k, "another handle or direction" + ("" if k == 1 else f", after the same push {k - 1}")
        if abs(a["length"] - b["length"]) > 1e-9:
            return k, f"the same handle, {100 * b['length']:.0f} cm in place of {100 * a['length']:.0f}"
    return None, "the same pushes throughout"


def compare(before_dir: Path, after_dir: Path) -> None:
    before = {r["trial_id"]: r for r in final_records(before_dir)}
    after = {r["trial_id"]: r for r in final_records(after_dir)}
    counts = {"trials": 0, "changed": 0, "diverged": 0, "diverged_at_push_1": 0, "shorter_executed_trials": 0}
    for trial_id in sorted(set(before) & set(after)):
        a, b = before[trial_id], after[trial_id]
        counts["trials"] += 1
        push, how = first_divergence(a, b)
        counts["diverged"] += push is not None
        counts["diverged_at_push_1"] += push == 1
        lengths = [round(100 * p["length"]) for p in b.get("after_push", [])]
        counts["shorter_executed_trials"] += any(n < 20 for n in lengths)
        if bool(a.get("success")) != bool(b.get("success")):
            counts["changed"] += 1
            print(f"{trial_id}: {a['termination']} after {a['pushes']} -> {b['termination']} after {b['pushes']}; "
                  f"first different push: {push} ({how}); lengths executed (cm): {lengths}")
    print(counts)


if __name__ == "__main__":
    compare(Path(sys.argv[1]), Path(sys.argv[2]))
