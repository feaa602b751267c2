"""The request helper's timeouts and abort check, on one in-process Zenoh session (no router)."""

import time

import pytest

from shared.client import RequestAborted, RequestError, request, service_of
from shared.messages import ACK
from shared.session import SessionConfig, open_session


@pytest.fixture()
def session():
    with open_session(SessionConfig(mode="peer", connect=[], listen=[])) as s:
        yield s


def test_a_request_names_the_service_that_serves_its_key():
    assert service_of("ns/planner/plan") == "planner"
    assert service_of("ns/robot/execute") == "simrobot"
    assert service_of("a/b/groundtruth/query") == "simrobot"
    assert "request to ranker ('ns/ranker/rank') failed" in str(RequestError("ns/ranker/rank", "why"))


def test_an_abort_check_ends_a_request_that_is_never_answered(session):
    held = []
    queryable = session.declare_queryable("t/ranker/rank", held.append)   # takes the query, never answers
    deadline = time.monotonic() + 0.3
    began = time.monotonic()
    with pytest.raises(RequestAborted, match="ranker .* lost"):
        request(session, "t/ranker/rank", ACK, {"ok": True}, ACK, timeout=30.0,
                abort=lambda: "ranker lost" if time.monotonic() > deadline else None)
    assert time.monotonic() - began < 2.0
    held.clear()
    queryable.undeclare()


def test_a_request_nobody_serves_fails_at_once_and_says_so(session):
    began = time.monotonic()
    with pytest.raises(RequestError, match="nothing serves this key"):
        request(session, "t/planner/plan", ACK, {"ok": True}, ACK, timeout=30.0)
    assert time.monotonic() - began < 5.0


def test_a_slow_service_times_out_with_its_name(session):
    held = []
    queryable = session.declare_queryable("t/planner/plan", held.append)
    with pytest.raises(RequestError, match="planner .*no answer within 0.5 s"):
        request(session, "t/planner/plan", ACK, {"ok": True}, ACK, timeout=0.5)
    held.clear()
    queryable.undeclare()
