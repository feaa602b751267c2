"""Training's memory with its inputs held in memory and streamed (``singulate train --stream``).

    python benchmarks/bench_train_memory.py [--data DIR] [--limit N] [--epochs 1]

Trains the same network twice, one epoch by default, each in a fresh process: ``--stream off``,
then streaming to a file under a temporary folder. It prints one JSON line per mode: the peak of
the process's anonymous memory (RssAnon, what cannot be given back without swap) and of its
file-backed pages (RssFile: the memory map, which the kernel reclaims under pressure), sampled
every 50 ms, the inputs' size, the seconds and the weights' sha256 (the same in both modes).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, sys, threading, time
from pathlib import Path
from shared.push_cnn.training import TrainOptions, train

peak = {"RssAnon": 0.0, "RssFile": 0.0}

def sample():
    while True:
        with open("/proc/self/status") as fh:
            for line in fh:
                key = line.split(":")[0]
                if key in peak:
                    peak[key] = max(peak[key], int(line.split()[1]) / 1024.0)
        time.sleep(0.05)

threading.Thread(target=sample, daemon=True).start()
data, limit, epochs, stream, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
began = time.perf_counter()
m = train(TrainOptions(data=[Path(data)], out=Path(out), epochs=epochs, dense=True, limit=limit or None,
                       stream=stream, architecture="push-cnn-2"))
rows = m["summary"]["train"]["n"] + m["summary"]["val"]["n"]
print(json.dumps({"peak_anonymous_mb": round(peak["RssAnon"]), "peak_file_backed_mb": round(peak["RssFile"]),
                  "inputs_mb": round(rows * 4096 / 2 ** 20), "rows": rows,
                  "seconds": round(time.perf_counter() - began, 1), "sha256": m["sha256"]}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="data/convex-f9m-0", help="a dense collection (default data/convex-f9m-0)")
    parser.add_argument("--limit", type=int, default=300, help="its first N frames (default 300; 0: all)")
    parser.add_argument("--epochs", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("off", str(Path(tmp) / "inputs.u8")):
            done = subprocess.run([sys.executable, "-c", CHILD, args.data, str(args.limit), str(args.epochs), mode,
                                   str(Path(tmp) / "w.pt")], cwd=ROOT, capture_output=True, text=True, check=True)
            figures = json.loads(done.stdout.strip().splitlines()[-1])
            print(json.dumps({"stream": "off" if mode == "off" else "file", "data": args.data,
                              "limit": args.limit, "epochs": args.epochs} | figures), flush=True)


if __name__ == "__main__":
    main()
