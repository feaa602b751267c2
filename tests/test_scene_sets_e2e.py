"""A scene set kept anywhere: ``bench --scenes`` on a folder outside ``scenes/`` whose meshes
sit beside its files, run through the stack with a perturbed start (seed 1)."""

from __future__ import annotations

import json

import pytest

from shared.client import request
from shared.messages import GROUND_TRUTH, GROUND_TRUTH_REQUEST
from shared.scene import SCENES_ROOT
from singulate.bench import BenchOptions, run_trials, scene_set

pytestmark = pytest.mark.e2e


def _own_set(root):
    """One 1.1 scene: a wedge (its mesh in parts/, beside the file) and a box, a hand apart."""
    base = json.loads((SCENES_ROOT / "exp1" / "001.json").read_text())
    top = base["table"]["height"]
    (root / "parts").mkdir(parents=True)
    (root / "parts" / "wedge.obj").write_text((SCENES_ROOT / "meshes" / "test_wedge.obj").read_text())
    wedge = next(o for o in base["objects"] if o["shape"] == "mesh")
    wedge = dict(wedge, mesh="parts/wedge.obj", pose={"position": [0.5, 0.06, wedge["pose"]["position"][2]],
                                                      "quaternion": [1, 0, 0, 0]})
    box = {"name": "box_1", "shape": "box", "size": [0.08, 0.05, 0.09], "mass": 0.3, "color": [0.8, 0.2, 0.2],
           "pose": {"position": [0.5, -0.03, top + 0.045], "quaternion": [1, 0, 0, 0]}}
    scene = dict(base, version="1.1", name="own/000", objects=[wedge, box])
    (root / "000.json").write_text(json.dumps(scene))


def test_a_set_outside_scenes_runs_with_its_own_meshes_and_name(stack, session, tmp_path):
    _own_set(tmp_path / "kitchen")
    name, files = scene_set(str(tmp_path / "kitchen"))
    assert name == "kitchen" and [f.name for f in files] == ["000.json"]
    run_dir = tmp_path / "run"
    options = BenchOptions(experiment=None, scenes=files, set_name=name, ranker="baseline", out=run_dir, seed=1)
    (record,) = run_trials(session, stack.session_config, options, run_dir)
    assert record["termination"] != "aborted", record["reason"]
    assert record["experiment"] == "kitchen" and record["seed"] == 1 and record["pushes"] >= 1
    truth = request(session, stack.session_config.keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH,
                    timeout=30)
    assert truth["scene"] == "own/000"
    assert [o.get("mesh") for o in truth["objects"]] == ["parts/wedge.obj", None]


def test_a_glob_names_its_folder_and_an_empty_one_is_refused(tmp_path):
    _own_set(tmp_path / "kitchen")
    assert scene_set(str(tmp_path / "kitchen" / "*.json"))[0] == "kitchen"
    with pytest.raises(ValueError, match="no scene files"):
        scene_set(str(tmp_path / "nothing" / "*.json"))
