"""Shared fixtures: the repository on sys.path and one running stack for the end-to-end tests."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
RUNS = ROOT / "runs"   # the checkout's run directories: tests write theirs under tmp_path
_RUNS_BEFORE = pytest.StashKey[set]()


def _run_entries() -> set[str]:
    return {p.name for p in RUNS.iterdir()} if RUNS.is_dir() else set()


def pytest_sessionstart(session: pytest.Session) -> None:
    session.stash[_RUNS_BEFORE] = _run_entries()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the session if it left an empty run directory in runs/ (what a stack or tool that
    fell back on the default runs/<run id> leaves). Other new entries are only listed: in a
    shared checkout they may be a person's run that started meanwhile."""
    new = sorted(_run_entries() - session.stash.get(_RUNS_BEFORE, set()))
    if not new:
        return
    empty = [name for name in new if (RUNS / name).is_dir() and not any((RUNS / name).iterdir())]
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"\nruns/ gained {', '.join(new)} during the tests"
                            + (f"; empty (left by a test): {', '.join(empty)}" if empty else ""), red=bool(empty))
    if empty:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(scope="session")
def stack(tmp_path_factory):
    """One stack of every service for all end-to-end tests (namespace "test", no Rerun)."""
    from singulate.launcher import Stack, StackOptions

    options = StackOptions(namespace="test", router_port=0, rerun=False, run_dir=tmp_path_factory.mktemp("run"))
    with Stack(options) as running:
        running.wait_ready(timeout=180)
        yield running


@pytest.fixture(scope="session")
def session(stack):
    from shared.session import open_session

    with open_session(stack.session_config) as s:
        yield s


@pytest.fixture()
def keys(stack):
    return stack.session_config.keys
