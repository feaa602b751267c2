"""Trials end to end over Zenoh on loopback: the real services, a 2-object scene, an outside
ranker from examples/ in place of the stack's, bad requests, and the recording of a trial."""

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from services.orchestrator.trial import TERMINATIONS
from shared.client import RequestError, request
from shared.messages import ACK, TRIAL_RECORD, TRIAL_REQUEST
from shared.scene import load_scene
from singulate.conformance import check_ranker, report

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
STAGES = {"reset", "perception", "ranking", "planning", "execution", "render", "transport", "referee", "total"}


def two_boxes(name="test/two_boxes"):
    """Two boxes side by side, 1 mm apart, in front of the robot."""
    scene = load_scene(ROOT / "scenes/exp1/000.json")
    top = scene["table"]["height"]
    scene["name"] = name
    scene["objects"] = [
        {"name": f"box_{i}", "shape": "box", "size": [0.08, 0.05, 0.09], "mass": 0.3, "color": color,
         "pose": {"position": [0.5, y, top + 0.045], "quaternion": [1, 0, 0, 0]}}
        for i, (y, color) in enumerate([(-0.0255, [0.8, 0.2, 0.2]), (0.0255, [0.2, 0.3, 0.8])])]
    return scene


def run(session, keys, scene, **fields):
    body = {"trial_id": scene["name"], "experiment": "test", "method": "m", "scene": scene, "referee_stop": True}
    return request(session, keys.trial, TRIAL_REQUEST, body | fields, TRIAL_RECORD, timeout=600)


def assert_valid_record(record, scene):
    assert record["termination"] in TERMINATIONS and record["termination"] != "aborted", record["reason"]
    assert record["n_objects"] == 2 and record["budget"] == 3 and 0 <= record["pushes"] <= 3
    assert len(record["after_push"]) == len(record["success_after_push"]) == record["pushes"]
    if record["pushes"]:
        assert record["success"] == record["success_after_push"][-1]
    assert record["initial_min_distance"] == pytest.approx(0.001, abs=0.002)
    assert set(record["final_poses"]) == {o["name"] for o in scene["objects"]}
    assert STAGES - {"execution", "render", "planning"} <= set(record["time"])
    json.dumps(record, allow_nan=False)   # a results.jsonl line as it is


def test_a_trial_on_two_objects_ends_in_a_valid_record(session, keys):
    scene = two_boxes()
    record = run(session, keys, scene)
    assert_valid_record(record, scene)
    assert record["ranker"]["implementation"] == "baseline" and record["stopping_rule"] == "referee"
    assert record["pushes"] >= 1   # the boxes start 1 mm apart
    push = record["after_push"][0]
    assert push["arm"] in ("left", "right") and 0.5 <= push["score"] <= 1.0 and not push["table_contacts"]


def test_bad_trial_requests_are_refused_and_the_orchestrator_goes_on(session, keys):
    broken = two_boxes("test/broken")
    broken["objects"][0]["shape"] = "sphere"
    with pytest.raises(RequestError, match="refused.*shape"):
        run(session, keys, broken)
    with pytest.raises(RequestError, match="refused"):
        request(session, keys.trial, ACK, {"ok": True}, TRIAL_RECORD, timeout=30)   # not a trial request
    record = run(session, keys, two_boxes("test/after_bad"), max_pushes=1)
    assert record["termination"] in ("success", "budget") and record["pushes"] <= 1


def test_the_stack_ranker_passes_the_conformance_checks(session, keys):
    checks = check_ranker(session, keys)
    assert all(c.ok for c in checks), report(checks)


def test_an_outside_ranker_takes_the_place_of_the_stack_one(tmp_path):
    from shared.session import open_session
    from singulate.launcher import Stack, StackOptions

    options = StackOptions(namespace="outside", router_port=0, rerun=False, skip=("ranker",), run_dir=tmp_path)
    with Stack(options) as stack:
        stack.wait_ready(timeout=180)
        keys = stack.session_config.keys
        with open_session(stack.session_config) as session:
            # no ranker yet: the orchestrator waits for one, and the trial runs once it is up
            waiting: dict = {}
            scene = two_boxes("test/waits_for_ranker")
            trial = threading.Thread(target=lambda: waiting.update(record=run(session, keys, scene)))
            trial.start()
            time.sleep(3.0)
            assert trial.is_alive(), f"the trial did not wait for the ranker: {waiting}"
            outside = subprocess.Popen([sys.executable, str(ROOT / "examples/outside_ranker.py"),
                                        "--connect", stack.session_config.connect[0], "--namespace", "outside"],
                                       env=os.environ | {"PYTHONPATH": ""}, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, text=True)
            try:
                trial.join(timeout=300)
                assert "record" in waiting, outside.stdout.read() if outside.poll() is not None else "no record"
                assert_valid_record(waiting["record"], scene)
                assert waiting["record"]["ranker"]["implementation"] == "outside-example"
                assert waiting["record"]["reruns"] == []
                checks = check_ranker(session, keys)
                assert all(c.ok for c in checks), report(checks)
            finally:
                outside.terminate()
                outside.wait(timeout=10)


def _entities_on_trial_time(recording: Path) -> dict[str, bool]:
    """Entity path -> whether any of its chunks is indexed by the ``trial_time`` timeline."""
    listing = subprocess.run([str(ROOT / ".venv" / "bin" / "rerun"), "rrd", "print", "-vvv", str(recording)],
                             capture_output=True, text=True, timeout=300).stdout
    found: dict[str, bool] = {}
    for block in listing.split("Chunk(")[1:]:
        marker = block.find("* entity_path: ")
        if marker < 0:
            continue
        path = block[marker + len("* entity_path: "):].split()[0]
        found[path] = found.get(path, False) or "index_name: trial_time" in block
    return found


def test_singulate_trial_records_every_service_on_trial_time(tmp_path):
    scene_file = tmp_path / "two_boxes.json"
    scene_file.write_text(json.dumps(two_boxes()))
    out = tmp_path / "run"
    done = subprocess.run([str(ROOT / ".venv" / "bin" / "singulate"), "trial", "--scene", str(scene_file),
                           "--ranker", "baseline", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "test/two_boxes: " in done.stdout and "rerun " in done.stdout and "recording.rrd" in done.stdout
    (record,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert_valid_record(record, two_boxes())
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["ranker"]["implementation"] == "baseline" and manifest["config"]["ranker"] == "baseline"
    in_use = manifest["settings"]   # what each service of the stack said it runs with, on NS/config/ROLE
    assert {"simrobot", "perception", "ranker", "planner", "orchestrator"} <= set(in_use)
    assert in_use["ranker"]["settings"]["impl"] == "baseline" and in_use["planner"]["settings"]["max_attempts"] == 20
    assert in_use["simrobot"]["settings"]["width"] == 960
    assert in_use["orchestrator"]["implementation"] == "paper-protocol"
    entities = _entities_on_trial_time(out / "recording.rrd")
    for wanted in ("/simrobot/world/camera/rgb", "/simrobot/world/camera/depth", "/perception/image/segments",
                   "/ranker/image/scores", "/planner/world/tool_path", "/orchestrator/min_distance",
                   "/orchestrator/world/chosen_push", "/simrobot/world/table", "/simrobot/world/robot/base_link",
                   "/orchestrator/image/why/chosen", "/orchestrator/image/why/top", "/orchestrator/image/why/scores",
                   "/orchestrator/min_distance/threshold"):
        assert entities.get(wanted), f"{wanted} is not on trial_time: {sorted(entities)}"
    assert any(path.startswith("/simrobot/world/objects/") for path in entities)
    assert any(path.startswith("/view/") for path in entities)   # the blueprint


def test_singulate_bench_short_run_writes_the_run_directory_and_resumes(tmp_path):
    out = tmp_path / "bench"
    argv = [str(ROOT / ".venv" / "bin" / "singulate"), "bench", "--experiment", "1", "--ranker", "random",
            "--trials", "1", "--no-recording", "--out", str(out)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    (record,) = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert record["trial_id"] == "exp1/000" and record["termination"] != "aborted" and record["method"] == "random"
    assert record["budget"] == 6 and record["ranker"]["implementation"] == "random"
    assert "| exp1 | 4 | random | " in (out / "table.md").read_text() and "| exp1 | 4 | random | " in done.stdout
    assert (out / "success_vs_pushes.png").stat().st_size > 1000
    again = subprocess.run(argv, capture_output=True, text=True, timeout=900)   # all done: nothing runs
    assert again.returncode == 0 and "1 trials done, 0 to run" in again.stdout
    assert len((out / "results.jsonl").read_text().splitlines()) == 1
    assert len(json.loads((out / "manifest.json").read_text())["sessions"]) == 2
