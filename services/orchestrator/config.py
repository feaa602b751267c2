"""orchestrator settings: how its trials' robot decides it is done (the stop rule, its gap and
the positive threshold) and how long it waits for a ranking."""

from __future__ import annotations

from dataclasses import dataclass

from shared.protocol import (
    DEFAULT_POSITIVE_THRESHOLD,
    DEFAULT_STOP_RULE,
    POSITIVE_THRESHOLD_ENV,
    SEPARATION_GAP,
    SEPARATION_GAP_ENV,
    STOP_RULE_ENV,
    check_stop_rule,
    check_threshold,
)

RANK_TIMEOUT_ENV = "SINGULATE_RANK_TIMEOUT_S"
ENV = {"positive_threshold": POSITIVE_THRESHOLD_ENV, "rank_timeout_s": RANK_TIMEOUT_ENV,
       "stop_rule": STOP_RULE_ENV, "separation_gap": SEPARATION_GAP_ENV}


@dataclass(frozen=True)
class OrchestratorSettings:
    # "separation": a trial ends "seen_singulated" when perception sees n_objects groups at least
    # separation_gap apart, and any proposal scored above 0 may be planned; "scores": it ends
    # "no_positive_proposal" when no score reaches positive_threshold (docs/protocol.md, "Stop rules")
    stop_rule: str = DEFAULT_STOP_RULE
    separation_gap: float = SEPARATION_GAP
    positive_threshold: float = DEFAULT_POSITIVE_THRESHOLD
    # seconds a ranking may take before the trial aborts; a ranker that dies is noticed at once
    # (liveliness), so this only bounds a live one that hangs. The look-ahead oracle needs minutes.
    rank_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        check_threshold(self.positive_threshold)
        check_stop_rule(self.stop_rule, self.separation_gap)
        if not self.rank_timeout_s > 0:
            raise ValueError(f"rank_timeout_s must be positive, got {self.rank_timeout_s}")
