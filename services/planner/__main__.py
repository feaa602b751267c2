"""planner: ``python -m services.planner [--config FILE.yaml] [zenoh session flags]``."""

from __future__ import annotations

import argparse
import logging
import sys

from services.planner.config import PlannerConfig
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args
from shared.settings import settings_from_yaml


def main() -> int:
    parser = argparse.ArgumentParser(prog="planner", description=__doc__)
    parser.add_argument("--config", help="YAML map of PlannerConfig fields to override")
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    settings = PlannerConfig()
    if args.config:
        try:
            settings = settings_from_yaml(PlannerConfig, args.config, "planner")
        except ValueError as exc:
            logging.getLogger("planner").error("--config: %s", exc)
            return 2
    from services.planner.service import PlannerService  # OMPL loads only once flags parse

    PlannerService(session_config_from_args(args), settings).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
