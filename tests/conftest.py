"""Shared fixtures: the repository on sys.path and one running stack for the end-to-end tests."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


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
