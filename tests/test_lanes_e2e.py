"""Two lanes on one router (``up --lanes 2``) and one run spread over them (``bench --lanes
auto``): every trial once, its timeline step from its scene's index, a lane that loses its
orchestrator mid-trial gives the trial back to the other lane, and the manifest names both."""

from __future__ import annotations

import json
import threading

import pytest

from shared.session import open_session
from singulate.bench import BenchOptions, bench, experiment_scenes
from singulate.launcher import Stack, StackOptions

pytestmark = pytest.mark.e2e


def test_a_run_over_two_lanes_survives_one_losing_its_orchestrator(tmp_path):
    options = StackOptions(namespace="lanes", router_port=0, rerun=False, run_dir=tmp_path / "stack", lanes=2,
                           extra_env={"SINGULATE_RANKER": "baseline"})
    with Stack(options) as stack:
        stack.wait_ready(timeout=300)
        run = BenchOptions(experiment=1, scenes=experiment_scenes(1, 3), ranker="baseline", out=tmp_path / "run",
                           record=False, lanes="auto")
        ended: list = []
        started = threading.Event()   # lane 1 reset the robot for its first trial: it is inside it
        with open_session(stack.session_config) as session:
            sub = session.declare_subscriber("lanes-lane1/orchestrator/progress", lambda sample: started.set())
            thread = threading.Thread(target=lambda: ended.append(bench(stack.session_config, run)), daemon=True)
            thread.start()
            assert started.wait(300), "lane 1 never started a trial"
            stack.kill("orchestrator.lane1")
            sub.undeclare()
        thread.join(timeout=900)
        assert ended, "the run did not end"
    run_dir, records = ended[0]
    assert sorted(r["trial_id"] for r in records) == ["exp1/000", "exp1/001", "exp1/002"]
    assert all(r["termination"] != "aborted" for r in records), [r["reason"] for r in records]
    moved = [r for r in records if any(x.get("missing") == "orchestrator" for x in r["reruns"])]
    assert len(moved) == 1 and moved[0]["attempt"] == 2
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert set(manifest["lanes"]) == {"lanes-lane0", "lanes-lane1"} and manifest["config"]["lanes"] == "auto"
    assert {r["lane"] for r in records} <= {"lanes-lane0", "lanes-lane1"}


def test_a_collection_over_two_lanes_labelled_by_their_labellers_is_the_one_stack_collection(tmp_path):
    """Two scenes, one a lane, each lane's frames labelled by its own labeller: the data hash
    equal to the same collection on lane 0 alone, labelled in this process."""
    from dataclasses import replace

    from shared.push_cnn.dense import manifest
    from singulate.collect import CollectOptions, collect

    def options(out):
        return CollectOptions(policy="random", interactions=2, out=out, dense=True, max_pushes=1, workers=1,
                              lanes=out.name == "lanes")

    lanes = StackOptions(namespace="coll", router_port=0, rerun=False, run_dir=tmp_path / "stack", lanes=2,
                         labeller=True, extra_env={"SINGULATE_RANKER": "random", "SINGULATE_LABELLER_WORKERS": "1"})
    with Stack(lanes) as running:
        running.wait_ready(timeout=300)
        figures = collect(running.session_config, options(tmp_path / "lanes"))
        collect(replace(running.session_config, namespace="coll-lane0"), options(tmp_path / "one"))
    assert figures["collected"] == 2 and set(figures["lanes"]) == {"coll-lane0", "coll-lane1"}
    records = [json.loads(line) for line in (tmp_path / "lanes" / "trials.jsonl").read_text().splitlines()]
    assert [r["trial_id"] for r in records] == ["train-0/00000", "train-0/00001"]
    assert {r["lane"] for r in records} == {"coll-lane0", "coll-lane1"}
    assert manifest([tmp_path / "lanes"])["sha256"] == manifest([tmp_path / "one"])["sha256"]


def test_lanes_started_at_once_claim_distinct_indices_past_a_lane_in_use(stack):
    """``singulate lane`` (compose's replicas) claims the lowest index no lane holds: three at once
    beside a lane 0 already up get 1, 2 and 3."""
    from dataclasses import replace

    from singulate.lanes import claim_lane

    config = replace(stack.session_config, namespace="claimtest")
    with open_session(config) as busy:
        up = busy.liveliness().declare_token("claimtest-lane0/alive/simrobot/sapien")
        sessions = [open_session(config) for _ in range(3)]
        claims: dict[int, tuple] = {}
        threads = [threading.Thread(target=lambda k=k: claims.update({k: claim_lane(sessions[k], "claimtest", 0.5)}))
                   for k in range(3)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=60)
        assert sorted(index for index, _ in claims.values()) == [1, 2, 3]
        for session in sessions:
            session.close()
        up.undeclare()


def test_singulate_lane_joins_a_router_as_the_first_free_lane_and_stops_on_sigterm(stack):
    import signal
    import subprocess
    import sys
    import time

    from singulate.lanes import lanes_alive

    router = stack.session_config.connect[0]
    lane = subprocess.Popen([sys.executable, "-m", "singulate.cli", "lane", "--connect", router, "--namespace",
                             "lanecmd", "--ranker", "baseline"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    try:
        with open_session(stack.session_config) as session:
            deadline = time.monotonic() + 240
            while lanes_alive(session, "lanecmd") != ["lanecmd-lane0"]:
                assert time.monotonic() < deadline and lane.poll() is None, "the lane did not come up"
                time.sleep(1.0)
            lane.send_signal(signal.SIGTERM)
            assert lane.wait(timeout=60) == 0
            assert "lane lanecmd-lane0 stopped" in lane.stdout.read()
            deadline = time.monotonic() + 30
            while lanes_alive(session, "lanecmd") and time.monotonic() < deadline:
                time.sleep(0.5)
            assert lanes_alive(session, "lanecmd") == []
    finally:
        if lane.poll() is None:
            lane.kill()
