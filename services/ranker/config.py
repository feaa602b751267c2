"""ranker settings: which implementation, its weights and seed, and the positive threshold."""

from __future__ import annotations

from dataclasses import dataclass

from shared.protocol import DEFAULT_POSITIVE_THRESHOLD, POSITIVE_THRESHOLD_ENV, check_threshold

# settings field -> its environment alias (``singulate up --ranker NAME --weights W`` sets them)
ENV = {"impl": "SINGULATE_RANKER", "weights": "SINGULATE_RANKER_WEIGHTS", "clearance": "SINGULATE_RANKER_CLEARANCE",
       "positive_threshold": POSITIVE_THRESHOLD_ENV}
CLEARANCE_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class RankerSettings:
    impl: str = "baseline"          # a name in services/ranker/rankers.RANKERS
    weights: str = ""               # a learned ranker's weights: a shipped name or a file ("": its default)
    seed: int = 0                   # mixed into a random ranker's draws
    clearance: str = "auto"         # the cnn's clearance check: on, off, or auto (off for dense weights)
    positive_threshold: float = DEFAULT_POSITIVE_THRESHOLD   # counted as positive in the log: score >= this

    def __post_init__(self) -> None:
        check_threshold(self.positive_threshold)
        if self.clearance not in CLEARANCE_MODES:
            raise ValueError(f"ranker setting clearance must be one of {CLEARANCE_MODES}, got {self.clearance!r}")
