"""orchestrator: ``python -m services.orchestrator [zenoh session flags]``."""

from __future__ import annotations

import argparse
import sys

from shared.memory import pin_mmap_threshold
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args


def main() -> int:
    parser = argparse.ArgumentParser(prog="orchestrator", description=__doc__)
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    pin_mmap_threshold()   # it holds frames, proposals and ground truth of every push: flat memory over long runs
    from services.orchestrator.service import OrchestratorService

    OrchestratorService(session_config_from_args(args)).run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
