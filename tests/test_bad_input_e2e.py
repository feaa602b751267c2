"""Property-based bad input over Zenoh: random bytes and mutated valid messages go to every input
of every service; each query still gets an answer (an error reply for what cannot be used), each
subscriber reports what it rejects on its errors key, and afterwards every service still answers
a valid request correctly. Hypothesis runs derandomized, so each run sends the same payloads."""

from __future__ import annotations

import copy
import time

import msgpack
import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from zenoh_helpers import receive

from services.orchestrator.trial import Observation, plan_request, rank_request
from shared import messages as msg
from shared.client import request
from shared.robot import pr2
from shared.scene import SCENES_ROOT, load_scene
from shared.wire import MAX_MESSAGE_BYTES, WireError
from singulate.client import reset_and_perceive

pytestmark = pytest.mark.e2e

SCENE = load_scene(SCENES_ROOT / "exp1" / "000.json")
EXAMPLES = 25
ANSWER_S = 30.0
PROPERTY = settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.data_too_large])

# ---------------------------------------------------------------- payloads


def _is_array(node: object) -> bool:
    return isinstance(node, dict) and {"dtype", "shape", "data"} <= set(node)


def _paths(node: object, prefix: tuple = ()) -> list[tuple]:
    """Every place in a decoded message one mutation can hit (arrays count as one leaf)."""
    found = [prefix]
    if _is_array(node):
        return found
    if isinstance(node, dict):
        for key, value in node.items():
            found += _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node[:6]):
            found += _paths(value, prefix + (i,))
    return found


ODD_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-2**40, 2**40), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.binary(max_size=12), st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def _mutate_array(array: dict, how: str, draw) -> dict:
    array = dict(array)
    if how == "dtype":
        array["dtype"] = draw(st.sampled_from(["<f2", "<i8", "|b1", ">f4", "<c8", "nonsense", "O"]))
    elif how == "shape":
        array["shape"] = draw(st.lists(st.integers(0, 7), max_size=4))
    elif how == "truncate":
        array["data"] = array["data"][: len(array["data"]) // 2]
    elif how == "huge":
        array["shape"] = [100_000, 100_000]
    elif how == "nan" and array["dtype"] in ("<f8", "<f4") and array["data"]:
        values = np.frombuffer(array["data"], dtype=array["dtype"]).copy()
        values[draw(st.integers(0, values.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        array["data"] = values.tobytes()
    return array


@st.composite
def bad_payloads(draw, valid: bytes) -> bytes:
    """Random bytes, or the valid message with one thing wrong in it."""
    kind = draw(st.sampled_from(["bytes", "envelope", "delete", "replace", "array"]))
    if kind == "bytes":
        return draw(st.binary(max_size=2048))
    message = msgpack.unpackb(valid, raw=False)
    if kind == "envelope":
        field = draw(st.sampled_from(["schema", "major", "minor", "body"]))
        if field == "schema":
            message["schema"] = draw(st.sampled_from(["singulate/other", "", "x" * 300]))
        elif field == "major":
            message["version"] = [draw(st.sampled_from([0, 2, 9, -1])), 0]
        elif field == "minor":
            message["version"] = [message["version"][0], "one"]
        else:
            message["body"] = draw(ODD_VALUES)
        return msgpack.packb(message, use_bin_type=True)
    places = [p for p in _paths(message["body"]) if p]
    arrays = [p for p in places if _is_array(_get(message["body"], p))]
    if kind == "array" and arrays:
        path = draw(st.sampled_from(arrays))
        how = draw(st.sampled_from(["dtype", "shape", "truncate", "huge", "nan"]))
        _set(message["body"], path, _mutate_array(_get(message["body"], path), how, draw))
    elif places:
        path = draw(st.sampled_from(places))
        if kind == "delete":
            parent = _get(message["body"], path[:-1])
            del parent[path[-1]]
        else:
            _set(message["body"], path, draw(ODD_VALUES))
    return msgpack.packb(message, use_bin_type=True)


def _get(node, path):
    for part in path:
        node = node[part]
    return node


def _set(node, path, value):
    _get(node, path[:-1])[path[-1]] = value


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def perceived(session, stack):
    frame, proposals = reset_and_perceive(session, stack.session_config.keys, SCENE)
    return Observation(frame, proposals)


def _answer(session, key: str, payload: bytes) -> tuple[int, int]:
    """(ok replies, error replies) of one query; an error reply must be an error report."""
    ok = err = 0
    for reply in session.get(key, payload=payload, timeout=ANSWER_S):
        if reply.ok is not None:
            ok += 1
        else:
            raw = reply.err.payload.to_bytes()
            assert raw != b"Timeout", f"{key} did not answer within {ANSWER_S} s"
            msg.ERROR_REPORT.decode(raw, key)
            err += 1
    return ok, err


def _fuzz_query(session, key: str, schema, valid: bytes, data) -> None:
    payload = data.draw(bad_payloads(valid))
    ok, err = _answer(session, key, payload)
    assert ok + err == 1, f"{key}: {ok} replies and {err} error replies"
    try:
        schema.decode(payload, key)
    except WireError:
        assert err == 1, f"{key} accepted a message its schema rejects"


# ---------------------------------------------------------------- queries


def _valid(schema, body) -> bytes:
    return schema.encode(body)


def _wave() -> dict:
    """A short execute request: the left arm holds its home pose for half a second."""
    home = pr2.home_pose("left")
    return {"arm": "left", "joint_names": pr2.arm_joints("left"),
            "parts": [{"name": "hold", "times": np.array([0.0, 0.5]), "positions": np.stack([home, home])}]}


@pytest.mark.parametrize("which", ["reset", "capture", "execute", "ground_truth", "abort"])
@PROPERTY
@given(data=st.data())
def test_simrobot_queries_survive_bad_payloads(session, keys, which, data):
    key, schema, body = {
        "reset": (keys.reset, msg.RESET_REQUEST, {"scene": SCENE}),
        "capture": (keys.capture, msg.CAPTURE_REQUEST, {}),
        "execute": (keys.execute, msg.EXECUTE_REQUEST, _wave()),
        "ground_truth": (keys.ground_truth_query, msg.GROUND_TRUTH_REQUEST, {}),
        "abort": (keys.abort, msg.ABORT_REQUEST, {}),
    }[which]
    _fuzz_query(session, key, schema, _valid(schema, body), data)


def test_simrobot_serves_after_bad_payloads(session, keys):
    frame, proposals = reset_and_perceive(session, keys, SCENE)
    truth = request(session, keys.ground_truth_query, msg.GROUND_TRUTH_REQUEST, {}, msg.GROUND_TRUTH)
    assert frame["scene"] == SCENE["name"] and proposals["frame_id"] == frame["frame_id"]
    assert [o["name"] for o in truth["objects"]] == [o["name"] for o in SCENE["objects"]]


@PROPERTY
@given(data=st.data())
def test_ranker_survives_bad_payloads(session, keys, perceived, data):
    body = rank_request(perceived, {"trial_id": "fuzz", "push": 0, "step": 0})
    _fuzz_query(session, keys.rank, msg.RANK_REQUEST, _valid(msg.RANK_REQUEST, body), data)


def test_ranker_serves_after_bad_payloads(session, keys, perceived):
    body = rank_request(perceived, {"trial_id": "fuzz", "push": 0, "step": 0})
    reply = request(session, keys.rank, msg.RANK_REQUEST, body, msg.RANK_REPLY, timeout=60)
    assert reply["frame_id"] == perceived.frame["frame_id"]
    assert reply["scores"].shape == perceived.proposals["proposals"]["angle"].shape


def _plan_body(perceived):
    scores = np.zeros(len(perceived.proposals["proposals"]["angle"]))
    scores[:5] = 0.9
    return plan_request(perceived, scores)


@PROPERTY
@given(data=st.data())
def test_planner_survives_bad_payloads(session, keys, perceived, data):
    _fuzz_query(session, keys.plan, msg.PLAN_REQUEST, _valid(msg.PLAN_REQUEST, _plan_body(perceived)), data)


def test_planner_serves_after_bad_payloads(session, keys):
    fresh = Observation(*reset_and_perceive(session, keys, SCENE))   # its frame is the planner's latest
    reply = request(session, keys.plan, msg.PLAN_REQUEST, _plan_body(fresh), msg.PLAN_REPLY, timeout=120)
    assert reply["frame_id"] == fresh.frame["frame_id"] and reply["attempts"]


def _trial_body():
    return {"trial_id": "fuzz", "experiment": "test", "method": "m", "scene": SCENE, "referee_stop": True,
            "max_pushes": 0}


@PROPERTY
@given(data=st.data())
def test_orchestrator_survives_bad_payloads(session, keys, data):
    _fuzz_query(session, keys.trial, msg.TRIAL_REQUEST, _valid(msg.TRIAL_REQUEST, _trial_body()), data)


def test_orchestrator_serves_after_bad_payloads(session, keys):
    record = request(session, keys.trial, msg.TRIAL_REQUEST, _trial_body(), msg.TRIAL_RECORD, timeout=300)
    assert record["termination"] == "budget" and record["pushes"] == 0, record["reason"]


# ---------------------------------------------------------------- publications


@pytest.fixture(scope="module")
def reports(session, stack):
    sub = session.declare_subscriber(stack.session_config.keys.all_errors, zenoh.handlers.FifoChannel(4096))
    time.sleep(0.3)
    yield sub
    sub.undeclare()


def _reporters(reports, timeout: float = 10.0) -> dict[str, set[str]]:
    """The roles that reported, by the key of what they rejected."""
    found: dict[str, set[str]] = {}
    for report in receive(reports, msg.ERROR_REPORT, 4096, timeout=timeout):
        found.setdefault(report["key"], set()).add(report["role"])
    return found


@PROPERTY
@given(data=st.data())
def test_frame_subscribers_survive_bad_frames(session, keys, perceived, reports, data):
    session.put(keys.frame, data.draw(bad_payloads(msg.FRAME.encode(perceived.frame))))
    time.sleep(0.02)


@PROPERTY
@given(data=st.data())
def test_the_orchestrator_survives_bad_proposals(session, keys, perceived, reports, data):
    session.put(keys.proposals, data.draw(bad_payloads(msg.PROPOSALS.encode(perceived.proposals))))
    time.sleep(0.02)


def test_bad_publications_were_reported_and_everything_still_serves(session, keys, reports):
    reporters = _reporters(reports)
    assert {"perception", "planner", "orchestrator"} <= reporters.get(keys.frame, set())
    assert "orchestrator" in reporters.get(keys.proposals, set())
    test_simrobot_serves_after_bad_payloads(session, keys)
    test_planner_serves_after_bad_payloads(session, keys)
    test_orchestrator_serves_after_bad_payloads(session, keys)


def test_an_oversized_payload_is_refused_by_size(session, keys):
    ok, err = _answer(session, keys.rank, b"\x00" * (MAX_MESSAGE_BYTES + 1))
    assert (ok, err) == (0, 1)
    reason = msg.ERROR_REPORT.decode(next(iter(session.get(keys.rank, payload=b"\x00" * (MAX_MESSAGE_BYTES + 1),
                                                       timeout=ANSWER_S))).err.payload.to_bytes())["reason"]
    assert "more than" in reason


def test_a_scene_with_an_unknown_mesh_is_refused(session, keys):
    scene = copy.deepcopy(SCENE)
    scene["objects"][0] = dict(scene["objects"][0], shape="mesh", mesh="meshes/not_there.obj")
    ok, err = _answer(session, keys.reset, msg.RESET_REQUEST.encode({"scene": scene}))
    assert (ok, err) == (0, 1)
