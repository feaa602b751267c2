"""How fast a trial's recording loads, and how live it is (issue 19).

Runs one exp1 trial (`singulate trial`, a private stack on a namespace of its own, its run
directory under /tmp unless --out), or reads a given recording, and prints:

- the recording's chunk count (`rerun rrd stats`), its size and the trial's push count;
- the time `rerun rrd print` takes to read it (best of 3);
- the live lag: the most wall time from the simulation reaching a pose to the batch that holds
  it being sent to the sink (simrobot's own count, per motion, from the trial's log); a batch
  holds at most 0.5 s of simulated time;
- with --view: the time `scripts/view_check.sh` takes until its screenshot of the last step, the
  trial's final state: alone (--last-only: load, one step) and after every step.

Targets: at most 100 + 60 x pushes chunks, a live lag of at most 1 s.

    .venv/bin/python benchmarks/bench_recording.py [--scene scenes/exp1/023.json] [--ranker baseline]
    .venv/bin/python benchmarks/bench_recording.py --recording runs/ID/recording.rrd
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / ".venv" / "bin"
LAG = re.compile(r"motion logged in (\d+) batches, live lag at most ([0-9.]+) s")


def chunk_count(recording: Path) -> int:
    """``num_chunks`` of ``rerun rrd stats`` (it groups thousands with thin spaces)."""
    done = subprocess.run([str(BIN / "rerun"), "rrd", "stats", str(recording)], capture_output=True, text=True,
                          timeout=600)
    found = re.search(r"num_chunks = (\d[\d \u2009\u202f\u00a0]*)", done.stdout + done.stderr)
    if done.returncode != 0 or found is None:
        raise SystemExit(f"rerun rrd stats {recording} failed: {(done.stderr or done.stdout)[-500:]}")
    return int(re.sub(r"\D", "", found.group(1)))


def read_seconds(recording: Path, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        began = time.perf_counter()
        subprocess.run([str(BIN / "rerun"), "rrd", "print", str(recording)], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, timeout=600, check=True)
        best = min(best, time.perf_counter() - began)
    return best


def pushes_of(run_dir: Path) -> int | None:
    results = run_dir / "results.jsonl"
    if not results.is_file():
        return None
    return sum(json.loads(line)["pushes"] for line in results.read_text().splitlines() if line.strip())


def run_trial(scene: str, ranker: str, out: Path) -> str:
    """One trial on a private stack; its output (the services' log lines included)."""
    argv = [str(BIN / "singulate"), "trial", "--scene", scene, "--ranker", ranker, "--out", str(out),
            "--namespace", f"bench-recording-{os.getpid()}"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=1800, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"the trial failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    return done.stdout + done.stderr


def view_seconds(run_dir: Path, *flags: str) -> float | None:
    """Wall time of scripts/view_check.sh until its last screenshot (None when it cannot run)."""
    began = time.perf_counter()
    done = subprocess.run(["bash", str(ROOT / "scripts" / "view_check.sh"), str(run_dir), *flags],
                          capture_output=True, text=True, timeout=1800, cwd=ROOT)
    if done.returncode != 0:
        print(f"view_check.sh failed: {(done.stderr or done.stdout)[-800:]}", file=sys.stderr)
        return None
    return time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recording", type=Path, help="read this recording instead of running a trial")
    parser.add_argument("--scene", default="scenes/exp1/023.json", help="the trial's scene (the make demo one)")
    parser.add_argument("--ranker", default="baseline")
    parser.add_argument("--out", type=Path, help="run directory of the trial (default: a new one under /tmp)")
    parser.add_argument("--view", action="store_true", help="also time scripts/view_check.sh (needs chromium)")
    args = parser.parse_args()
    lags: list[tuple[int, float]] = []
    if args.recording is not None:
        recording = args.recording
        if not recording.is_file():
            raise SystemExit(f"no recording at {recording}")
    else:
        run_dir = args.out or Path(tempfile.mkdtemp(prefix="bench-recording-")) / "run"
        output = run_trial(args.scene, args.ranker, run_dir)
        lags = [(int(n), float(lag)) for n, lag in LAG.findall(output)]
        recording = run_dir / "recording.rrd"
    pushes = pushes_of(recording.parent)
    chunks = chunk_count(recording)
    print(f"recording: {recording}")
    print(f"chunks: {chunks}")
    print(f"size_mb: {recording.stat().st_size / 1e6:.2f}")
    print(f"pushes: {pushes if pushes is not None else 'unknown (no results.jsonl beside it)'}")
    print(f"rrd_print_s: {read_seconds(recording):.2f}")
    if lags:
        print(f"live_lag_s: {max(lag for _, lag in lags):.2f} (max over {len(lags)} motions, "
              f"{sum(n for n, _ in lags)} batches of at most 0.5 s simulated)")
    else:
        print("live_lag_s: not measured (a given recording, or a simrobot that does not report it)")
    if pushes is not None:
        target = 100 + 60 * pushes
        lag_ok = bool(lags) and max(lag for _, lag in lags) <= 1.0
        print(f"targets: chunks <= {target}: {chunks <= target}; live lag <= 1 s: {lag_ok if lags else 'n/a'}")
    if args.view:   # the final state alone (load, one step), then every step
        for label, flags in (("view_check_last_only_s", ("--last-only",)), ("view_check_s", ())):
            seconds = view_seconds(recording.parent, *flags)
            print(f"{label}: {seconds:.1f}" if seconds is not None else f"{label}: failed", flush=True)


if __name__ == "__main__":
    main()
