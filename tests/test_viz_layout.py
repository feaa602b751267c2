"""The Rerun layout a researcher reads (issue 19): one trial_time clock with a slot per phase, the
"why this push" layer's entities, segment label 0 transparent, and the blueprint per ranker."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from services.orchestrator.viz import TOP, TrialViz, ranks
from services.perception.viz import segment_classes
from shared.viz import BLOCK_S, EXECUTE_S, PHASES, blueprint, trial_time

rr = pytest.importorskip("rerun")


class FakeViz:
    """Records (time, entity, archetype) as a Viz would log them."""

    enabled = True
    connections = 1

    def __init__(self) -> None:
        self.logged: list[tuple[float, str, Any]] = []
        self.now = 0.0
        self.rec = SimpleNamespace(send_blueprint=lambda bp: self.logged.append((self.now, "blueprint", bp)))

    def at(self, context: dict | None, phase: str, within: float = 0.0) -> bool:
        self.now = trial_time(int((context or {}).get("step") or 0), phase, within)
        return True

    def log(self, entity: str, archetype: Any, static: bool = False) -> None:
        self.logged.append((self.now, entity, archetype))

    def entities(self) -> list[str]:
        return [entity for _, entity, _ in self.logged]


def _views(part: Any) -> list[Any]:
    if hasattr(part, "root_container"):
        return _views(part.root_container)
    if hasattr(part, "kind"):   # a container
        return [v for child in part.contents for v in _views(child)]
    return [part]


def _labels(archetype: Any) -> list[str]:
    return [str(x) for x in archetype.labels.as_arrow_array().to_pylist()]


def test_trial_time_has_a_slot_per_phase_in_order_and_blocks_never_overlap():
    order = ["execute", "perceive", "check", "rank", "plan"]
    times = [trial_time(5, phase) for phase in order]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert trial_time(5, "execute", 12.5) == trial_time(5, "execute") + 12.5
    assert trial_time(5, "execute", 1e6) < trial_time(5, "perceive")       # a long motion stays in its slot
    assert trial_time(5, "plan") < trial_time(6, "execute") == 6 * BLOCK_S
    assert trial_time(1000, "execute") > trial_time(999, "plan")            # the next trial starts after
    assert PHASES["perceive"] == EXECUTE_S
    with pytest.raises(ValueError, match="unknown phase"):
        trial_time(0, "dance")


def test_the_blueprint_shows_cnn_inputs_only_for_a_ranker_that_logs_them():
    def origins(bp: Any) -> list[str]:
        return [str(v.origin) for v in _views(bp)]

    for ranker in (None, "baseline", "random", "outside-example"):
        assert not any("/ranker/inputs" in o for o in origins(blueprint(ranker))), ranker
    assert sum("/ranker/inputs/top" in o for o in origins(blueprint("cnn"))) == 4
    bp = blueprint("baseline")
    logs = [v for v in _views(bp) if type(v).__name__ == "TextLogView"]
    assert len(logs) == 1 and bp.time_panel is not None


def test_the_stacks_ranker_picks_the_first_blueprint_so_a_recording_holds_one(monkeypatch):
    monkeypatch.setenv("SINGULATE_RANKER", "cnn")
    fake = FakeViz()
    trial = TrialViz(fake)
    assert trial.ranker == "cnn"
    trial.ranked_by("cnn")
    assert fake.entities().count("blueprint") == 0


def test_a_new_ranker_gets_its_blueprint_once(monkeypatch):
    monkeypatch.delenv("SINGULATE_RANKER", raising=False)
    fake = FakeViz()
    trial = TrialViz(fake)
    trial.ranked_by("baseline")
    trial.ranked_by("baseline")
    assert fake.entities().count("blueprint") == 0   # the one sent on connect already fits
    trial.ranked_by("cnn")
    trial.ranked_by("cnn")
    assert fake.entities().count("blueprint") == 1


def test_segment_label_zero_is_transparent():
    classes = segment_classes()
    assert classes[0][0] == 0 and classes[0][2][3] == 0
    assert all(rgba[3] == 255 for _, _, rgba in classes[1:])


def test_ranks_follow_the_planners_order():
    assert ranks(np.array([0.2, 0.9, 0.9, 0.5])).tolist() == [4, 1, 2, 3]


def _observation(step: int, m: int = 8) -> Any:
    rng = np.random.default_rng(0)
    proposals = {"pixel": rng.uniform(0, 500, (m, 2)), "angle": rng.uniform(-3, 3, m),
                 "start": rng.uniform(-1, 1, (m, 3)), "direction": np.tile([1.0, 0.0, 0.0], (m, 1)),
                 "length": np.full(m, 0.1), "segment": np.arange(m)}
    return SimpleNamespace(frame={"frame_id": f"f{step}", "context": {"trial_id": "t", "push": step, "step": step}},
                           proposals={"frame_id": f"f{step}", "proposals": proposals})


def test_the_why_layer_shows_choice_alternatives_and_refusals_each_in_its_slot():
    fake = FakeViz()
    trial = TrialViz(fake)
    obs = _observation(3)
    scores = np.array([0.1, 0.95, 0.3, 0.8, 0.7, 0.6, 0.2, 0.9])
    trial.perceived(obs)
    trial.ranked(obs, {"trial_id": "t", "push": 3, "step": 3}, scores)
    attempts = [{"proposal": 1, "ok": False, "code": "object_collision"},
                {"proposal": 7, "ok": False, "code": "out_of_reach"}]
    trial.planned(obs, {"ok": False, "attempts": attempts})
    trial.planned(obs, {"ok": True, "proposal": 3, "attempts": [{"proposal": 3, "ok": True, "code": ""}],
                        "trajectory": {"arm": "left"}, "push_length": 0.12})
    trial.progress({"trial_id": "t", "event": "pushed", "text": "t: push 3", "min_distance": 0.021, "step": 3})
    got = {entity: (t, a) for t, entity, a in fake.logged}
    assert got["image/why"][0] == trial_time(3, "perceive")                   # the old layer cleared first
    assert got["image/why/top"][0] == trial_time(3, "rank")
    assert _labels(got["image/why/top_labels"][1]) == ["#1 0.95 10 cm", "#2 0.90 10 cm", "#3 0.80 10 cm",
                                                       "#4 0.70 10 cm", "#5 0.60 10 cm"][:TOP]
    assert got["image/why/top_leaders"][0] == trial_time(3, "rank")
    assert got["image/why/chosen"][0] == trial_time(3, "plan")
    assert _labels(got["image/why/chosen"][1]) == ["CHOSEN #3 0.80 10 cm"]
    assert got["image/why/summary"][0] == trial_time(3, "plan")
    assert _labels(got["image/why/summary"][1]) == [
        "push 4: proposal 3, rank #3, score 0.80, 10 cm, left arm; refused: 1 x object_collision, 1 x out_of_reach"]
    assert _labels(got["image/why/refused"][1]) == ["#1 10 cm refused: object_collision",
                                                    "#2 10 cm refused: out_of_reach"]
    assert "world/chosen_push" in got and got["min_distance/threshold"][0] == trial_time(3, "check")
    assert [str(x) for x in got["log"][1].text.as_arrow_array().to_pylist()] == ["t: push 3"]   # no doubled prefix


def test_the_why_layer_ranks_ties_by_the_longer_push_and_draws_each_length():
    from services.orchestrator.viz import _arrows, ranks

    obs = _observation(1, m=3)
    p = obs.proposals["proposals"]
    p["length"] = np.array([0.05, 0.2, 0.1])
    assert ranks(np.array([0.7, 0.7, 0.7]), p["length"]).tolist() == [3, 1, 2]
    _, vectors = _arrows(p)
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1) / np.linalg.norm(vectors[1]), [0.25, 1.0, 0.5],
                               rtol=1e-6)


def test_the_protocol_page_states_the_slots_as_the_code_has_them():
    from pathlib import Path

    page = " ".join((Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text().split())
    for phrase in (f"has a block of {BLOCK_S:g} s: `execute` from 0 to {EXECUTE_S:g} s",
                   f"`perceive` at {PHASES['perceive']:g} s", f"`check` at {PHASES['check']:g} s",
                   f"`rank` at {PHASES['rank']:g} s and `plan` at {PHASES['plan']:g} s"):
        assert phrase in page, phrase


def test_a_reply_the_why_layer_cannot_draw_never_reaches_the_trial():
    from services.orchestrator.viz import VizPorts

    class Ports:
        def plan(self, observation: Any, scores: np.ndarray, threshold: float | None = None) -> tuple[dict, dict]:
            return {"ok": True, "proposal": 99, "attempts": [{"no": "fields"}]}, {"planning": 0.1}

    trial = TrialViz(FakeViz())
    obs = _observation(0)
    trial.ranked(obs, {"trial_id": "t", "push": 0, "step": 0}, np.full(8, 0.9))
    reply, timing = VizPorts(Ports(), trial).plan(obs, np.full(8, 0.9))
    assert reply["proposal"] == 99 and timing == {"planning": 0.1}


def test_the_why_layers_labels_never_overlap_and_a_handle_gets_one():
    from services.orchestrator.viz import LABEL_SPACING, callouts

    rng = np.random.default_rng(1)
    points = np.vstack([rng.uniform([400, 250], [560, 300], (8, 2)), [[100, 80], [900, 500]]]).astype(np.float32)
    anchors = callouts(points, 960.0)
    for side in (anchors[:, 0] < 480, anchors[:, 0] >= 480):
        ys = np.sort(anchors[side, 1])
        assert (np.diff(ys) >= LABEL_SPACING - 1e-3).all()
    assert ((anchors[:, 0] < 480) == (points[:, 0] < 480)).all()
    fake = FakeViz()
    trial = TrialViz(fake)
    obs = _observation(2, m=3)
    p = obs.proposals["proposals"]
    p["pixel"] = np.tile(p["pixel"][:1], (3, 1))   # one handle's three lengths
    p["length"] = np.array([0.2, 0.1, 0.05])
    trial.ranked(obs, {"trial_id": "t", "push": 2, "step": 2}, np.array([0.7, 0.7, 0.7]))
    got = {entity: a for _, entity, a in fake.logged}
    assert _labels(got["image/why/top_labels"]) == ["#1 0.70 20/10/5 cm"]


def test_the_3d_view_opens_on_the_table_with_every_shipped_object_in_sight():
    import json
    from pathlib import Path

    from shared.viz import EYE_POSITION, EYE_TARGET

    eye, target = np.array(EYE_POSITION), np.array(EYE_TARGET)
    axis = (target - eye) / np.linalg.norm(target - eye)
    for path in sorted(Path("scenes").glob("exp*/*.json")):
        scene = json.loads(path.read_text())
        table = scene["table"]
        centre = np.array(table["pose"]["position"][:2])
        assert np.all(np.abs(target[:2] - centre) < np.array(table["size"]) / 2)
        assert abs(target[2] - table["height"]) < 0.05
        for obj in scene["objects"]:
            to = np.array(obj["pose"]["position"]) - eye
            assert np.degrees(np.arccos(to @ axis / np.linalg.norm(to))) < 20, (path.name, obj["name"])


def test_the_depth_panel_has_a_colour_scale_across_its_range():
    import rerun as rr

    from services.simrobot.viz import DEPTH_RANGE, depth_legend

    legend = depth_legend(rr)
    labels = [str(x) for x in legend.labels.as_arrow_array().to_pylist()] if legend.labels is not None else []
    assert f"{DEPTH_RANGE[0]:g} m" in labels and f"{DEPTH_RANGE[1]:g} m" in labels
    assert len(legend.colors.as_arrow_array()) == len(labels) == 12
