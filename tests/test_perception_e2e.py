"""perception in the running stack: proposals for every frame, clear errors for unusable ones, and
``singulate proposals`` on the Done-when scene."""

import json
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
import zenoh
from zenoh_helpers import receive

from shared.client import request
from shared.frames import FrameSubscription
from shared.messages import (
    ACK,
    CAPTURE_REQUEST,
    ERROR_REPORT,
    FRAME,
    GROUND_TRUTH,
    GROUND_TRUTH_REQUEST,
    PROPOSALS,
)
from shared.protocol import FrameIds
from shared.scene import SCENES_ROOT, load_scene
from singulate.client import reset_and_perceive
from singulate.compose import REPO_ROOT
from singulate.evaluation import covered_objects, object_surface

pytestmark = pytest.mark.e2e


def test_each_frame_gets_its_proposals(session, keys):
    frame, result = reset_and_perceive(session, keys, load_scene(SCENES_ROOT / "exp1" / "000.json"))
    assert result["error"] is None
    assert result["segments"].shape == (540, 960) and result["segments"].max() > 0
    np.testing.assert_array_equal(result["K"], frame["K"])
    np.testing.assert_array_equal(result["T_base_camera"], frame["T_base_camera"])
    p = result["proposals"]
    assert 0 < len(p["angle"]) <= 200
    assert set(np.unique(p["segment"])) <= set(np.unique(result["segments"])) - {0}
    assert result["table"]["normal"][2] > 0.99 and result["table"]["hull"].shape[1] == 3


def _fake_frame(depth, frame_id):
    h, w = depth.shape
    K = np.array([[530.0, 0, w / 2 - 0.5], [0, 530.0, h / 2 - 0.5], [0, 0, 1]])
    return {"frame_id": frame_id, "scene": "fake", "stamp": 0.0, "width": w, "height": h,
            "rgb": np.zeros((h, w, 3), np.uint8), "depth": depth, "K": K, "T_base_camera": np.eye(4),
            "joint_names": [], "joint_positions": np.zeros(0)}


def test_an_unusable_frame_is_reported_and_perception_goes_on(session, keys):
    reports = session.declare_subscriber(keys.errors("perception"), zenoh.handlers.FifoChannel(16))
    results = FrameSubscription(session, keys.proposals, PROPOSALS)
    time.sleep(0.3)
    publish = session.declare_publisher(keys.frame)
    fake_id = FrameIds("fake").next()
    publish.put(FRAME.encode(_fake_frame(np.zeros((54, 96), np.float32), fake_id)))  # no valid depth
    failed = results.wait(fake_id, timeout=20)
    assert "no valid depth" in failed["error"] and len(failed["proposals"]["angle"]) == 0
    publish.put(b"\x93not a frame")
    seen = receive(reports, ERROR_REPORT, 2)
    reports.undeclare()
    publish.undeclare()
    assert len(seen) == 2 and all(r["role"] == "perception" and r["key"] == keys.frame for r in seen)
    assert fake_id in seen[0]["reason"] and "no valid depth" in seen[0]["reason"]
    # still serving: a real frame gets its proposals
    frame_id = request(session, keys.capture, CAPTURE_REQUEST, {}, ACK)["frame_id"]
    result = results.wait(frame_id)
    results.close()
    assert result["error"] is None and len(result["proposals"]["angle"]) > 0


def test_singulate_proposals_covers_every_object_of_exp4(stack, session, keys, tmp_path):
    scene_path = SCENES_ROOT / "exp4" / "000.json"
    cmd = [sys.executable, "-m", "singulate.cli", "proposals", "--scene", str(scene_path), "--out", str(tmp_path),
           *[a for c in stack.session_config.connect for a in ("--connect", c)], "--namespace", keys.namespace]
    run = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert {p.name for p in tmp_path.iterdir()} == {"segments.png", "overlay.png", "proposals.json"}
    assert cv2.imread(str(tmp_path / "overlay.png")).shape == (540, 960, 3)
    doc = json.loads((tmp_path / "proposals.json").read_text())
    assert set(doc) == {"frame_id", "K", "camera_pose", "table", "proposals"}
    assert set(doc["table"]) == {"normal", "offset", "hull"}
    starts = np.array([p["start"] for p in doc["proposals"]])
    assert set(doc["proposals"][0]) == {"pixel", "angle", "start", "direction", "length", "segment"}
    # scored against the simulator's ground truth of the same, unmoved scene
    truth = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH)
    specs = {o["name"]: o for o in load_scene(scene_path)["objects"]}
    surfaces = {o["name"]: object_surface(specs[o["name"]], o["position"], o["quaternion"]) for o in truth["objects"]}
    assert len(surfaces) == 8
    distance = covered_objects(starts, surfaces)
    assert max(distance.values()) <= 0.015, distance
