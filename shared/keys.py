"""Every Zenoh key expression of the protocol, in one place, under a configurable namespace.

Several stacks share one Zenoh network by using different namespaces (``SINGULATE_NAMESPACE``).
Ground truth lives under its own prefix so that access control can fence it off: only the
referee, the data labeller and tests may read it.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

DEFAULT_NAMESPACE = "singulate"
_NAMESPACE_RE = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")


def default_namespace() -> str:
    return os.environ.get("SINGULATE_NAMESPACE", DEFAULT_NAMESPACE)


@dataclass(frozen=True)
class Keys:
    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        if not _NAMESPACE_RE.match(self.namespace):
            raise ValueError(
                f"namespace {self.namespace!r} must be '/'-separated words of letters, digits, _ or -"
            )

    def _k(self, *parts: str) -> str:
        return "/".join((self.namespace, *parts))

    # robot (simrobot, or a real-robot driver in its place)
    @property
    def frame(self) -> str:
        return self._k("robot", "frame")

    @property
    def reset(self) -> str:
        return self._k("robot", "reset")

    @property
    def capture(self) -> str:
        return self._k("robot", "capture")

    @property
    def execute(self) -> str:
        return self._k("robot", "execute")

    @property
    def abort(self) -> str:
        return self._k("robot", "abort")

    # ground truth: referee, labeller and tests only
    @property
    def ground_truth_prefix(self) -> str:
        return self._k("groundtruth")

    @property
    def ground_truth_frame(self) -> str:
        return self._k("groundtruth", "frame")

    @property
    def ground_truth_query(self) -> str:
        return self._k("groundtruth", "query")

    @property
    def ground_truth_state(self) -> str:
        return self._k("groundtruth", "state")

    @property
    def ground_truth_label(self) -> str:
        return self._k("groundtruth", "label")

    # perception
    @property
    def proposals(self) -> str:
        return self._k("perception", "proposals")

    # planner
    @property
    def plan(self) -> str:
        return self._k("planner", "plan")

    # ranker
    @property
    def rank(self) -> str:
        return self._k("ranker", "rank")

    # orchestrator
    @property
    def trial(self) -> str:
        return self._k("orchestrator", "trial")

    @property
    def progress(self) -> str:
        return self._k("orchestrator", "progress")

    @property
    def attempt(self) -> str:
        return self._k("orchestrator", "attempt")

    # every service
    def errors(self, role: str) -> str:
        return self._k("errors", role)

    @property
    def all_errors(self) -> str:
        return self._k("errors", "*")

    def config(self, role: str) -> str:
        """Queryable: the settings a service runs with (shared/runner.run_service)."""
        return self._k("config", role)

    def alive(self, role: str, implementation: str) -> str:
        return self._k("alive", role, implementation)

    @property
    def all_alive(self) -> str:
        return self._k("alive", "**")

    def parse_alive(self, key: str) -> tuple[str, str] | None:
        """(role, implementation) of a liveliness key, or None if it is not one of ours."""
        prefix = self._k("alive") + "/"
        if not key.startswith(prefix):
            return None
        parts = key[len(prefix):].split("/")
        return (parts[0], parts[1]) if len(parts) == 2 else None
