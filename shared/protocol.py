"""Protocol-wide constants that are not messages: the positive-score threshold and frame ids."""

from __future__ import annotations

import itertools
import os
import secrets
import time

DEFAULT_POSITIVE_THRESHOLD = 0.5


def positive_threshold() -> float:
    """A proposal is "positive" when its score p >= this (SINGULATE_POSITIVE_THRESHOLD)."""
    value = float(os.environ.get("SINGULATE_POSITIVE_THRESHOLD", DEFAULT_POSITIVE_THRESHOLD))
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"SINGULATE_POSITIVE_THRESHOLD={value} is outside [0, 1]")
    return value


def is_positive(score: float, threshold: float | None = None) -> bool:
    return score >= (positive_threshold() if threshold is None else threshold)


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
