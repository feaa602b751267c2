"""orchestrator: ``python -m services.orchestrator [--config FILE.yaml] [zenoh session flags]``."""

from __future__ import annotations

import sys

from services.orchestrator.config import ENV, OrchestratorSettings
from shared.memory import pin_mmap_threshold
from shared.runner import ServiceEntry, run_service


def _build(config, settings: OrchestratorSettings):
    from services.orchestrator.service import OrchestratorService

    return OrchestratorService(config, settings)


def _before(settings: OrchestratorSettings) -> None:
    pin_mmap_threshold()   # it holds frames, proposals and ground truth of every push: flat memory over long runs


ENTRY = ServiceEntry("orchestrator", OrchestratorSettings, _build, description=__doc__, env=ENV, before=_before)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
