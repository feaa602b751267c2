"""What the cnn ranker's clearance check blocks, by object (privileged: reads ground truth).

    python analyses/clearance_by_object.py [--scenes 10] [--seed 100] [--families train val-shapes]

For each generated scene of each family (``singulate/collect.scene_for``: training family or the
shapes held out, never the test family), the start frame's proposals are checked as the ranker
does (``shared/push_cnn/clearance.py``). A blocked proposal has another segment's surface within
4 cm of its pre-push point. The ground-truth label image says which object each of those segments
lies on, and the proposal counts as blocked by its **own object only** (the pushed object is
over-segmented, and the gripper would stand over another face of it), by **another object**, or
**unknown** (a segment on no object). Starts a private stack on its own namespace. Prints one JSON
line per family.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.orchestrator.ports import Latest  # noqa: E402
from shared.messages import GROUND_TRUTH  # noqa: E402
from shared.push_cnn.clearance import segments_near  # noqa: E402
from shared.push_cnn.labels import LabelRules, pushed_object  # noqa: E402
from shared.session import SessionConfig  # noqa: E402
from singulate.client import connect, reset_and_perceive  # noqa: E402
from singulate.collect import scene_for  # noqa: E402


def by_object(frame: dict, seen: dict, labels) -> dict[str, int]:
    """The start frame's proposals: how many, how many blocked, and by whose surface."""
    proposals = seen["proposals"]
    near = segments_near(frame["depth"], frame["K"], frame["T_base_camera"], seen["segments"], seen["table"],
                         proposals)
    counts = {"proposals": len(near), "blocked": 0, "own_object_only": 0, "another_object": 0, "unknown": 0}
    share = LabelRules().min_share

    def owner(segment: int) -> int | None:
        return pushed_object(seen["segments"], labels, segment, share)[0]

    for k, others in enumerate(near):
        if not others:
            continue
        counts["blocked"] += 1
        mine, theirs = owner(int(proposals["segment"][k])), {owner(s) for s in others}
        if mine is not None and theirs == {mine}:
            counts["own_object_only"] += 1
        elif theirs - {mine, None}:
            counts["another_object"] += 1
        else:
            counts["unknown"] += 1
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100, help="scene seed (not one a collection used)")
    parser.add_argument("--families", nargs="+", default=["train", "val-shapes"])
    args = parser.parse_args()
    config = SessionConfig(namespace="clearance-by-object")
    with connect(config, ("simrobot", "perception")) as session:
        truth = Latest(session, config.keys.ground_truth_frame, GROUND_TRUTH)
        try:
            for family in args.families:
                total: dict[str, int] = {}
                for index in range(args.scenes):
                    frame, seen = reset_and_perceive(session, config.keys, scene_for(index, args.seed, family))
                    counts = by_object(frame, seen, truth.wait(frame["frame_id"], 30.0)["labels"])
                    total = {k: total.get(k, 0) + v for k, v in counts.items()}
                blocked = max(total["blocked"], 1)
                print(json.dumps({"family": family, "scenes": args.scenes, "seed": args.seed} | total
                                 | {"blocked_share": round(total["blocked"] / max(total["proposals"], 1), 3),
                                    "own_object_only_share_of_blocked": round(total["own_object_only"] / blocked, 3)}),
                      flush=True)
        finally:
            truth.close()


if __name__ == "__main__":
    main()
