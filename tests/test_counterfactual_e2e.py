"""The privileged counterfactual path over Zenoh: simrobot's physics state of a frame restores
a copy exactly, an unknown frame is refused, and a dense collection labels every proposal."""

from __future__ import annotations

import json

import numpy as np
import pytest

from privileged.counterfactual import Counterfactual
from shared.client import RequestError, request
from shared.messages import GROUND_TRUTH, GROUND_TRUTH_REQUEST, PHYSICS_STATE, PHYSICS_STATE_REQUEST
from shared.push_cnn.dense import load_dense_data, manifest
from shared.scene import SCENES_ROOT, load_scene
from singulate.client import reset_and_perceive
from singulate.collect import CollectOptions, collect

pytestmark = pytest.mark.e2e


def test_a_frames_physics_restores_a_copy_where_ground_truth_has_the_objects(stack, session, keys):
    scene = load_scene(SCENES_ROOT / "exp1" / "001.json")
    frame, _ = reset_and_perceive(session, keys, scene)
    state = request(session, keys.ground_truth_state, PHYSICS_STATE_REQUEST, {"frame_id": frame["frame_id"]},
                    PHYSICS_STATE, timeout=30)
    truth = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH, timeout=30)
    assert state["frame_id"] == frame["frame_id"] and state["labels"].shape == frame["depth"].shape
    restored = Counterfactual(state["scene"]).restore(state["physx"].tobytes())
    for mine, theirs in zip(restored, truth["objects"]):
        assert mine["name"] == theirs["name"]
        assert np.allclose(mine["position"], theirs["position"], atol=1e-6)
    with pytest.raises(RequestError, match="no physics state kept"):
        request(session, keys.ground_truth_state, PHYSICS_STATE_REQUEST, {"frame_id": "never.rendered.000001"},
                PHYSICS_STATE, timeout=30)


@pytest.fixture(scope="module")
def random_stack(tmp_path_factory):
    """A stack whose ranker is the random policy's (the shared one runs the baseline)."""
    from singulate.launcher import Stack, StackOptions

    options = StackOptions(namespace="dense", router_port=0, rerun=False, run_dir=tmp_path_factory.mktemp("dense"),
                           only=("simrobot", "perception", "ranker", "planner"),
                           extra_env={"SINGULATE_RANKER": "random"})
    with Stack(options) as running:
        running.wait_ready(timeout=180)
        yield running


def test_a_collection_refuses_a_running_stack_whose_ranker_is_not_its_policy(stack, tmp_path):
    options = CollectOptions(policy="random", interactions=1, out=tmp_path / "no", dense=True, max_pushes=1)
    with pytest.raises(ValueError, match="ranker 'baseline' \\(not 'random'\\)"):
        collect(stack.session_config, options)


def test_a_dense_collection_labels_every_proposal_of_its_frames(random_stack, tmp_path):
    stack = random_stack
    out = tmp_path / "dense"
    options = CollectOptions(policy="random", interactions=1, out=out, dense=True, max_pushes=1, workers=1)
    figures = collect(stack.session_config, options)
    assert figures["collected"] == 1
    line = json.loads((out / "interactions.jsonl").read_text().splitlines()[0])
    frames = np.load(out / "frames" / "00000.npz")
    n = int(frames["proposal_offsets"][1])
    assert line["dense"]["proposals"] == n == len(frames["proposal_label"]) == len(frames["proposal_failed"])
    assert line["dense"]["positives"] == int(frames["proposal_label"].sum())
    assert bool(frames["proposal_label"][line["proposal"]["index"]]) == line["counterfactual_label"]
    failed = frames["proposal_failed"]
    assert ((frames["proposal_label"] == 1) == (failed == 0)).all()   # positive exactly when nothing failed
    document = json.loads((out / "collection.json").read_text())
    assert document["dense"] is True and document["positive_threshold"] == 0.5
    document = manifest([out])
    assert document["counts"]["proposals"] == n and document["counts"]["scenes"] == 1
    data = load_dense_data([out])
    assert data.inputs.shape == (n, 64, 64) and data.labels.sum() == frames["proposal_label"].sum()
    assert data.digest == document["sha256"] and sum(line["executed"] for line in data.lines) == 1
    again = tmp_path / "again"       # the same seed again, labelled by two workers while it goes on: the same hash
    collect(stack.session_config, CollectOptions(policy="random", interactions=1, out=again, dense=True, max_pushes=1,
                                                 workers=2))
    assert manifest([again])["sha256"] == document["sha256"]
    from singulate.cli import main  # the command line's way to the held-out figures
    assert main(["dataset", "validate", str(out), "--weights", "dense-f1", "--out", str(tmp_path / "v.json")]) == 0
    figures = json.loads((tmp_path / "v.json").read_text())["weights"]["dense-f1"]
    assert figures["stop"]["current"] == 0.0971 and "by_frame" in figures["stop"]


def test_the_oracle_passes_the_ranker_checks_and_says_it_is_privileged(stack, session):
    """On a namespace of its own (no simrobot there: every frame is one it cannot know, scored 0)."""
    import subprocess
    import sys
    import time

    from shared.keys import Keys
    from shared.liveliness import implementations_alive
    from singulate.conformance import check_role, report

    keys = Keys("oracle-conformance")
    oracle = subprocess.Popen([sys.executable, "-m", "privileged.oracle", "--workers", "1", "--connect",
                               stack.session_config.connect[0], "--namespace", keys.namespace],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while ("ranker", "oracle-privileged-ground-truth") not in implementations_alive(session, keys):
            assert time.monotonic() < deadline and oracle.poll() is None, "the oracle never came up"
            time.sleep(0.5)
        checks = check_role("ranker", session, keys)
        assert all(c.ok for c in checks), report(checks)
    finally:
        oracle.terminate()
        oracle.wait(timeout=20)


def test_the_planners_verdict_on_each_proposal_alone(stack, session, keys):
    from singulate.collect import VERDICTS, DenseLabels

    scene = load_scene(SCENES_ROOT / "exp1" / "002.json")
    _, seen = reset_and_perceive(session, keys, scene)
    verdicts = DenseLabels(session, keys, scene, labels=None, verdicts=True).planner_verdicts(seen)
    assert len(verdicts) == len(seen["proposals"]["length"]) and (verdicts < len(VERDICTS)).all()
    assert (verdicts == VERDICTS.index("plan")).any(), "some proposal of a 4-object pile has a plan"


def test_a_dense_collection_stores_the_look_ahead_oracles_values(random_stack, tmp_path):
    """With --lookahead, each frame's top proposals get the look-ahead oracle's score, the rest NaN."""
    from privileged.lookahead import LookaheadSettings

    out = tmp_path / "lookahead"
    options = CollectOptions(policy="random", interactions=1, out=out, dense=True, max_pushes=1, workers=2,
                             lookahead=True)
    collect(random_stack.session_config, options)
    frames = np.load(out / "frames" / "00000.npz")
    value, ahead = frames["proposal_value"], frames["proposal_lookahead"]
    looked = ~np.isnan(ahead)
    assert 1 <= looked.sum() <= LookaheadSettings().k and len(ahead) == len(frames["proposal_label"])
    assert ((ahead[looked] >= value[looked]) & (ahead[looked] <= 1.0)).all()
    assert (value >= 0).all() and (value <= 1).all() and frames["proposal_blocked"].dtype == np.uint8
    assert json.loads((out / "collection.json").read_text())["lookahead"] == {"k": 6, "discount": 0.9}
