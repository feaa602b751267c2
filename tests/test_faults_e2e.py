"""Faults end to end: services, the orchestrator, the router and the Rerun sink killed in the
middle of trials; the stack restarts each, the trials run again, and every trial id ends with
exactly one final record. A tool killed with SIGKILL leaves no process of its stack behind."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from zenoh_helpers import processes_of

from shared.messages import PROGRESS
from shared.scene import load_scene
from shared.session import open_session
from singulate import runs
from singulate.bench import ROLES, BenchOptions, run_trials
from singulate.compose import REPO_ROOT
from singulate.launcher import Stack, StackOptions, free_port, rerun_executable

pytestmark = pytest.mark.e2e

# the child killed as soon as each trial's first reset is reported ("" : none): before its first plan
# is asked for (a two-box trial can end after one push in under a second, before a later kill lands)
# (the sink first, so the trials after it show that simrobot, never restarted, logs to the new sink)
KILLS = {"faults/0": "rerun", "faults/1": "planner", "faults/2": "orchestrator", "faults/3": "router",
         "faults/4": ""}


def _scenes(tmp_path: Path) -> list[Path]:
    """Two boxes side by side (a budget of 3 pushes), once per trial id."""
    base = load_scene(REPO_ROOT / "scenes/exp1/000.json")
    top = base["table"]["height"]
    paths = []
    for name in KILLS:
        scene = dict(base, name=name, objects=[
            {"name": f"box_{i}", "shape": "box", "size": [0.08, 0.05, 0.09], "mass": 0.3, "color": [0.8, 0.2, 0.2],
             "pose": {"position": [0.5, y, top + 0.045], "quaternion": [1, 0, 0, 0]}}
            for i, y in enumerate((-0.0255, 0.0255))])
        paths.append(tmp_path / f"{name.replace('/', '_')}.json")
        paths[-1].write_text(json.dumps(scene))
    return paths


def test_killed_parts_are_restarted_and_every_trial_ends_once(tmp_path):
    run_dir = tmp_path / "run"
    options = StackOptions(namespace="faults", router_port=0, rerun=True, rerun_port=0, only=ROLES, run_dir=run_dir)
    kills: dict[str, float] = {}
    with Stack(options) as stack:
        stack.wait_ready(timeout=180)

        def on_progress(sample) -> None:
            event = PROGRESS.decode(sample.payload.to_bytes())
            child = KILLS.get(event["trial_id"])
            if event["event"] == "reset" and child and event["trial_id"] not in kills:
                kills[event["trial_id"]] = 0.0
                threading.Timer(0.0, lambda: kills.__setitem__(event["trial_id"], stack.kill(child))).start()

        with open_session(stack.session_config) as session:
            sub = session.declare_subscriber(stack.session_config.keys.progress, on_progress)
            bench = BenchOptions(experiment=None, scenes=_scenes(tmp_path), ranker="baseline", out=run_dir)
            finals = run_trials(session, stack.session_config, bench, run_dir)
            sub.undeclare()
        restarts = stack.restarts()
    records = runs.ResultsLog(run_dir / runs.RESULTS).records()
    aborted = runs.ResultsLog(run_dir / runs.ABORTED).records()
    assert Counter(r["trial_id"] for r in records) == Counter(list(KILLS)), "one final record per trial id"
    assert all(r["termination"] != "aborted" for r in records) and len(finals) == len(KILLS)
    assert set(restarts) == {"planner", "orchestrator", "router", "rerun"}
    missing = {a["trial_id"]: a.get("missing") for a in aborted}
    assert missing.get("faults/1") == "planner"
    assert missing.get("faults/2") == "orchestrator"
    assert "faults/3" in missing                        # the router: every service went away at once
    assert "faults/0" not in missing and "faults/4" not in missing   # the sink: only visualisation lost
    for a in aborted:
        if a["trial_id"] in ("faults/1", "faults/2"):
            assert 0 <= a["lost_at"] - kills[a["trial_id"]] < 1.0, "detected within a second"
    final = {r["trial_id"]: r for r in records}
    for trial_id in ("faults/1", "faults/2"):   # the orchestrator's rerun and the bench's alike
        ran_again = [(a["attempt"], a["missing"]) for a in aborted if a["trial_id"] == trial_id]
        assert [(r["attempt"], r["missing"]) for r in final[trial_id]["reruns"]] == ran_again
        assert final[trial_id]["attempt"] == len(ran_again) + 1
    assert (run_dir / "recording.rrd").stat().st_size > 10_000
    assert "/simrobot/world/camera/rgb" in _entity_paths(run_dir / "recording.restart1.rrd"), \
        "simrobot logs to the restarted sink"


def _entity_paths(recording: Path) -> str:
    """What ``rerun rrd stats`` says of a recording (its entity paths among it)."""
    stats = subprocess.run([rerun_executable(), "rrd", "stats", str(recording)], capture_output=True, text=True,
                           timeout=60)
    return stats.stdout + stats.stderr


def test_a_tool_killed_with_sigkill_leaves_no_process(tmp_path):
    namespace = f"sigkill{free_port()}"
    tool = subprocess.Popen([sys.executable, "-m", "singulate.cli", "up", "--namespace", namespace,
                             "--router-port", str(free_port()), "--rerun-port", str(free_port()),
                             "--run-dir", str(tmp_path / "run")],
                            cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(processes_of(namespace)) < 7:   # router, sink and the five services
        assert time.monotonic() < deadline and tool.poll() is None, "the stack did not come up"
        time.sleep(0.5)
    tool.send_signal(signal.SIGKILL)
    assert tool.wait(timeout=30) == -signal.SIGKILL
    deadline = time.monotonic() + 30
    while processes_of(namespace) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert processes_of(namespace) == []
