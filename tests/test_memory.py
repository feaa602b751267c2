"""Pinning glibc's mmap threshold gives a freed frame-sized buffer back to the system."""

from __future__ import annotations

import subprocess
import sys

from singulate.compose import REPO_ROOT

PROBE = """
import sys
from shared.memory import pin_mmap_threshold
def rss_mb():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))
if sys.argv[1] == "pin":
    assert pin_mmap_threshold()
first = bytearray(8 << 20); del first    # unpinned, glibc raises its threshold past 8 MB here
before = rss_mb()
second = bytearray(8 << 20); del second
print(rss_mb() - before)
"""


def _kept_mb(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], cwd=REPO_ROOT, capture_output=True, text=True,
                         check=True, timeout=60)
    return float(out.stdout)


def test_a_pinned_threshold_gives_freed_buffers_back():
    assert _kept_mb("pin") < 1.0
    assert _kept_mb("none") > 6.0, "glibc's own threshold keeps the freed 8 MB (the behaviour pinned away)"


def test_the_services_that_make_or_hold_frames_pin_the_threshold(monkeypatch):
    """simrobot renders three 8.3 MB pictures a frame and the orchestrator holds every push's
    frame: both fragmented the heap unpinned (simrobot 850-900 MB after 500 soak trials)."""
    import services.orchestrator.__main__ as orchestrator
    import services.simrobot.__main__ as simrobot

    for module in (simrobot, orchestrator):
        calls: list[int] = []
        monkeypatch.setattr(module, "pin_mmap_threshold", lambda calls=calls: calls.append(1) or True)
        module.ENTRY.before(None)
        assert calls == [1], module.__name__
