"""End to end over Zenoh on loopback: the real launcher, router and simrobot, shared by the tests."""

import json
import os
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest
import zenoh
from zenoh_helpers import processes_of, receive

from shared import messages as msg
from shared.client import RequestError, request
from shared.frames import FrameSubscription
from shared.robot import pr2
from shared.scene import SCENES_ROOT, load_scene
from shared.session import open_session
from singulate.client import frame_waiter
from singulate.compose import REPO_ROOT
from singulate.launcher import Stack, StackOptions, free_port
from singulate.snapshot import snapshot

pytestmark = pytest.mark.e2e
SCENE = load_scene(SCENES_ROOT / "exp1" / "000.json")


def _reset(session, keys):
    waiter = frame_waiter(session, keys)
    try:
        ack = request(session, keys.reset, msg.RESET_REQUEST, {"scene": SCENE}, msg.ACK, timeout=120)
        return ack, waiter.wait(ack["frame_id"])
    finally:
        waiter.close()


def test_liveliness_of_every_service_is_seen(stack):
    assert {"simrobot", "perception"} <= stack.roles_alive()
    assert ("simrobot", "sapien") in stack.alive and ("perception", "surface-patches") in stack.alive


def test_reset_sends_a_frame_that_decodes(session, keys):
    ack, frame = _reset(session, keys)
    assert ack["ok"] and frame["scene"] == "exp1/000"
    assert frame["rgb"].shape == (540, 960, 3) and frame["depth"].dtype == np.float32
    assert frame["joint_names"] == sorted(frame["joint_names"], key=frame["joint_names"].index)
    assert set(pr2.arm_joints("left")) <= set(frame["joint_names"])
    np.testing.assert_allclose(frame["K"][0, 0], 530.0)


def test_frame_ids_differ_across_requests(session, keys):
    first = request(session, keys.capture, msg.CAPTURE_REQUEST, {}, msg.ACK)["frame_id"]
    second = request(session, keys.capture, msg.CAPTURE_REQUEST, {}, msg.ACK)["frame_id"]
    assert first != second


def test_ground_truth_names_every_object(session, keys):
    truth = request(session, keys.ground_truth_query, msg.GROUND_TRUTH_REQUEST, {}, msg.GROUND_TRUTH)
    assert [o["name"] for o in truth["objects"]] == [o["name"] for o in SCENE["objects"]]
    for obj, spec in zip(truth["objects"], SCENE["objects"]):
        assert np.linalg.norm(obj["position"] - spec["pose"]["position"]) < 0.01  # settled start


def test_bad_input_is_reported_and_the_service_keeps_serving(session, keys):
    reports = session.declare_subscriber(keys.all_errors, zenoh.handlers.FifoChannel(16))
    time.sleep(0.3)
    # not msgpack
    with pytest.raises(RequestError, match="not msgpack"):
        for reply in session.get(keys.reset, payload=b"\x00\xffjunk", timeout=10):
            raise RequestError(keys.reset, msg.ERROR_REPORT.decode(reply.err.payload.to_bytes())["reason"])
    # a future major version
    future = msgpack.packb({"schema": "singulate/reset_request", "version": [9, 0], "body": {}})
    for reply in session.get(keys.reset, payload=future, timeout=10):
        assert "version 9.0 is not supported" in msg.ERROR_REPORT.decode(reply.err.payload.to_bytes())["reason"]
    # a scene that fails validation
    broken = dict(SCENE, objects=[dict(SCENE["objects"][0], mass=-1)])
    with pytest.raises(RequestError, match="objects\\[0\\] \\(book_0\\).mass"):
        request(session, keys.reset, msg.RESET_REQUEST, {"scene": broken}, msg.ACK)
    seen = receive(reports, msg.ERROR_REPORT, 3, timeout=5)
    reports.undeclare()
    assert len(seen) == 3 and all(r["role"] == "simrobot" and r["key"] == keys.reset for r in seen)
    ack, frame = _reset(session, keys)  # still serving
    assert ack["ok"] and frame["frame_id"] == ack["frame_id"]


def _arm_request(arm, positions, duration=2.0):
    times = np.linspace(0.0, duration, len(positions))
    return {"arm": arm, "joint_names": pr2.arm_joints(arm),
            "parts": [{"name": "wave", "times": times, "positions": np.asarray(positions, dtype=np.float64)}]}


def test_execute_tracks_with_physics_and_returns_home(session, keys):
    home = pr2.home_pose("left")
    raised = home + np.array([-0.4, 0.2, 0.0, 0.5, 0.0, 0.2, 0.0])
    reply = request(session, keys.execute, msg.EXECUTE_REQUEST, _arm_request("left", [home, raised, home]),
                    msg.EXECUTE_REPLY, timeout=60)
    assert reply["ok"], reply
    assert reply["max_tracking_error"] < 0.2
    waiter = frame_waiter(session, keys)
    frame_id = request(session, keys.capture, msg.CAPTURE_REQUEST, {}, msg.ACK)["frame_id"]
    frame = waiter.wait(frame_id)
    waiter.close()
    q = dict(zip(frame["joint_names"], frame["joint_positions"]))
    assert max(abs(q[n] - h) for n, h in zip(pr2.arm_joints("left"), home)) < 0.05


def test_execute_refuses_limits_and_says_which_part(session, keys):
    home = pr2.home_pose("right")
    beyond = home.copy()
    beyond[3] = 0.5  # elbow flex upper limit is 0
    reply = request(session, keys.execute, msg.EXECUTE_REQUEST, _arm_request("right", [home, beyond]),
                    msg.EXECUTE_REPLY, timeout=60)
    assert not reply["ok"] and reply["failed_part"] == "wave" and "r_elbow_flex_joint" in reply["error"]
    with pytest.raises(RequestError, match="7 joints of the left arm"):
        bad = _arm_request("left", [home, home])
        bad["joint_names"] = pr2.arm_joints("right")
        request(session, keys.execute, msg.EXECUTE_REQUEST, bad, msg.EXECUTE_REPLY)


def test_abort_stops_a_running_execution(session, keys):
    home = pr2.home_pose("left")
    slow = home + np.array([-0.6, 0.3, 0.0, 0.6, 0.0, 0.3, 0.0])
    # physics runs faster than real time: a motion of 200 simulated seconds is still running
    start = time.monotonic()
    payload = msg.EXECUTE_REQUEST.encode(_arm_request("left", [home, slow, home], 200.0))
    replies = session.get(keys.execute, payload=payload, timeout=120)
    time.sleep(0.5)
    assert request(session, keys.abort, msg.ABORT_REQUEST, {}, msg.ACK)["ok"]
    reply = msg.EXECUTE_REPLY.decode(next(iter(replies)).ok.payload.to_bytes())
    assert not reply["ok"] and reply["error"] == "aborted" and reply["frame_id"]
    assert time.monotonic() - start < 20


def test_snapshot_joins_the_running_stack(stack, tmp_path):
    meta = snapshot(SCENES_ROOT / "exp1" / "000.json", tmp_path, stack.session_config)
    assert {p.name for p in tmp_path.iterdir()} == {"rgb.png", "depth.npy", "meta.json"}
    saved = json.loads((tmp_path / "meta.json").read_text())
    assert saved["width"] == 960 and np.asarray(saved["camera_pose"]).shape == (4, 4)
    depth = np.load(tmp_path / "depth.npy")
    assert depth.shape == (540, 960) and depth.dtype == np.float32 and meta["frame_id"]
    assert [o["name"] for o in saved["objects"]] == [o["name"] for o in SCENE["objects"]]


def test_up_leaves_a_recording_with_images_and_robot(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "singulate.cli", "up", "--scene", str(SCENES_ROOT / "exp1" / "000.json"),
           "--router-port", str(free_port()), "--rerun-port", str(free_port()), "--namespace", "rec",
           "--run-dir", str(run_dir), "--duration", "3"]
    result = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "simrobot |" in result.stderr and "stack up" in result.stdout and "simrobot |" not in result.stdout
    assert "\x1b[" not in result.stderr   # no colour codes where no terminal reads them
    recording = run_dir / "recording.rrd"
    assert recording.stat().st_size > 10_000
    rrd = subprocess.run([str(REPO_ROOT / ".venv" / "bin" / "rerun"), "rrd", "print", str(recording)],
                         capture_output=True, text=True, timeout=120)
    listing = rrd.stdout + rrd.stderr
    for entity in ("/simrobot/world/camera/rgb", "/simrobot/world/camera/depth",
                   "/simrobot/world/robot/l_upper_arm_link", "/perception/image/segments",
                   "/perception/image/proposals", "/perception/world/table_hull"):
        assert entity in listing, listing[-2000:]


def test_an_outside_service_takes_the_place_of_a_skipped_one(tmp_path):
    options = StackOptions(namespace="swap", router_port=0, rerun=False, skip=("simrobot",), run_dir=tmp_path)
    with Stack(options) as stack:
        assert [spec.role for spec in stack.specs] == ["perception", "planner", "ranker", "orchestrator"]
        stack.wait_ready(timeout=60)
        env = {**os.environ, **stack.session_config.env(), "PYTHONPATH": str(REPO_ROOT)}
        outside = subprocess.Popen([sys.executable, "-m", "services.simrobot", "--width", "320", "--height", "180"],
                                   cwd=REPO_ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 120
            while "simrobot" not in stack.roles_alive() and time.monotonic() < deadline:
                time.sleep(0.2)
            assert "simrobot" in stack.roles_alive()
            with open_session(stack.session_config) as s:
                results = FrameSubscription(s, stack.session_config.keys.proposals, msg.PROPOSALS)
                ack, frame = _reset(s, stack.session_config.keys)
                result = results.wait(ack["frame_id"])
                results.close()
            assert frame["width"] == 320 and frame["depth"].shape == (180, 320)
            # the stack's own perception served the outside robot's frame
            assert result["error"] is None and result["segments"].shape == (180, 320)
        finally:
            outside.terminate()
            outside.wait(timeout=30)


def test_a_tool_stopped_with_sigterm_stops_its_private_stack(tmp_path):
    import signal

    namespace = f"sigterm{os.getpid()}"
    tool = subprocess.Popen([sys.executable, "-m", "singulate.cli", "collect", "--policy", "random", "--interactions",
                             "100", "--seed", "7", "--namespace", namespace, "--out", str(tmp_path / "data")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(processes_of(namespace)) < 5:   # the router and the four services it needs
        assert time.monotonic() < deadline and tool.poll() is None, "the stack did not come up"
        time.sleep(0.5)
    tool.send_signal(signal.SIGTERM)
    assert tool.wait(timeout=60) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 20
    while processes_of(namespace) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert processes_of(namespace) == []


def test_a_tool_joining_a_stack_refuses_a_viewer_and_a_ranker_that_is_not_alive(stack, caplog):
    """Joining a running stack, names are checked against what is alive there, before anything
    runs: one line and exit 2, and the stack goes on serving."""
    from singulate.cli import main

    join = ["--connect", stack.session_config.connect[0], "--namespace", stack.session_config.namespace]
    scene = str(SCENES_ROOT / "exp1" / "000.json")
    assert main(["trial", "--scene", scene, "--viewer", *join]) == 2
    assert "leave --viewer out" in caplog.text
    assert main(["trial", "--scene", scene, "--ranker", "random", *join]) == 2
    assert "the running stack's ranker is" in caplog.text and "not 'random'" in caplog.text
    assert "Traceback" not in caplog.text
