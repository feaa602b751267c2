"""perception: ``python -m services.perception [--config FILE.yaml] [zenoh session flags]``."""

from __future__ import annotations

import sys

from services.perception.config import ENV, PerceptionConfig
from shared.runner import ServiceEntry, run_service


def _build(config, settings: PerceptionConfig):
    from services.perception.service import PerceptionService

    return PerceptionService(config, settings)


ENTRY = ServiceEntry("perception", PerceptionConfig, _build, description=__doc__, env=ENV)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
