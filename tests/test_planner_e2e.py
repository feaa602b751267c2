"""The planner in the running stack: a planned push moves the object, an unreachable proposal gets
"no plan" with its reason, bad requests are refused while the planner goes on, and an abort
stops a planned motion where it is."""

import json
import re
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest

from services.planner.config import PlannerConfig
from services.planner.core import CODES, plan_ranked
from services.planner.world import build_world
from services.simrobot.scenegen import single_object_scene
from shared import messages as msg
from shared.client import RequestError, request
from shared.robot import pr2
from shared.scene import save_scene
from shared.seeding import frame_seed
from singulate.client import frame_waiter, reset_and_perceive
from singulate.compose import REPO_ROOT
from singulate.evaluation import EFFECT_ANGLE, EFFECT_DISTANCE, centred_push_scores, push_effect
from singulate.launcher import free_port

pytestmark = pytest.mark.e2e
PLAN_TIMEOUT = 30.0


def _plan_request(frame, proposals, scores=None, **extra):
    p = proposals["proposals"]
    if scores is None:
        scores = centred_push_scores(p, proposals["segments"], frame["depth"], frame["K"], frame["T_base_camera"])
    return {"frame_id": frame["frame_id"], "table": proposals["table"],
            "proposals": {"start": p["start"], "direction": p["direction"], "length": p["length"]},
            "scores": np.asarray(scores, dtype=np.float64), **extra}


def _object_position(session, keys):
    truth = request(session, keys.ground_truth_query, msg.GROUND_TRUTH_REQUEST, {}, msg.GROUND_TRUTH)
    return truth["objects"][0]["position"]


def test_a_planned_push_moves_the_object(session, keys):
    frame, proposals = reset_and_perceive(session, keys, single_object_scene("single/e2e", seed=1))
    before = _object_position(session, keys)
    reply = request(session, keys.plan, msg.PLAN_REQUEST, _plan_request(frame, proposals), msg.PLAN_REPLY,
                    timeout=PLAN_TIMEOUT)
    assert reply["ok"], reply
    assert reply["attempts"][-1]["ok"] and reply["attempts"][-1]["proposal"] == reply["proposal"]
    trajectory = reply["trajectory"]
    assert [part["name"] for part in trajectory["parts"]] == ["reach", "push", "retract"]
    for j, name in enumerate(trajectory["joint_names"]):
        limit = pr2.JOINT_LIMITS[name]
        for part in trajectory["parts"]:
            q, t = part["positions"][:, j], part["times"]
            assert limit.continuous or (limit.lower - 1e-9 <= q.min() and q.max() <= limit.upper + 1e-9)
            assert (np.abs(np.diff(q)) <= limit.velocity * np.diff(t) + 1e-9).all()
    executed = request(session, keys.execute, msg.EXECUTE_REQUEST, trajectory, msg.EXECUTE_REPLY, timeout=120)
    assert executed["ok"], executed
    assert executed["table_contacts"] == []
    distance, angle = push_effect(before, _object_position(session, keys),
                                  proposals["proposals"]["direction"][reply["proposal"]])
    assert distance >= EFFECT_DISTANCE and angle <= EFFECT_ANGLE, (distance, angle)


def test_an_unreachable_proposal_gets_no_plan_and_its_reason(session, keys):
    frame, proposals = reset_and_perceive(session, keys, single_object_scene("single/e2e", seed=2))
    far = {"start": np.array([[1.6, 0.0, 0.76], [0.6, 0.0, 0.76]]),
           "direction": np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), "length": np.array([0.2, 0.2])}
    body = {"frame_id": frame["frame_id"], "table": proposals["table"], "proposals": far,
            "scores": np.array([0.9, 0.1])}  # the second is not positive: never tried
    reply = request(session, keys.plan, msg.PLAN_REQUEST, body, msg.PLAN_REPLY, timeout=PLAN_TIMEOUT)
    assert not reply["ok"] and reply["trajectory"] is None
    assert [a["proposal"] for a in reply["attempts"]] == [0]
    assert "out of reach" in reply["attempts"][0]["reason"], reply
    assert reply["attempts"][0]["code"] == "leaves_workspace" and reply["safety_stop"] is False
    assert reply["reason"]


def test_one_proposal_per_request_over_the_protocol_plans_as_the_core_does_and_repeats(session, keys):
    """An outside check: every proposal of a pile's frame sent alone; the service's answers equal
    the pure core's on the same frame (same seed, same work), the same request again gives the same
    trajectory after other requests, and every refusal has its code."""
    scene = json.loads((REPO_ROOT / "scenes" / "exp1" / "003.json").read_text())
    frame, proposals = reset_and_perceive(session, keys, scene)
    joints = dict(zip(frame["joint_names"], frame["joint_positions"].tolist()))
    table, p = proposals["table"], proposals["proposals"]
    config = PlannerConfig()
    world = build_world(frame["depth"], frame["K"], frame["T_base_camera"], table["normal"], float(table["offset"]),
                        table["hull"], pr2.arm_capsules(joints), config)
    seed = frame_seed(config.seed, frame.get("context"), frame["depth"], joints)
    count = min(12, len(p["length"]))
    replies = []
    for i in range(count):
        scores = np.zeros(len(p["length"]))
        scores[i] = 1.0
        reply = request(session, keys.plan, msg.PLAN_REQUEST, _plan_request(frame, proposals, scores), msg.PLAN_REPLY,
                        timeout=PLAN_TIMEOUT)
        core = plan_ranked(p["start"], p["direction"], p["length"], scores, world, joints, config, seed=seed)
        assert reply["ok"] == (core.plan is not None), (i, reply["attempts"], core.attempts)
        assert reply["attempts"][0]["code"] == core.attempts[0].code
        assert reply["ok"] or reply["attempts"][0]["code"] in CODES
        if reply["ok"]:
            for part, mine in zip(reply["trajectory"]["parts"], core.plan.parts):
                np.testing.assert_allclose(part["positions"], mine.positions, rtol=0, atol=1e-9)
        replies.append((scores, reply))
    planned = [(scores, reply) for scores, reply in replies if reply["ok"]]
    assert planned and len(planned) < count            # a pile: some pushes can be made, some cannot
    scores, first = planned[0]
    again = request(session, keys.plan, msg.PLAN_REQUEST, _plan_request(frame, proposals, scores), msg.PLAN_REPLY,
                    timeout=PLAN_TIMEOUT)
    for a, b in zip(first["trajectory"]["parts"], again["trajectory"]["parts"]):
        np.testing.assert_array_equal(a["positions"], b["positions"])


def test_bad_plan_requests_are_refused_and_the_planner_goes_on(session, keys):
    frame, proposals = reset_and_perceive(session, keys, single_object_scene("single/e2e", seed=2))
    with pytest.raises(RequestError, match="not received"):
        request(session, keys.plan, msg.PLAN_REQUEST, dict(_plan_request(frame, proposals), frame_id="no.such.frame"),
                msg.PLAN_REPLY, timeout=PLAN_TIMEOUT)
    upside_down = dict(proposals["table"], normal=-proposals["table"]["normal"])
    with pytest.raises(RequestError, match="does not point up"):
        request(session, keys.plan, msg.PLAN_REQUEST, dict(_plan_request(frame, proposals), table=upside_down),
                msg.PLAN_REPLY, timeout=PLAN_TIMEOUT)
    # a score out of [0, 1], which our own encoder would refuse to send
    envelope = msgpack.unpackb(msg.PLAN_REQUEST.encode(_plan_request(frame, proposals)))
    scores = envelope["body"]["scores"]
    scores["data"] = np.full(len(proposals["proposals"]["length"]), 2.0).tobytes()
    replies = list(session.get(keys.plan, payload=msgpack.packb(envelope), timeout=PLAN_TIMEOUT))
    assert replies and replies[0].err is not None
    assert "scores must lie in [0, 1]" in msg.ERROR_REPORT.decode(replies[0].err.payload.to_bytes())["reason"]
    reply = request(session, keys.plan, msg.PLAN_REQUEST, _plan_request(frame, proposals), msg.PLAN_REPLY,
                    timeout=PLAN_TIMEOUT)
    assert reply["ok"], reply


def test_an_abort_stops_a_planned_motion_where_it_is(session, keys):
    frame, proposals = reset_and_perceive(session, keys, single_object_scene("single/e2e", seed=1))
    reply = request(session, keys.plan, msg.PLAN_REQUEST, _plan_request(frame, proposals), msg.PLAN_REPLY,
                    timeout=PLAN_TIMEOUT)
    assert reply["ok"], reply
    slow = dict(reply["trajectory"])  # 200 times slower: physics outruns the clock otherwise
    slow["parts"] = [dict(part, times=part["times"] * 200.0) for part in slow["parts"]]
    result = {}
    runner = threading.Thread(target=lambda: result.update(
        request(session, keys.execute, msg.EXECUTE_REQUEST, slow, msg.EXECUTE_REPLY, timeout=120)))
    frames = frame_waiter(session, keys)
    try:
        runner.start()
        time.sleep(3.0)   # 1 s left the arm within 0.05 rad of home on a loaded machine
        assert request(session, keys.abort, msg.ABORT_REQUEST, {}, msg.ACK)["ok"]
        runner.join(60)
        assert result and not result["ok"] and result["error"] == "aborted" and result["failed_part"] == "reach"
        stopped = frames.wait(result["frame_id"])
        later = frames.wait(request(session, keys.capture, msg.CAPTURE_REQUEST, {}, msg.ACK)["frame_id"])
    finally:
        frames.close()
    arm = pr2.arm_joints(slow["arm"])
    index = [stopped["joint_names"].index(n) for n in arm]
    q_stop, q_later = stopped["joint_positions"][index], later["joint_positions"][index]
    assert np.abs(q_stop - pr2.home_pose(slow["arm"])).max() > 0.05  # it left home and did not go back
    np.testing.assert_allclose(q_later, q_stop, atol=2e-3)            # and it holds still



def _translations(rrd_print: str, entity: str) -> list[list[float]]:
    """The Transform3D translations logged for one entity, in the order ``rerun rrd print -vvv`` shows."""
    current, found = None, []
    for line in rrd_print.splitlines():
        chunk = re.match(r"Chunk\(\S+\) with \d+ rows .* - (\S+) - ", line)
        if chunk:
            current = chunk.group(1)
        elif current == entity and "row_" in line:
            found.append(json.loads(line.split("┆")[-1].strip(" │")[1:-1]))
    return found


def test_singulate_push_records_a_planned_push_that_moves_the_object(tmp_path):
    scene_path = tmp_path / "single.json"
    save_scene(single_object_scene("single/recorded", seed=1), scene_path)
    run = subprocess.run([sys.executable, "-m", "singulate.cli", "push", "--scene", str(scene_path), "--out",
                          str(tmp_path / "run"), "--connect",
                          f"tcp/127.0.0.1:{free_port()}"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads((tmp_path / "run" / "push.json").read_text())   # beside the recording
    assert report["planned"] and report["executed"] and report["table_contacts"] == []
    (name, moved), = report["moved"].items()
    assert moved["distance"] >= EFFECT_DISTANCE and moved["angle"] <= EFFECT_ANGLE, report
    listing = subprocess.run([str(REPO_ROOT / ".venv" / "bin" / "rerun"), "rrd", "print", "-vvv",
                              str(tmp_path / "run" / "recording.rrd")], capture_output=True, timeout=120)
    text = listing.stdout.decode("utf-8", errors="replace")
    for entity in ("/planner/world/tool_path", "/planner/world/proposal", f"/simrobot/world/objects/{name}"):
        assert f" - {entity} - " in text, entity
    path = np.array(_translations(text, f"/simrobot/world/objects/{name}"))
    assert len(path) > 20  # the motion is logged as it happens, not only at the frames
    assert np.linalg.norm(path[-1, :2] - path[0, :2]) >= EFFECT_DISTANCE
