"""perception: ``python -m services.perception [--config FILE.yaml] [zenoh session flags]``."""

from __future__ import annotations

import argparse
import logging
import sys

from services.perception.config import PerceptionConfig
from services.perception.service import PerceptionService
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args
from shared.settings import settings_from_yaml


def main() -> int:
    parser = argparse.ArgumentParser(prog="perception", description=__doc__)
    parser.add_argument("--config", help="YAML map of PerceptionConfig fields to override")
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    settings = PerceptionConfig()
    if args.config:
        try:
            settings = settings_from_yaml(PerceptionConfig, args.config, "perception")
        except ValueError as exc:
            logging.getLogger("perception").error("--config: %s", exc)
            return 2
    PerceptionService(session_config_from_args(args), settings).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
