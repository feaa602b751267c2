"""ranker: ``python -m services.ranker [--impl NAME] [--weights FILE] [zenoh session flags]``.

NAME defaults to $SINGULATE_RANKER, else ``baseline``; ``singulate up --ranker NAME`` sets it.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from services.ranker.rankers import RANKERS, RankerOptions, make_ranker
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args


def main() -> int:
    parser = argparse.ArgumentParser(prog="ranker", description=__doc__)
    parser.add_argument("--impl", default=os.environ.get("SINGULATE_RANKER", "baseline"),
                        help=f"one of {sorted(RANKERS)}")
    parser.add_argument("--weights", default=os.environ.get("SINGULATE_RANKER_WEIGHTS") or None)
    parser.add_argument("--seed", type=int, default=0)
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    try:
        ranker = make_ranker(args.impl, RankerOptions(weights=args.weights, seed=args.seed))
    except (ValueError, OSError, RuntimeError) as exc:  # RuntimeError: unusable weights
        logging.getLogger("ranker").error("%s", exc)
        return 2
    from services.ranker.service import RankerService

    RankerService(session_config_from_args(args), ranker).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
