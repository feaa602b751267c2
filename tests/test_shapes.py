"""Procedural convex objects (shared/shapes.py): seeded, valid scene objects, convex, of the
sizes and masses the docs state, many families per mode, and the two modes disjoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from shared.meshes import MESHES
from shared.scene import object_extent, validate_scene
from shared.shapes import HEIGHT, MASS, MESH_FAMILIES, MODES, NATIVE, draw_convex


def _draws(mode: str, n: int = 150, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [draw_convex(mode, k, rng) for k in range(n)]


def _vertices(obj: dict) -> np.ndarray:
    return np.array([[float(v) for v in line.split()[1:]] for line in obj["mesh_obj"].splitlines()
                     if line.startswith("v ")])


@pytest.mark.parametrize("mode", MODES)
def test_draws_are_seeded_and_cover_every_family_of_their_mode(mode):
    first, again = _draws(mode), _draws(mode)
    assert json.dumps(first) == json.dumps(again) and json.dumps(first) != json.dumps(_draws(mode, seed=1))
    kinds = {o["name"].removeprefix(mode.replace("-", "_") + "_").rsplit("_", 1)[0] for o in first}
    assert kinds == set(NATIVE[mode]) | set(MESH_FAMILIES[mode])


@pytest.mark.parametrize("mode", MODES)
def test_every_draw_is_a_valid_convex_object_of_the_stated_size_mass_and_friction(mode):
    objects = _draws(mode)
    scene = {"format": "singulate.scene", "version": "1.1", "name": "t/000", "table": {
        "size": [0.8, 1.2], "height": 0.72, "pose": {"position": [0.68, 0, 0], "quaternion": [1, 0, 0, 0]}},
        "objects": [{**o, "pose": {"position": [0.5, 0, 0.8], "quaternion": [1, 0, 0, 0]}} for o in objects]}
    validate_scene(scene, "draws", poses=False)
    for obj in objects:
        (narrow, wide), tall = sorted(object_extent(obj)[:2]), object_extent(obj)[2]
        assert 0.034 <= narrow and wide <= 0.201 and 0.0249 <= tall <= HEIGHT[1] + 1e-3, obj["name"]
        assert MASS[0] <= obj["mass"] <= MASS[1] and 0.3 <= obj["friction"] <= 0.9
        if obj["shape"] == "mesh":
            vertices = _vertices(obj)
            assert len(ConvexHull(vertices).vertices) == len(vertices), f"{obj['name']} is not its own hull"


def test_the_validation_mode_shares_no_family_with_training_nor_with_the_shipped_meshes():
    train, val = MESH_FAMILIES["convex"], MESH_FAMILIES["convex-val"]
    assert not set(train) & set(val) and not set(NATIVE["convex"]) & set(NATIVE["convex-val"])
    held_out = {name.split("_", 1)[1] for name in MESHES if not name.startswith("train_")}   # hex_box, dome, ...
    assert not (set(train) | set(val)) & held_out


def test_a_convex_pile_of_ten_is_generated_settled_and_self_contained(tmp_path):
    from singulate.cli import main

    out = ["--out", str(tmp_path), "--count", "1", "--seed", "5"]
    assert main(["scenes", "generate", "--set", "c10", "--objects", "10", "--family", "convex", *out]) == 0
    assert main(["scenes", "generate", "--set", "v2", "--objects", "2", "--family", "convex-val", *out]) == 0
    for name, n in (("c10", 10), ("v2", 2)):
        scene = json.loads((tmp_path / name / "000.json").read_text())
        assert len(scene["objects"]) == n and scene["version"] == "1.1"
        assert all("mesh_obj" in o for o in scene["objects"] if o["shape"] == "mesh")
    assert main(["scenes", "validate", str(tmp_path / "c10" / "000.json"), str(tmp_path / "v2" / "000.json")]) == 0


def test_a_collection_holds_every_convex_val_scene_out_and_draws_piles_of_2_to_10():
    from singulate.collect import scene_for, split_of

    assert all(split_of(f"convex-val-{seed}/{i:05d}") == "val" for seed in range(3) for i in range(50))
    assert {split_of(f"convex-0/{i:05d}") for i in range(50)} == {"train", "val"}
    sizes = {int(np.random.default_rng([0, i]).integers(2, 11)) for i in range(200)}
    assert sizes == set(range(2, 11))   # the draw scene_for makes for a convex family
    scene = scene_for(3, 0, "convex")
    assert scene["name"] == "convex-0/00003" and scene["object_family"] == "convex"
    assert len(scene["objects"]) == int(np.random.default_rng([0, 3]).integers(2, 11))
