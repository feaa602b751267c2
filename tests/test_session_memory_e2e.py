"""A subscriber's memory does not grow with each publisher that comes and goes (a restarted
service): zenoh's shared-memory transport mapped every dead publisher's 16 MB pool for good."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from shared.session import SessionConfig, open_session
from singulate.compose import REPO_ROOT
from singulate.launcher import free_port

pytestmark = pytest.mark.e2e

PUBLISHER = """
import sys, time
from shared.session import SessionConfig, open_session
with open_session(SessionConfig(connect=[sys.argv[1]])) as session:
    publisher = session.declare_publisher("memprobe/frame")
    time.sleep(0.5)
    for _ in range(3):
        publisher.put(bytes(200_000))
        time.sleep(0.2)
    time.sleep(0.5)
"""


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))


def test_publishers_that_come_and_go_leave_no_memory_behind():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([sys.executable, "-m", "singulate.router", "--listen", endpoint], cwd=REPO_ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    received: list[int] = []
    try:
        time.sleep(1.0)
        with open_session(SessionConfig(connect=[endpoint])) as session:
            subscriber = session.declare_subscriber("memprobe/frame",
                                                    lambda sample: received.append(len(sample.payload.to_bytes())))
            rss = []
            for _ in range(5):
                subprocess.run([sys.executable, "-c", PUBLISHER, endpoint], cwd=REPO_ROOT, check=True, timeout=60)
                rss.append(_rss_mb())
            subscriber.undeclare()
    finally:
        router.terminate()
        router.wait(timeout=10)
    assert len(received) == 15, "every publisher was heard"
    assert rss[-1] - rss[0] < 10.0, f"resident memory grew with each publisher: {[round(r, 1) for r in rss]} MB"
