"""Lanes benchmark: trials per minute of one run over N lanes on this host, against one lane.

    python benchmarks/bench_lanes.py [--lanes 1 3] [--scenes 9] [--ranker baseline]

For each N, ``singulate up --lanes N`` (as a Stack, without a Rerun sink) and one ``bench
--lanes auto`` over the first ``--scenes`` exp1 scenes, seed 0; the clock runs from the bench's
start to its end, the stacks' start left out. Prints one JSON line: per N the trials, minutes,
trials per minute, successes, the CPU seconds each process used over the run (``/proc``) and the
cores they kept busy on average, and the ratio of each N's rate to the first's. Honest only with
nothing else running: every lane shares this machine's cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from singulate.bench import BenchOptions, bench, experiment_scenes  # noqa: E402
from singulate.launcher import Stack, StackOptions  # noqa: E402


def cpu_seconds(pids: dict[str, int]) -> dict[str, float]:
    """User and system CPU seconds of each process and its reaped children, by name."""
    out = {}
    for name, pid in pids.items():
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[name] = sum(int(v) for v in fields[11:15]) / os.sysconf("SC_CLK_TCK")
    return out


def one(lanes: int, scenes: int, ranker: str, root: Path) -> dict:
    options = StackOptions(namespace=f"benchlanes{lanes}", router_port=0, rerun=False, run_dir=root / f"stack{lanes}",
                           lanes=lanes, extra_env={"SINGULATE_RANKER": ranker})
    with Stack(options) as stack:
        stack.wait_ready(timeout=600)
        run = BenchOptions(experiment=1, scenes=experiment_scenes(1, scenes), ranker=ranker, out=root / f"run{lanes}",
                           record=False, lanes="auto")
        pids = stack.pids()
        before, began = cpu_seconds(pids), time.perf_counter()
        _, records = bench(stack.session_config, run)
        minutes = (time.perf_counter() - began) / 60
        used = {name: round(t - before.get(name, 0.0), 1) for name, t in cpu_seconds(pids).items()}
    return {"lanes": lanes, "trials": len(records), "minutes": round(minutes, 2),
            "trials_per_minute": round(len(records) / minutes, 3), "success": sum(r["success"] for r in records),
            "cpu_s": used, "cores_busy": round(sum(used.values()) / (60 * minutes), 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lanes", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--scenes", type=int, default=9)
    parser.add_argument("--ranker", default="baseline")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [one(n, args.scenes, args.ranker, Path(tmp)) for n in args.lanes]
    first = rows[0]["trials_per_minute"]
    for row in rows:
        row["ratio"] = round(row["trials_per_minute"] / first, 3)
    print(json.dumps({"benchmark": "lanes", "scenes": args.scenes, "ranker": args.ranker, "runs": rows}))


if __name__ == "__main__":
    main()
