"""The Push-CNN's loop end to end: ``singulate collect`` through a real stack on a generated
training scene, resumed; ``singulate train`` for one epoch on what it stored; the ``cnn`` ranker
with those weights passes the ranker conformance checks over Zenoh."""

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from shared.push_cnn.network import load_network
from singulate.bench import ranker_env
from singulate.conformance import check_ranker, report

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
SINGULATE = str(ROOT / ".venv" / "bin" / "singulate")
SEED = 126   # its first scenes have 4, 4 and 3 objects, all in the training split


def collect(out: Path, n: int) -> subprocess.CompletedProcess:
    argv = [SINGULATE, "collect", "--policy", "random", "--interactions", str(n), "--seed", str(SEED),
            "--out", str(out), "--namespace", "e2ecollect"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=900)


def lines(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "interactions.jsonl").read_text().splitlines()]


def test_collect_resume_train_and_rank(tmp_path):
    data = tmp_path / "data"
    done = collect(data, 2)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    first = lines(data)
    assert len(first) >= 2 and [line["index"] for line in first] == list(range(len(first)))
    for line in first:
        assert isinstance(line["label"], bool) and line["policy"] == "random" and line["split"] == "train"
        assert line["trial_id"].startswith(f"train-{SEED}/") and set(line["criteria"]) == {
            "singulated", "one_object_moved", "near_centre", "not_already_singulated"} or line["object"] is None
        with np.load(data / line["input"]["file"]) as npz:
            assert npz["inputs"].shape[1:] == (64, 64) and npz["inputs"].dtype == np.uint8
            assert line["input"]["row"] < len(npz["inputs"])
    scene = json.loads((data / "scenes" / "00000.json").read_text())
    assert scene["object_family"] == "train" and scene["name"] == f"train-{SEED}/00000"
    collection = json.loads((data / "collection.json").read_text())
    assert collection["sittings"][0]["interactions_per_minute"] > 0

    again = collect(data, len(first))                  # nothing left: no stack starts
    assert again.returncode == 0 and "nothing to collect" in again.stdout
    more = collect(data, len(first) + 1)               # continues with the next scene
    assert more.returncode == 0, more.stderr[-3000:]
    extended = lines(data)
    assert extended[:len(first)] == first and extended[-1]["scene_index"] > first[-1]["scene_index"]
    assert [line["index"] for line in extended] == list(range(len(extended)))

    weights = tmp_path / "w.pt"
    trained = subprocess.run([SINGULATE, "train", "--data", str(data), "--out", str(weights), "--epochs", "1"],
                             capture_output=True, text=True, timeout=300)
    assert trained.returncode == 0, trained.stderr[-3000:]
    net, digest, manifest = load_network(str(weights))
    assert manifest["dataset"]["interactions"] == sum(line["executed"] for line in extended)
    assert weights.with_suffix(".curves.png").stat().st_size > 1000

    from shared.session import open_session
    from singulate.launcher import Stack, StackOptions

    options = StackOptions(namespace="e2ecnn", router_port=0, rerun=False, only=("ranker",), run_dir=tmp_path,
                           extra_env=ranker_env("cnn", str(weights)))
    with Stack(options) as stack:
        stack.wait_ready(timeout=120)
        with open_session(stack.session_config) as session:
            checks = check_ranker(session, stack.session_config.keys)
            assert all(c.ok for c in checks), report(checks)
