"""Protocol-wide constants that are not messages: the positive-score threshold, the stop rules
and frame ids."""

from __future__ import annotations

import itertools
import os
import secrets
import time

import numpy as np

DEFAULT_POSITIVE_THRESHOLD = 0.5


POSITIVE_THRESHOLD_ENV = "SINGULATE_POSITIVE_THRESHOLD"   # the documented alias of each service's setting


def positive_threshold() -> float:
    """The threshold this process was started with: SINGULATE_POSITIVE_THRESHOLD, else the default.
    Read once, where a process builds its settings; a proposal is "positive" when its score p >= it."""
    value = float(os.environ.get(POSITIVE_THRESHOLD_ENV, DEFAULT_POSITIVE_THRESHOLD))
    check_threshold(value, POSITIVE_THRESHOLD_ENV)
    return value


def check_threshold(value: float, what: str = "positive_threshold") -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{what}={value} is outside [0, 1]")


def is_positive(score: float, threshold: float) -> bool:
    return score >= threshold


# How the robot decides it is done (docs/protocol.md, "Stop rules"): "scores" stops when no
# proposal scores >= the positive threshold (the paper's); "separation" stops when perception sees
# the pile as n_objects groups at least SEPARATION_GAP apart, and otherwise plans any proposal
# scored above 0 (ANY_SCORE), so that low scores never end a trial on a pile still together.
STOP_RULES = ("separation", "scores")
DEFAULT_STOP_RULE = "separation"
STOP_RULE_ENV = "SINGULATE_STOP_RULE"
SEPARATION_GAP = 0.035    # m: the referee's 3 cm and 5 mm; perception's gaps already count 3 cm behind what
#                           it sees as hidden object (both chosen on training piles: analyses/separation_tuning.py)
SEPARATION_GAP_ENV = "SINGULATE_SEPARATION_GAP"
ANY_SCORE = 1e-6          # the planner's threshold under "separation": 0 is the ranker's "cannot push"


def check_stop_rule(rule: str, gap: float) -> None:
    if rule not in STOP_RULES:
        raise ValueError(f"stop_rule={rule!r}: expected one of {', '.join(STOP_RULES)}")
    if not 0.0 < gap < 1.0:
        raise ValueError(f"separation_gap={gap} m is outside (0, 1)")


def groups_apart(gaps: np.ndarray, gap: float) -> int:
    """How many groups, each at least ``gap`` m from every other, perception's single-linkage gaps
    (singulate/proposals ``separation.gaps``) make: one more than the gaps >= ``gap``."""
    return 1 + int(np.count_nonzero(np.asarray(gaps, np.float64) >= gap))


def rank_order(scores: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """Proposal indices in the order the planner tries them: highest score first, ties by the
    longer push, then by index (docs/protocol.md, singulate/plan_request)."""
    scores = np.asarray(scores, np.float64)
    longer = np.zeros(len(scores)) if lengths is None else -np.asarray(lengths, np.float64)
    return np.lexsort((np.arange(len(scores)), longer, -scores))


def run_id() -> str:
    """The run this process belongs to (SINGULATE_RUN_ID, set by the launcher), or a fresh one."""
    return os.environ.get("SINGULATE_RUN_ID") or new_run_id()


def new_run_id() -> str:
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(3)


class FrameIds:
    """Frame ids ``<run id>.<instance>.<counter>``: unique across resets and process restarts,
    because every process start draws a new random instance tag."""

    def __init__(self, run: str | None = None):
        self.prefix = f"{run or run_id()}.{secrets.token_hex(4)}"
        self._counter = itertools.count(1)

    def next(self) -> str:
        return f"{self.prefix}.{next(self._counter):06d}"


def frame_sequence(frame_id: str) -> int | None:
    """The counter at the end of a frame id ``<run>.<instance>.<counter>`` (Rerun's ``frame`` timeline)."""
    tail = frame_id.rsplit(".", 1)[-1]
    return int(tail) if tail.isdigit() else None
