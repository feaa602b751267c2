import json

import numpy as np
import pytest

from services.simrobot.scenegen import check_clutter, touch_distance
from shared.geometry import min_distance
from shared.scene import SCENES_ROOT, SceneError, load_scene, validate_scene

SETS = {"exp1": (25, 4), "exp2": (10, 6), "exp3": (20, 6), "exp4": (10, 8)}


@pytest.mark.parametrize("name", sorted(SETS))
def test_shipped_sets_are_complete_and_valid(name):
    count, n_objects = SETS[name]
    files = sorted((SCENES_ROOT / name).glob("*.json"))
    assert [f.stem for f in files] == [f"{i:03d}" for i in range(count)]
    for f in files:
        scene = load_scene(f)
        assert len(scene["objects"]) == n_objects
        assert scene["object_family"].startswith("test")
    if name == "exp3":
        sizes = {tuple(o["size"]) for f in files for o in load_scene(f)["objects"]}
        assert len(sizes) == 1  # identical sponges


@pytest.mark.parametrize("path", ["exp1/000.json", "exp2/003.json", "exp4/009.json"])
def test_shipped_scenes_start_cluttered(path):
    assert check_clutter(load_scene(SCENES_ROOT / path), want_stacked=False) is None


def test_scenes_never_use_training_objects():
    for f in SCENES_ROOT.glob("exp*/*.json"):
        assert not any(o["name"].startswith(("train", "val_")) or "train_" in o.get("mesh", "")
                       or "val_" in o.get("mesh", "") for o in load_scene(f)["objects"])


def test_the_shapes_held_out_family_is_all_held_out_and_shares_no_mesh():
    import numpy as np

    from services.simrobot.scenegen import TEST_OBJECTS, TRAIN_MESHES, VAL_SHAPE_MESHES, draw_objects
    from singulate.collect import split_of

    objects = draw_objects("val-shapes", 40, np.random.default_rng(0))
    assert {o["mesh"] for o in objects} == set(VAL_SHAPE_MESHES)   # every shape drawn, none other
    assert not set(VAL_SHAPE_MESHES) & (set(TRAIN_MESHES) | {o.get("mesh") for o in TEST_OBJECTS})
    assert all(split_of(f"val-shapes-{seed}/{i:05d}") == "val" for seed in range(3) for i in range(50))
    assert {split_of(f"train-0/{i:05d}") for i in range(50)} == {"train", "val"}


def _good():
    return json.loads((SCENES_ROOT / "exp1" / "000.json").read_text())


@pytest.mark.parametrize("mutate, needle", [
    (lambda s: s.update(format="other"), "format is 'other'"),
    (lambda s: s.update(version="2.0"), "version 2.0 is not supported"),
    (lambda s: s["table"].update(height=-1), "table.height"),
    (lambda s: s["objects"][0].update(shape="torus"), "objects[0] (book_0).shape"),
    (lambda s: s["objects"][1].update(mass="heavy"), "objects[1] (jar_1).mass"),
    (lambda s: s["objects"][0]["pose"].update(quaternion=[1, 1, 0, 0]), "unit quaternion"),
    (lambda s: s["objects"][0]["pose"].update(position=[0, float("nan"), 0]), "finite numbers"),
    (lambda s: s["objects"][2].update(name=s["objects"][0]["name"]), "appears twice"),
    (lambda s: s["objects"].append({**s["objects"][0], "name": "m", "shape": "mesh", "mesh": "meshes/nope.obj"}),
     "does not exist"),
    (lambda s: s.update(objects=[]), "non-empty list"),
    (lambda s: s["objects"][1].pop("mass"), "objects[1] (jar_1).mass: missing"),
    (lambda s: s["objects"][0]["pose"]["position"].__setitem__(2, s["objects"][0]["pose"]["position"][2] + 1.0),
     "objects[0] (book_0).pose.position: nothing holds it up"),
    (lambda s: s["objects"][1].update(pose=json.loads(json.dumps(s["objects"][0]["pose"]))), "overlap by"),
    (lambda s: s["objects"][0]["pose"]["position"].__setitem__(0, 5.0), "is off the table top"),
])
def test_bad_scenes_get_a_clear_error(mutate, needle):
    scene = _good()
    mutate(scene)
    with pytest.raises(SceneError) as info:
        validate_scene(scene, "my.json")
    assert needle in str(info.value) and "my.json" in str(info.value)


def test_unreadable_scene_files_are_named(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SceneError, match="bad.json: not JSON"):
        load_scene(bad)


def test_generation_is_seeded_and_gives_a_cluttered_start():
    from services.simrobot.scenegen import generate_scene

    a = generate_scene("t/000", 4, "train", seed=11)
    b = generate_scene("t/000", 4, "train", seed=11)
    assert a == b
    assert check_clutter(a, want_stacked=False) is None
    assert all(o["name"].startswith("train_") for o in a["objects"])


def test_a_draw_that_settles_into_an_overlap_is_drawn_again():
    """Seed 10138 (``scenes generate --family convex --objects 5 --seed 1``, scene 138): its first
    cluttered draw settles with two objects 6 mm inside each other, which no scene file may hold;
    the generator draws again instead of failing to save."""
    from services.simrobot.scenegen import generate_scene

    scene = generate_scene("t/138", 5, "convex", seed=10138)
    validate_scene(scene, "t/138")


@pytest.mark.parametrize("name", ["test_hex_box", "test_wedge", "train_oct_box", "train_tri_prism", "train_pebble",
                                  "val_frustum", "val_parallelogram", "val_pentagon", "val_chamfered_box", "val_dome"])
def test_shipped_meshes_are_the_generators_and_wind_outward(name):
    """The renderer culls back faces: a mesh wound inward is drawn inside out (the wedge was: its
    near faces missing, its far ones seen from inside), and perception pushed at what it saw."""
    import numpy as np

    from shared.meshes import MESHES, read_obj

    make, args = MESHES[name]
    vertices, faces = make(*args)
    shipped_v, shipped_f = read_obj(SCENES_ROOT / "meshes" / f"{name}.obj")
    assert np.allclose(shipped_v, vertices, atol=1e-6) and (shipped_f == faces).all()
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6 > 0  # signed volume


def test_the_touch_distance_is_exact_within_its_bound_and_above_it_beyond():
    rng = np.random.default_rng(0)
    for k in range(200):
        a = rng.random((300, 3)) * 0.05
        b = rng.random((200, 3)) * 0.05 + np.array([rng.uniform(0.0, 0.07), rng.uniform(-0.01, 0.01), 0.0])
        exact, fast = min_distance(a, b), touch_distance(a, b, 0.005)
        if exact <= 0.005:
            assert fast == pytest.approx(exact, abs=1e-12), k
        else:
            assert fast > 0.005, k


def test_the_experiment_registry_describes_the_shipped_sets():
    from shared.experiments import EXPERIMENTS
    from singulate.bench import experiment_scenes

    for number, e in EXPERIMENTS.items():
        files = experiment_scenes(number)
        assert len(files) == e.scenes and all(f.parent.name == e.name for f in files)
        assert all(len(load_scene(f)["objects"]) == e.objects for f in files)


def test_scenes_generate_follows_an_experiments_recipe(tmp_path):
    from singulate.cli import main

    assert main(["scenes", "generate", "--experiment", "2", "--count", "1", "--out", str(tmp_path)]) == 0
    (made,) = sorted((tmp_path / "exp2").glob("*.json"))
    assert len(load_scene(made)["objects"]) == 6
    assert main(["scenes", "generate", "--count", "1", "--out", str(tmp_path)]) == 2   # no set, no objects


def test_stacks_and_touching_piles_pass_the_arrangement_check():
    from shared.arrangement import PENETRATION_TOLERANCE, penetration

    for path in sorted(SCENES_ROOT.glob("*/*.json")):   # settled, stacked, touching: every shipped scene
        load_scene(path)
    cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float) * 0.1
    assert penetration(cube, cube + [0.1, 0.0, 0.0]) == pytest.approx(0.0, abs=1e-12)   # touching
    assert penetration(cube, cube + [0.097, 0.0, 0.0]) == pytest.approx(0.003) and 0.003 < PENETRATION_TOLERANCE
    assert penetration(cube, cube + [0.05, 0.05, 0.0]) == pytest.approx(0.05)
