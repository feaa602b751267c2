"""The launcher's restart of a child that exits: backoff that grows, then starts over."""

import sys
import time

import pytest

from singulate import launcher


@pytest.fixture()
def fast_backoff(monkeypatch):
    monkeypatch.setattr(launcher, "BACKOFF_S", (0.05, 0.1, 0.2))


def _supervise_until(child, starts: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while child.starts < starts:
        assert time.monotonic() < deadline, f"{child.name} not restarted (starts {child.starts})"
        child.supervise()
        time.sleep(0.01)


def test_a_child_that_keeps_failing_waits_longer_each_time(fast_backoff, caplog):
    child = launcher._Child("flaky", lambda k: [sys.executable, "-c", "import sys; sys.exit(3)"], env={})
    delays = []
    for starts in (2, 3, 4, 5):
        child.proc.wait()
        child.supervise()                      # schedules the restart
        delays.append(round(child.restart_at - time.monotonic(), 2))
        _supervise_until(child, starts)
    child.stop(grace=1.0)
    assert [d <= want for d, want in zip(delays, (0.05, 0.1, 0.2, 0.2))] == [True] * 4
    assert delays[2] > delays[0]               # grew
    assert "flaky exited with code 3" in caplog.text and "flaky restarted" in caplog.text


def test_a_child_that_ran_long_starts_its_backoff_over(fast_backoff, monkeypatch):
    monkeypatch.setattr(launcher, "STABLE_S", 0.3)
    child = launcher._Child("steady", lambda k: [sys.executable, "-c", "import time; time.sleep(0.5)"], env={})
    child.failures = 2
    child.proc.wait()
    child.supervise()
    assert child.failures == 1                 # it had run longer than STABLE_S
    _supervise_until(child, 2)
    child.stop(grace=1.0)


def test_a_child_that_is_not_restarted_stays_down(fast_backoff):
    child = launcher._Child("once", lambda k: [sys.executable, "-c", "pass"], env={}, restart=False)
    child.proc.wait()
    for _ in range(20):
        child.supervise()
        time.sleep(0.01)
    assert child.starts == 1
    child.stop(grace=1.0)


def test_a_stack_that_records_nothing_leaves_no_run_directory(tmp_path):
    # a tool's private stack without a recording (snapshot, collect, bench --no-recording) used to
    # leave an empty runs/<run id> in the checkout
    run_dir = tmp_path / "run"
    with launcher.Stack(launcher.StackOptions(router_port=0, rerun=False, only=(), run_dir=run_dir)) as stack:
        stack.wait_ready(timeout=30)
        assert stack.pids().keys() == {"router"}
    assert not run_dir.exists()
