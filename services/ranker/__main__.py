"""ranker: ``python -m services.ranker [--impl NAME] [--weights FILE] [--seed S] [--config FILE.yaml]
[zenoh session flags]``.

NAME defaults to $SINGULATE_RANKER, else ``baseline``; ``singulate up --ranker NAME`` sets it.
"""

from __future__ import annotations

import argparse
import sys

from services.ranker.config import CLEARANCE_MODES, ENV, RankerSettings
from services.ranker.rankers import RANKERS, RankerOptions, make_ranker
from shared.runner import ServiceEntry, run_service


def _flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--impl", help=f"one of {sorted(RANKERS)} (default $SINGULATE_RANKER, else baseline)")
    parser.add_argument("--weights", help="a learned ranker's weights (default $SINGULATE_RANKER_WEIGHTS)")
    parser.add_argument("--seed", type=int, help="mixed into a random ranker's draws (default 0)")
    parser.add_argument("--clearance", choices=CLEARANCE_MODES,
                        help="the cnn's clearance check (default $SINGULATE_RANKER_CLEARANCE, else auto: off for "
                             "weights trained on dense labels, on for the others)")


def _build(config, settings: RankerSettings):
    ranker = make_ranker(settings.impl, RankerOptions(weights=settings.weights or None, seed=settings.seed,
                                                         clearance=settings.clearance))
    from services.ranker.service import RankerService

    return RankerService(config, ranker, threshold=settings.positive_threshold)


ENTRY = ServiceEntry("ranker", RankerSettings, _build, description=__doc__, env=ENV, flags=_flags)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
