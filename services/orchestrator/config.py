"""orchestrator settings: the positive threshold its trials stop and plan by, and how long it waits
for a ranking."""

from __future__ import annotations

from dataclasses import dataclass

from shared.protocol import DEFAULT_POSITIVE_THRESHOLD, POSITIVE_THRESHOLD_ENV, check_threshold

RANK_TIMEOUT_ENV = "SINGULATE_RANK_TIMEOUT_S"
ENV = {"positive_threshold": POSITIVE_THRESHOLD_ENV, "rank_timeout_s": RANK_TIMEOUT_ENV}


@dataclass(frozen=True)
class OrchestratorSettings:
    # a trial ends "no_positive_proposal" when no score reaches it; only such proposals are planned
    positive_threshold: float = DEFAULT_POSITIVE_THRESHOLD
    # seconds a ranking may take before the trial aborts; a ranker that dies is noticed at once
    # (liveliness), so this only bounds a live one that hangs. The look-ahead oracle needs minutes.
    rank_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        check_threshold(self.positive_threshold)
        if not self.rank_timeout_s > 0:
            raise ValueError(f"rank_timeout_s must be positive, got {self.rank_timeout_s}")
