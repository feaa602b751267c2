"""AliveWatch on one in-process Zenoh session: roles up, losses kept, waiting for a return."""

import threading
import time

from shared.keys import Keys
from shared.liveliness import AliveWatch
from shared.session import SessionConfig, open_session

KEYS = Keys("t")


def _until(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline
        time.sleep(0.01)


def test_a_lost_token_is_a_loss_even_after_the_service_is_back():
    with open_session(SessionConfig(mode="peer", connect=[], listen=[])) as session:
        watch = AliveWatch(session, KEYS)
        began = time.monotonic()
        token = session.liveliness().declare_token(KEYS.alive("planner", "ompl"))
        _until(lambda: "planner" in watch.roles())
        assert watch.missing(["planner", "ranker"]) == ["ranker"] and watch.lost_since(["planner"], began) is None
        token.undeclare()
        _until(lambda: "planner" not in watch.roles())
        loss = watch.lost_since(["planner"], began)
        assert loss is not None and loss.role == "planner" and loss.implementation == "ompl"
        assert watch.lost_since(["ranker"], began) is None
        assert watch.lost_since(["planner"], time.monotonic()) is None   # only losses after the mark
        kept = []   # a token dropped is a token undeclared
        token = KEYS.alive("planner", "ompl")
        back = threading.Timer(0.2, lambda: kept.append(session.liveliness().declare_token(token)))
        back.start()
        assert watch.wait_up(["planner"], timeout=5.0)
        assert watch.lost_since(["planner"], began) == loss                  # still on record
        assert not watch.wait_up(["ranker"], timeout=0.2)
        watch.close()


def test_waiting_says_come_up_for_a_service_never_seen_and_come_back_for_one_lost(caplog):
    with open_session(SessionConfig(mode="peer", connect=[], listen=[])) as session:
        watch = AliveWatch(session, KEYS)
        assert not watch.wait_up(["ranker"], timeout=2.6, every=0.5)
        assert "waiting for ranker to come up" in caplog.text and "come back" not in caplog.text
        token = session.liveliness().declare_token(KEYS.alive("ranker", "mine"))
        _until(lambda: "ranker" in watch.roles())
        token.undeclare()
        _until(lambda: "ranker" not in watch.roles())
        caplog.clear()
        assert not watch.wait_up(["ranker"], timeout=2.6, every=0.5)
        assert "waiting for ranker to come back" in caplog.text
        watch.close()
