"""Repeat benchmark: the same bench command twice, the second time beside CPU-heavy jobs, and
whether the trials came out the same (issue "Experiments a researcher can trust").

    python benchmarks/bench_repeat.py [--experiment 1] [--ranker baseline] [--trials 4] [--seed 0]
                                      [--burners 2] [--out DIR]
    python benchmarks/bench_repeat.py --compare RUN_A RUN_B

Runs ``singulate bench`` into ``OUT/A`` with nothing else started, then into ``OUT/B`` with
``--burners`` busy processes beside it, each run on its own private stack; or compares two run
directories that exist. Per trial it compares termination, push count, success, the proposals
chosen, and the final object positions (within 1 mm). Prints each difference, then one JSON line
with ``trials``, ``identical_trials``, ``differences`` and the wall time of each run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from singulate import runs  # noqa: E402


def bench_run(args: argparse.Namespace, out: Path, burners: int) -> float:
    command = [sys.executable, "-m", "singulate.cli", "bench", "--experiment", str(args.experiment), "--ranker",
               args.ranker, "--trials", str(args.trials), "--seed", str(args.seed), "--out", str(out),
               "--no-recording"]
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(burners)]
    began = time.perf_counter()
    try:
        subprocess.run(command, check=True)
    finally:
        for b in busy:
            b.kill()
    return time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiment", type=int, default=1)
    parser.add_argument("--ranker", default="baseline")
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--burners", type=int, default=2, help="busy processes beside the second run")
    parser.add_argument("--out", help="where A and B go (default runs/repeat-<time>)")
    parser.add_argument("--compare", nargs=2, metavar="RUN", help="only compare two run directories")
    args = parser.parse_args()
    walls: dict[str, float] = {}
    if args.compare:
        a, b = map(Path, args.compare)
    else:
        root = Path(args.out or f"runs/repeat-{time.strftime('%Y%m%d-%H%M%S')}")
        a, b = root / "A", root / "B"
        walls = {"A_s": round(bench_run(args, a, 0), 1), "B_s": round(bench_run(args, b, args.burners), 1)}
    first, second = (list(runs.finished_trials(d).values()) for d in (a, b))
    differences = runs.compare_runs(first, second)
    for line in differences:
        print(line)
    differing = {line.split(":")[0] for line in differences}
    trials = sorted({r["trial_id"] for r in first} | {r["trial_id"] for r in second})
    print(json.dumps({"benchmark": "repeat", "runs": [str(a), str(b)], "trials": len(trials),
                      "identical_trials": sum(t not in differing for t in trials), "differences": len(differences),
                      **walls}))


if __name__ == "__main__":
    main()
