"""planner: ``python -m services.planner [--config FILE.yaml] [zenoh session flags]``."""

from __future__ import annotations

import sys

from services.planner.config import ENV, PlannerConfig
from shared.runner import ServiceEntry, run_service


def _build(config, settings: PlannerConfig):
    from services.planner.service import PlannerService  # OMPL loads only once flags parse

    return PlannerService(config, settings)


ENTRY = ServiceEntry("planner", PlannerConfig, _build, description=__doc__, env=ENV)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
