"""orchestrator settings: the positive threshold its trials stop and plan by."""

from __future__ import annotations

from dataclasses import dataclass

from shared.protocol import DEFAULT_POSITIVE_THRESHOLD, POSITIVE_THRESHOLD_ENV, check_threshold

ENV = {"positive_threshold": POSITIVE_THRESHOLD_ENV}


@dataclass(frozen=True)
class OrchestratorSettings:
    # a trial ends "no_positive_proposal" when no score reaches it; only such proposals are planned
    positive_threshold: float = DEFAULT_POSITIVE_THRESHOLD

    def __post_init__(self) -> None:
        check_threshold(self.positive_threshold)
