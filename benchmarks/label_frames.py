"""One tree's counterfactual labeller over fixed frames, timed: the speed part of
bench_labeller.py, run once per labeller compared, each in a process of its own.

    python benchmarks/label_frames.py --frames FILE.pkl --tree DIR [--workers 2] --out FILE.json

``--frames``: a list of frames as bench_labeller.py saves them (scene, packed physics, the
proposals' columns and the object each aims at); ``--tree``: the checkout whose ``privileged``
package labels them (this one, or an older commit's worktree). The pool's processes start, and
import, on one untimed proposal first. Writes labels per minute and every outcome's label and
the figures the oracle ranks by, in order, and the CPU milliseconds a label took (this process
and its workers together, warm-up and start-up included).
"""

from __future__ import annotations

import argparse
import json
import pickle
import resource
import sys
import time
from pathlib import Path

import numpy as np

KEPT = ("label", "failed", "off_table", "singulated_before", "singulated_after", "clearance_before", "clearance_after")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", required=True, help="the frames (bench_labeller.py writes them)")
    parser.add_argument("--tree", required=True, help="the checkout whose labeller labels them")
    parser.add_argument("--workers", type=int, default=2, help="labelling processes (default 2)")
    parser.add_argument("--out", required=True, help="JSON file for the figures and the outcomes")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(args.tree).resolve()))
    from privileged.counterfactual import Proposal
    from privileged.pool import LabelPool

    frames = pickle.loads(Path(args.frames).read_bytes())
    pool = LabelPool(args.workers)
    try:
        first = frames[0]
        warm = [Proposal(np.asarray(first["start"][0]), np.asarray(first["direction"][0]), float(first["length"][0]),
                         int(first["segment"][0]))]
        pool.label("warm-up", first["scene"], first["physx"], warm, first["targets"][:1], later=False)
        outcomes, seconds = [], 0.0
        for frame in frames:
            proposals = [Proposal(np.asarray(s), np.asarray(d), float(n), int(g)) for s, d, n, g in
                         zip(frame["start"], frame["direction"], frame["length"], frame["segment"])]
            began = time.perf_counter()
            done = pool.label(frame["key"], frame["scene"], frame["physx"], proposals, frame["targets"], later=False)
            seconds += time.perf_counter() - began
            outcomes += [{k: o.get(k) for k in KEPT} for o in done]
    finally:
        pool.close()
    # CPU seconds of this process and its workers (waited for by close): what the load beside a
    # run does not change, unlike wall time
    cpu = sum(getattr(resource.getrusage(who), f) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime"))
    Path(args.out).write_text(json.dumps({"tree": str(args.tree), "labelled": len(outcomes), "seconds": seconds,
                                          "labels_per_minute": 60 * len(outcomes) / max(seconds, 1e-9),
                                          "cpu_ms_per_label": 1000 * cpu / max(len(outcomes), 1),
                                          "outcomes": outcomes}, default=str))


if __name__ == "__main__":
    main()
