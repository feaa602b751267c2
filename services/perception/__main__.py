"""perception: ``python -m services.perception [--config FILE.yaml] [zenoh session flags]``."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import yaml

from services.perception.config import PerceptionConfig
from services.perception.service import PerceptionService
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args


def main() -> int:
    parser = argparse.ArgumentParser(prog="perception", description=__doc__)
    parser.add_argument("--config", help="YAML map of PerceptionConfig fields to override")
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    settings = PerceptionConfig()
    if args.config:
        try:
            settings = PerceptionConfig.from_mapping(yaml.safe_load(Path(args.config).read_text()) or {})
        except (OSError, ValueError, TypeError, yaml.YAMLError) as exc:
            logging.getLogger("perception").error("cannot use --config %s: %s", args.config, exc)
            return 2
    PerceptionService(session_config_from_args(args), settings).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
