"""orchestrator: ``python -m services.orchestrator [zenoh session flags]``."""

from __future__ import annotations

import argparse
import sys

from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args


def main() -> int:
    parser = argparse.ArgumentParser(prog="orchestrator", description=__doc__)
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    from services.orchestrator.service import OrchestratorService

    OrchestratorService(session_config_from_args(args)).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
