"""Records on disk: append-only JSON lines that survive a crash, and the commit they came from.
Used by run directories (singulate/runs.py) and the Push-CNN's data sets (shared/push_cnn/)."""

from __future__ import annotations

import json
import logging
import os
import subprocess
from pathlib import Path
from typing import Any

log = logging.getLogger("records")

Record = dict[str, Any]
REPO_ROOT = Path(__file__).resolve().parent.parent


class ResultsLog:
    """Append-only JSON lines. A line cut short by a crash is reported and skipped, never lost
    silently: it was a trial that had not finished, so it runs again."""

    def __init__(self, path: Path):
        self.path = path

    def records(self) -> list[Record]:
        if not self.path.exists():
            return []
        out = []
        with open(self.path) as fh:
            for number, line in enumerate(fh, 1):
                if not line.strip():
                    continue
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    log.warning("%s line %d is not a whole record (%s): skipped", self.path, number, exc)
        return out

    def append(self, record: Record) -> None:
        self.extend([record])

    def extend(self, records: list[Record]) -> None:
        """Append lines in one write and one fsync."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = "".join(json.dumps(r, separators=(",", ":"), allow_nan=False) + "\n" for r in records)
        with open(self.path, "a+b") as fh:
            fh.seek(0, os.SEEK_END)
            if fh.tell():  # a crash may have left a partial last line: start a fresh one
                fh.seek(-1, os.SEEK_END)
                if fh.read(1) != b"\n":
                    fh.write(b"\n")
            fh.write(line.encode())
            fh.flush()
            os.fsync(fh.fileno())


def git_commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
