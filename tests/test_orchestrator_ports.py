"""The orchestrator on one in-process Zenoh session (no router): a reply it refuses aborts the
trial's step with a PortError, is published as a singulate/error_report on NS/errors/orchestrator
like every rejected input, and the next good reply is used; attempts lost with a service are
numbered in the record's reruns."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import msgpack
import numpy as np
import pytest
import zenoh
from zenoh_helpers import receive

from services.orchestrator.service import OrchestratorService
from services.orchestrator.trial import Observation, PortError
from shared.liveliness import Loss
from shared.messages import ERROR_REPORT, EXECUTE_REPLY, PLAN_REPLY, RANK_REPLY
from shared.scene import load_scene
from shared.session import SessionConfig

ROOT = Path(__file__).resolve().parent.parent
M = 3   # proposals of the frame


@pytest.fixture()
def service():
    orchestrator = OrchestratorService(SessionConfig(mode="peer", connect=[], listen=[], namespace="ports"))
    yield orchestrator
    orchestrator.close()


def _observation() -> Observation:
    proposals = {"pixel": np.zeros((M, 2), np.int32), "angle": np.zeros(M), "start": np.zeros((M, 3)),
                 "direction": np.tile([1.0, 0.0, 0.0], (M, 1)), "length": np.full(M, 0.1),
                 "segment": np.ones(M, np.int32)}
    frame = {"frame_id": "f1", "width": 2, "height": 1, "rgb": np.zeros((1, 2, 3), np.uint8),
             "depth": np.zeros((1, 2), np.float32), "K": np.eye(3), "T_base_camera": np.eye(4)}
    table = {"normal": np.array([0.0, 0.0, 1.0]), "offset": -0.72, "hull": np.zeros((3, 3))}
    return Observation(frame, {"frame_id": "f1", "table": table, "segments": np.zeros((1, 2), np.int32),
                               "proposals": proposals})


TRAJECTORY = {"arm": "left", "joint_names": [f"j{i}" for i in range(7)],
              "parts": [{"name": "push", "times": np.array([0.0, 1.0]), "positions": np.zeros((2, 7))}]}


def _raw_rank_reply(scores: np.ndarray, **extra: Any) -> bytes:
    """A rank reply packed by hand, as an outside ranker would: RANK_REPLY.encode refuses bad scores."""
    array = {"dtype": scores.dtype.str, "shape": list(scores.shape), "data": scores.tobytes()}
    body = {"frame_id": "f1", "scores": array, "elapsed": 0.001} | extra
    return msgpack.packb({"schema": RANK_REPLY.name, "version": [1, 0], "body": body}, use_bin_type=True)


def _serve(session: zenoh.Session, key: str, payload: Callable[[], bytes]) -> Any:
    return session.declare_queryable(key, lambda query: query.reply(key, payload()))


@pytest.mark.parametrize("scores, why", [
    (np.array([0.9, np.nan, 0.1]), "NaN"),
    (np.array([0.9, 0.1]), "2 scores; asked for frame f1 with 3 proposals"),
    (np.array([0.9, 1.5, 0.1]), "must lie in \\[0, 1\\]"),
    (np.array([0.9, 0.5, 0.1], np.float32), "dtype float32 where float64 is required"),
])
def test_a_refused_rank_reply_is_reported_on_the_orchestrators_errors_key(service, scores, why):
    keys = service.keys
    reports = service.session.declare_subscriber(keys.errors("orchestrator"), zenoh.handlers.FifoChannel(16))
    replies = [_raw_rank_reply(scores), _raw_rank_reply(np.array([0.9, 0.5, 0.1]), implementation="cnn",
                                                        decision_threshold=0.034, clearance_check=False)]
    ranker = _serve(service.session, keys.rank, lambda: replies.pop(0))
    with pytest.raises(PortError, match=f"rank: .*{why}"):
        service.ports.rank(_observation(), {"trial_id": "t", "push": 0})
    (report,) = receive(reports, ERROR_REPORT, 1, timeout=5.0)
    assert report["role"] == "orchestrator" and report["implementation"] == "paper-protocol"
    assert report["key"] == keys.rank and report["schema"] == "singulate/rank_reply"
    assert report["reason"] and report["time"] > 0
    scores, _ = service.ports.rank(_observation(), {"trial_id": "t", "push": 1})   # still working
    assert scores.tolist() == [0.9, 0.5, 0.1]
    assert service.ports.ranker == {"implementation": "cnn", "weights_sha256": None, "decision_threshold": 0.034,
                                     "clearance_check": False}
    ranker.undeclare()
    reports.undeclare()


def test_refused_plan_and_execute_replies_are_reported_too(service):
    keys = service.keys
    reports = service.session.declare_subscriber(keys.errors("orchestrator"), zenoh.handlers.FifoChannel(16))
    plan = {"ok": True, "frame_id": "f1", "proposal": 7, "attempts": [], "elapsed": 0.01}   # 7 of 3 proposals
    planner = _serve(service.session, keys.plan, lambda: PLAN_REPLY.encode(plan))
    robot = _serve(service.session, keys.execute,
                   lambda: EXECUTE_REPLY.encode({"ok": False, "error": "lost", "max_tracking_error": 0.0}))
    with pytest.raises(PortError, match="plan: a plan without a trajectory, or for proposal 7 of 3"):
        service.ports.plan(_observation(), np.array([0.9, 0.5, 0.1]))
    with pytest.raises(PortError, match="execute: the reply names no new frame"):
        service.ports.execute(TRAJECTORY, {"trial_id": "t", "push": 1, "step": 1})
    found = receive(reports, ERROR_REPORT, 2, timeout=5.0)
    assert [(r["key"], r["schema"]) for r in found] == [(keys.plan, PLAN_REPLY.name),
                                                         (keys.execute, EXECUTE_REPLY.name)]
    planner.undeclare()
    robot.undeclare()
    reports.undeclare()


def test_reruns_after_lost_services_are_numbered_and_the_reply_is_not_one_of_them(service, monkeypatch):
    import services.orchestrator.service as orchestrator

    loss = Loss("planner", "ompl", at=100.0, monotonic=0.0)
    monkeypatch.setattr(service.watch, "wait_up", lambda *_, **__: True)
    monkeypatch.setattr(service.ports, "loss", lambda wait=0.0: loss)
    monkeypatch.setattr(service, "_abort_robot", lambda: None)
    published = []
    monkeypatch.setattr(service, "_publish_attempt", published.append)
    monkeypatch.setattr(orchestrator, "run_trial", lambda ports, spec: {
        "termination": "aborted", "reason": "planner lost", "pushes": 0, "success": False})
    scene = load_scene(ROOT / "scenes/exp1/000.json")
    _, record = service.handle_trial({"trial_id": "t", "experiment": "", "method": "m", "scene": scene,
                                      "referee_stop": True}, service.keys.trial)
    n = orchestrator.RERUNS.max_reruns
    assert [p["attempt"] for p in published] == [r["attempt"] for r in record["reruns"]] == list(range(1, n + 1))
    assert record["reruns"][0] == {"attempt": 1, "termination": "aborted", "reason": "planner lost",
                                   "missing": "planner", "lost_at": 100.0}
    assert record["termination"] == "aborted" and record["missing"] == "planner"


def test_the_rank_timeout_is_a_setting_and_bench_gives_the_look_ahead_oracle_minutes():
    from services.orchestrator.config import RANK_TIMEOUT_ENV, OrchestratorSettings
    from singulate.bench import ranker_env

    orchestrator = OrchestratorService(SessionConfig(mode="peer", connect=[], listen=[], namespace="slow"),
                                       OrchestratorSettings(rank_timeout_s=900.0))
    try:
        assert orchestrator.ports.timeouts["rank"] == 900.0
    finally:
        orchestrator.close()
    with pytest.raises(ValueError, match="rank_timeout_s"):
        OrchestratorSettings(rank_timeout_s=0.0)
    assert float(ranker_env("oracle2", None)[RANK_TIMEOUT_ENV]) == 900.0
    assert RANK_TIMEOUT_ENV not in ranker_env("cnn", None)


def test_the_look_ahead_oracles_k_and_discount_come_from_the_environment(monkeypatch):
    from privileged.oracle2 import DISCOUNT_ENV, ENTRY, K_ENV, Oracle2Settings
    from shared.runner import settings_from_env

    monkeypatch.setenv(K_ENV, "4")
    monkeypatch.setenv(DISCOUNT_ENV, "0.5")
    assert settings_from_env(Oracle2Settings, ENTRY.env, "ranker") == Oracle2Settings(k=4, discount=0.5)
    monkeypatch.setenv(DISCOUNT_ENV, "1.5")
    with pytest.raises(ValueError):
        settings_from_env(Oracle2Settings, ENTRY.env, "ranker")
