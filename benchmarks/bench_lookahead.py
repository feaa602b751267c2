"""The look-ahead oracle's time per frame, on fixed frames of 8-object piles.

    python benchmarks/bench_lookahead.py [--frames-file runs/bench-favourites/frames.pkl] [--limit 20]
                                         [--workers 2] [--k 6]

Frames: bench_favourites.py's (run it first: the start frames and the frames after one and two
pushes of exp4 and of generated 8-object piles), the first ``--limit`` of them. Each is ranked by
the look-ahead oracle as in a trial (privileged/lookahead.py: every proposal pushed, then for the
``k`` best the state each leads to rendered and perceived, and every proposal there pushed), on
``--workers`` labelling processes. Prints one line per frame, then one JSON line: the seconds per
frame (median, p95, max), the proposals and follow-up proposals per frame, and how often looking
ahead changed the favourite.
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from privileged.lookahead import Lookahead, LookaheadSettings, Sight  # noqa: E402
from privileged.pool import LabelPool  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames-file", type=Path, default=Path("runs/bench-favourites/frames.pkl"),
                        help="bench_favourites.py's frames (default runs/bench-favourites/frames.pkl)")
    parser.add_argument("--limit", type=int, default=20, help="frames, the first N (default 20)")
    parser.add_argument("--workers", type=int, default=2, help="labelling processes (default 2)")
    parser.add_argument("--k", type=int, default=LookaheadSettings.k,
                        help=f"proposals looked past (default {LookaheadSettings.k})")
    args = parser.parse_args()
    frames = pickle.loads(args.frames_file.read_bytes())[: args.limit]
    pool, sight = LabelPool(args.workers), Sight()
    lookahead = Lookahead(pool, sight, LookaheadSettings(k=args.k))
    seconds, counts, follow, changed = [], [], [], 0
    began = time.perf_counter()
    try:
        for frame in frames:
            context = {"trial_id": frame["scene"]["name"], "push": frame["push"], "seed": 0}
            state = sight.look(frame["scene"], frame["objects"], frame["physx"], context)
            looked = lookahead.rank(frame["scene"], state.physx, state.proposals, state.targets, context)
            seconds.append(looked.seconds)
            counts.append(len(state.proposals))
            follow.append(sum(looked.follow_ups.values()))
            changed += int(np.argmax(looked.scores)) != int(np.argmax(looked.one_push))
            print(f"{context['trial_id']} frame {frame['push']}: {len(state.proposals)} proposals, "
                  f"{follow[-1]} follow-ups, {looked.seconds:.1f} s", flush=True)
    finally:
        pool.close()
    print(json.dumps({
        "benchmark": "lookahead", "frames": len(seconds), "workers": args.workers, "k": args.k,
        "seconds_per_frame": {"median": round(float(np.median(seconds)), 1),
                              "p95": round(float(np.percentile(seconds, 95)), 1), "max": round(max(seconds), 1)},
        "proposals_per_frame": round(float(np.mean(counts)), 1),
        "follow_ups_per_frame": round(float(np.mean(follow)), 1),
        "favourite_changed": changed, "wall_s": round(time.perf_counter() - began, 1),
    }))


if __name__ == "__main__":
    main()
