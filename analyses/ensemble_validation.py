"""Held-out figures of an ensemble: the mean of several weights' logits, against each alone.

    python analyses/ensemble_validation.py --weights dense-f6 dense-f7 [--data DIR ...]

The figures are ``singulate dataset validate``'s (shared/push_cnn/validation.validation_of) on the
validation scenes of the dense ``--data`` directories (default: the four of the F7 round's
selection), for each weights file alone and for the network whose logit is the mean of theirs.
``singulate ensemble`` makes such a network one weights file; this measures, before that, whether
one would be worth it. Reads
collected labels only (no simulation). Prints a line per network, then one line of JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared.push_cnn.dense import load_dense_data  # noqa: E402
from shared.push_cnn.network import LogitMean, load_network  # noqa: E402
from shared.push_cnn.validation import validation_of  # noqa: E402

SELECTION_DATA = ("data/dense-f4-5", "data/dense-f5-6", "data/dense-f6-7", "data/val-shapes-f4")


def summary(figures: dict) -> dict:
    train = figures["by_family"].get("train", {})
    return {"selection_average_precision": figures["selection_average_precision"],
            "average_precision": figures["average_precision"], "top1": figures["top1"],
            "executed_average_precision": figures["executed_average_precision"],
            "train_family_ap_top1_top1_executable": [train.get("average_precision"), train.get("top1"),
                                                     train.get("top1_executable")],
            "by_frame_ap_top1": {kind: [b["average_precision"], b["top1"]] for kind, b in figures["by_frame"].items()},
            "expected_calibration_error": figures["expected_calibration_error"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", nargs="+", required=True)
    parser.add_argument("--data", nargs="+", default=list(SELECTION_DATA))
    args = parser.parse_args()
    data = load_dense_data([Path(d) for d in args.data])
    nets = [load_network(name)[0] for name in args.weights]
    candidates = {name: net for name, net in zip(args.weights, nets)} | {" + ".join(args.weights): LogitMean(nets)}
    results = {}
    for name, net in candidates.items():
        results[name] = summary(validation_of(net, data))
        print(f"{name}: selection {results[name]['selection_average_precision']:.4f}, "
              f"AP {results[name]['average_precision']:.4f}, top-1 {results[name]['top1']:.4f}")
    print(json.dumps({"data": args.data, "dataset": data.digest, "results": results}))


if __name__ == "__main__":
    main()
