"""``singulate train``'s pieces on a tiny generated data set (no simulator): loading, the split,
left-out pushes, learning a separable rule, the manifest, and average precision."""

import json
from pathlib import Path

import numpy as np
import pytest

from privileged.counterfactual import TOOL_PATH
from shared.push_cnn.dense import frames_of
from shared.push_cnn.network import load_network, probabilities
from shared.push_cnn.training import (
    TrainOptions,
    average_precision,
    command_line,
    frame_ranking_loss,
    listwise_rank_loss,
    load_data,
    train,
    training_batches,
    training_targets,
)
from singulate.collect import split_of


def fake_collection(directory, n_scenes=40, pushes=6, seed=0):
    """Inputs whose label is visible: positives have a bright block ahead of the centre."""
    rng = np.random.default_rng(seed)
    (directory / "inputs").mkdir(parents=True)
    lines, index = [], 0
    for scene in range(n_scenes):
        trial_id = f"train-{seed}/{scene:05d}"
        images = rng.integers(0, 60, (pushes, 64, 64)).astype(np.uint8)
        for p in range(pushes):
            label = bool(rng.random() < 0.3)
            if label:
                images[p, 24:40, 34:50] = 220
            lines.append({"index": index, "trial_id": trial_id, "scene_index": scene, "push": p + 1,
                          "split": split_of(trial_id), "policy": "random", "label": label,
                          "executed": not (scene == 0 and p == 0),
                          "input": {"file": f"inputs/{scene:05d}.npz", "row": p}})
            index += 1
        np.savez_compressed(directory / "inputs" / f"{scene:05d}.npz", inputs=images)
    (directory / "interactions.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    return lines


def test_load_data_splits_by_scene_and_leaves_out_unfinished_pushes(tmp_path):
    lines = fake_collection(tmp_path / "d")
    data = load_data([tmp_path / "d"])
    assert len(data.labels) == len(lines) - 1 and data.per_directory[0]["not_executed"] == 1
    for split in ("train", "val"):
        scenes = {line["trial_id"] for line, s in zip(data.lines, data.split) if s == split}
        assert scenes and all(split_of(t) == split for t in scenes)
    assert load_data([tmp_path / "d"]).digest == data.digest
    assert len(load_data([tmp_path / "d"], limit=10).labels) == 9
    with pytest.raises(ValueError, match="no interactions"):
        load_data([tmp_path / "empty"])


def test_one_epoch_writes_weights_manifest_and_curves(tmp_path):
    fake_collection(tmp_path / "d")
    out = tmp_path / "w.pt"
    manifest = train(TrainOptions(data=[tmp_path / "d"], out=out, epochs=1))
    assert len(manifest["history"]) == 1 and manifest["dataset"]["val"]["n"] > 0
    assert manifest["dataset"]["positives"] == manifest["dataset"]["directories"][0]["positives"]
    assert "singulate train --data" in manifest["command"] and "--epochs 1" in manifest["command"]
    assert out.with_suffix(".curves.png").stat().st_size > 1000
    net, digest, entry = load_network(str(out))
    assert digest == manifest["sha256"] == entry["sha256"]


def test_a_separable_rule_is_learned(tmp_path):
    fake_collection(tmp_path / "d", n_scenes=60)
    manifest = train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "w.pt", epochs=6))
    assert manifest["history"][-1]["val"]["average_precision"] > 0.95
    net, _, _ = load_network(str(tmp_path / "w.pt"))
    blank = np.zeros((2, 64, 64), np.uint8)
    blank[1, 24:40, 34:50] = 220
    low, high = probabilities(net, blank)
    assert high > 0.5 > low


@pytest.mark.parametrize("architecture", ["push-cnn-1", "push-cnn-1-bn"])
def test_fine_tuning_starts_from_the_given_weights(tmp_path, architecture):
    """--init: training starts from the given network (a step too small to matter leaves its
    weights as they were), keeps its architecture, and the manifest says which."""
    import torch

    fake_collection(tmp_path / "d")
    first = train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "a.pt", epochs=1, architecture=architecture))
    tuned = train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "b.pt", epochs=1, lr=1e-12,
                               init=str(tmp_path / "a.pt")))
    assert first["training"]["init"] == "uniform"
    assert tuned["training"]["init"] == f"weights {tmp_path / 'a.pt'} (sha256 {first['sha256']})"
    assert first["architecture"] == tuned["architecture"] == tuned["training"]["architecture"] == architecture
    assert "--init" in tuned["command"] and "--lr 1e-12" in tuned["command"]
    a, b = torch.load(tmp_path / "a.pt"), torch.load(tmp_path / "b.pt")
    assert a.keys() == b.keys()
    weights = [name for name in a if "running" not in name and "num_batches" not in name]  # BN statistics move
    assert all(torch.allclose(a[name], b[name], atol=1e-6) for name in weights)


def test_average_precision():
    assert average_precision(np.array([0.9, 0.8, 0.1]), np.array([1.0, 1.0, 0.0])) == 1.0
    assert average_precision(np.array([0.9, 0.8, 0.1]), np.array([0.0, 1.0, 1.0])) == pytest.approx((1 / 2 + 2 / 3) / 2)
    assert np.isnan(average_precision(np.array([0.5]), np.array([0.0])))


def test_keep_best_keeps_the_epoch_of_least_validation_loss(tmp_path):
    fake_collection(tmp_path / "d", n_scenes=30)
    manifest = train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "w.pt", epochs=4, keep="best"))
    losses = [h["val"]["loss"] for h in manifest["history"]]
    best = max(i for i, loss in enumerate(losses) if loss == min(losses)) + 1
    assert manifest["summary"]["epoch"] == best and manifest["summary"]["val"]["loss"] == min(losses)
    assert "--keep best" in manifest["command"]
    net, _, _ = load_network(str(tmp_path / "w.pt"))
    again = evaluate_weights(net, tmp_path / "d")
    assert again == pytest.approx(min(losses), abs=1e-4)


def evaluate_weights(net, directory):
    from shared.push_cnn.training import evaluate

    data = load_data([directory])
    val = data.split == "val"
    return evaluate(net, data.inputs[val], data.labels[val])["loss"]


@pytest.mark.parametrize("changes", [{}, {"epochs": 3, "seed": 2, "limit": 50, "flip": False, "balanced": True,
                                      "weight_decay": 1e-4, "keep": "best", "dense": True, "frame_loss": 0.5,
                                      "dropout": 0.3, "architecture": "push-cnn-1-bn", "rank_loss": 0.5,
                                      "rank_temperature": 0.02}])
def test_the_recorded_command_gives_the_same_options_again(monkeypatch, tmp_path, changes):
    from shared.push_cnn import training as train_module
    from singulate import cli

    options = TrainOptions(data=[tmp_path / "a", tmp_path / "b"], out=tmp_path / "w.pt", **changes)
    seen = []
    monkeypatch.setattr(train_module, "train", lambda o: seen.append(o) or {"summary": {}})
    args = cli.build_parser().parse_args(command_line(options).split()[1:])
    assert args.func(args) == 0 and seen == [options]


def test_a_dense_collection_made_with_the_old_tool_path_is_not_resumed(tmp_path):
    """Dense labels depend on how the counterfactual pushes: a collection made before its push
    followed the planner's push line (no field) is not continued with the new one."""
    from singulate.collect import COLLECTION, CollectOptions, _check_collection

    options = CollectOptions(policy="random", interactions=1, out=tmp_path, dense=True)
    fresh = _check_collection(tmp_path, options)
    assert fresh["counterfactual_tool_path"] == TOOL_PATH
    old = {k: v for k, v in fresh.items() if k != "counterfactual_tool_path"}
    (tmp_path / COLLECTION).write_text(json.dumps(old))
    with pytest.raises(ValueError, match="counterfactual_tool_path 'table-height'"):
        _check_collection(tmp_path, options)
    (tmp_path / COLLECTION).write_text(json.dumps(fresh))
    assert _check_collection(tmp_path, options)["counterfactual_tool_path"] == TOOL_PATH


def test_the_frame_ranking_loss_is_small_when_positives_rank_first_in_their_frame():
    import torch

    frame = torch.tensor([0, 0, 0, 1, 1, 2, 2])
    labels = torch.tensor([1.0, 0, 0, 0, 1, 0, 0])      # frame 2 has no positive: left out
    first = torch.tensor([5.0, 0, 0, 0, 5, 9, -9])
    last = torch.tensor([0.0, 5, 5, 5, 0, 9, -9])
    assert frame_ranking_loss(first, labels, frame) < 0.02 < 4 < frame_ranking_loss(last, labels, frame)
    # the logits' common offset within a frame does not matter (a softmax), only their order and gaps
    shifted = frame_ranking_loss(first + 3, labels, frame)
    assert torch.isclose(shifted, frame_ranking_loss(first, labels, frame), atol=1e-5)
    assert frame_ranking_loss(first, torch.zeros(7), frame) == 0


def test_frame_batches_keep_each_frame_whole_and_cover_every_sample_once():
    lines = [{"trial_id": f"t{k // 10}", "push": (k // 5) % 2} for k in range(40)]   # 8 frames of 5
    frame = frames_of(lines)
    assert frame.tolist() == [k // 5 for k in range(40)]
    train_idx = np.arange(3, 40)    # the first frame only partly in training
    batches = list(training_batches(train_idx, frame, 12, np.random.default_rng(0)))
    assert sorted(np.concatenate(batches).tolist()) == train_idx.tolist()
    for batch in batches:
        for f in set(frame[batch].tolist()):
            assert set(np.flatnonzero(frame == f).tolist()) & set(train_idx.tolist()) <= set(batch.tolist())
    assert all(len(b) >= 12 for b in batches[:-1])


def test_an_ensemble_cannot_be_fine_tuned(tmp_path):
    from shared.push_cnn.ensemble import make_ensemble

    fake_collection(tmp_path / "d")
    for name in ("a", "b"):
        train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / f"{name}.pt", epochs=1, seed=ord(name)))
    make_ensemble([str(tmp_path / "a.pt"), str(tmp_path / "b.pt")], tmp_path / "e.pt")
    with pytest.raises(ValueError, match="cannot be trained"):
        train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "c.pt", epochs=1, init=str(tmp_path / "e.pt")))


def test_a_teacher_mixes_its_probabilities_into_the_training_targets_only(tmp_path):
    fake_collection(tmp_path / "d")
    train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "teacher.pt", epochs=1))
    options = TrainOptions(data=[tmp_path / "d"], out=tmp_path / "s.pt", teacher=str(tmp_path / "teacher.pt"),
                           distill=0.25)
    data = load_data([tmp_path / "d"])
    train_idx = np.flatnonzero(data.split == "train")
    targets, digest = training_targets(options, data, train_idx)
    taught = probabilities(load_network(str(tmp_path / "teacher.pt"))[0], data.inputs[train_idx])
    assert np.allclose(targets[train_idx], 0.75 * data.labels[train_idx] + 0.25 * taught, atol=1e-6)
    held_out = data.split == "val"
    assert np.array_equal(targets[held_out], data.labels[held_out])   # held-out inputs never reach the teacher
    assert digest == json.loads((tmp_path / "teacher.json").read_text())["sha256"]
    plain, none = training_targets(TrainOptions(data=[], out=tmp_path / "x.pt"), data, train_idx)
    assert plain is data.labels and none is None
    manifest = train(options)
    assert manifest["training"]["teacher_sha256"] == digest and manifest["training"]["distill"] == 0.25
    assert "--teacher" in manifest["command"] and "--distill 0.25" in manifest["command"]
    for bad, match in ((0.0, "share"), (1.5, "share")):
        with pytest.raises(ValueError, match=match):
            training_targets(TrainOptions(data=[], out=tmp_path / "x.pt", teacher=options.teacher, distill=bad),
                             data, train_idx)
    with pytest.raises(ValueError, match="do not mix"):
        train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "f.pt", dense=True, frame_loss=1.0,
                           teacher=options.teacher))


def fake_dense_collection(directory, n_scenes=20, proposals=6, values=True, seed=0, lengths=False):
    """A dense collection of one frame per scene (frames/, inputs/, interactions, collection.json),
    its proposals' values graded as the one-push oracle's (absent with ``values`` False: an old one).
    With ``lengths``, each frame's proposals are one handle at 0.2, 0.1 and 0.05 m in turn (one
    image), and only the 0.1 m pushes are positive: a rule no network blind to length can learn."""
    rng = np.random.default_rng(seed)
    for folder in ("frames", "inputs", "scenes"):
        (directory / folder).mkdir(parents=True)
    lines = []
    for scene in range(n_scenes):   # piles of 3 and 4 objects in turn
        (directory / "scenes" / f"{scene:05d}.json").write_text(json.dumps({"objects": [{}] * (3 + scene % 2)}))
        segments = np.zeros((1, 48, 64), np.int32)
        segments[0, 10:30, 10:30], segments[0, 20:40, 36:56] = 1, 2
        labels = (rng.random(proposals) < 0.3).astype(np.uint8)
        arrays = {"segments": segments, "grey": rng.integers(40, 160, (1, 48, 64)).astype(np.uint8),
                  "pushed_grey": np.full((1, 48, 64), 200, np.uint8), "proposal_offsets": np.array([0, proposals]),
                  "proposal_pixel": rng.uniform(20, 100, (proposals, 2)),
                  "proposal_angle": rng.uniform(-3, 3, proposals),
                  "proposal_segment": rng.integers(1, 3, proposals), "proposal_label": labels,
                  "proposal_score": rng.random(proposals).astype(np.float32)}
        if values:
            arrays["proposal_value"] = rng.choice([0.3, 0.4, 0.5, 0.7, 1.0], proposals).astype(np.float32)
        if lengths:
            length = np.resize(np.array([0.2, 0.1, 0.05], np.float32), proposals)
            labels = (length == np.float32(0.1)).astype(np.uint8)
            for name in ("pixel", "angle", "segment"):
                arrays[f"proposal_{name}"] = np.repeat(arrays[f"proposal_{name}"][:1], proposals, axis=0)
            arrays |= {"proposal_length": length, "proposal_label": labels,
                       "proposal_value": np.where(labels > 0, 1.0, 0.5).astype(np.float32)}
        np.savez(directory / "frames" / f"{scene:05d}.npz", **arrays)
        np.savez(directory / "inputs" / f"{scene:05d}.npz", inputs=np.zeros((1, 64, 64), np.uint8))
        trial_id = f"train-{seed}/{scene:05d}"
        lines.append({"index": scene, "trial_id": trial_id, "scene_index": scene, "push": 1,
                      "split": split_of(trial_id), "policy": "random", "label": bool(labels[0]),
                      "counterfactual_label": bool(labels[0]),
                      "executed": True, "proposal": {"index": 0},
                      "dense": {"proposals": proposals, "positives": int(labels.sum())}})
    (directory / "interactions.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))
    (directory / "collection.json").write_text(json.dumps({"policy": "random", "seed": seed, "dense": True}))


def test_the_listwise_rank_loss_is_lower_when_the_logits_order_the_proposals_as_their_values():
    import torch

    frame = torch.tensor([0, 0, 0, 1, 1, 2, 2, 2])
    values = torch.tensor([1.0, 0.5, 0.3, 0.7, 0.4, 0.9, float("nan"), float("nan")])   # frame 2: one value, left out
    matching = torch.tensor([4.0, 1, -2, 2, -1, 0, 0, 0])
    reversed_ = torch.tensor([-2.0, 1, 4, -1, 2, 0, 0, 0])
    assert listwise_rank_loss(matching, values, frame) < listwise_rank_loss(reversed_, values, frame)
    # by hand, frame 1 alone: the target puts e^(0.3 / 0.05) / (1 + e^6) on its first proposal
    one = listwise_rank_loss(torch.tensor([2.0, -1]), torch.tensor([0.7, 0.4]), torch.tensor([1, 1]))
    target = torch.softmax(torch.tensor([0.7, 0.4]) / 0.05, 0)
    assert torch.isclose(one, -(target * torch.log_softmax(torch.tensor([2.0, -1]), 0)).sum())
    # a frame's common offset in logits or values does not matter; no frame with 2 values: 0
    shifted = listwise_rank_loss(matching + 3, values - 0.1, frame)
    assert torch.isclose(shifted, listwise_rank_loss(matching, values, frame))
    assert listwise_rank_loss(matching, torch.full((8,), float("nan")), frame) == 0


def test_training_with_the_rank_loss_moves_the_weights_the_same_way_for_a_seed(tmp_path):
    import torch

    from shared.push_cnn.dense import load_dense_data
    from shared.push_cnn.network import new_network

    fake_dense_collection(tmp_path / "d")
    fake_dense_collection(tmp_path / "old", n_scenes=4, values=False, seed=1)
    data = load_dense_data([tmp_path / "d", tmp_path / "old"])
    assert np.isfinite(data.values[:120]).all() and np.isnan(data.values[120:]).all()
    options = {"data": [tmp_path / "d"], "epochs": 1, "dense": True, "rank_loss": 1.0}
    first = train(TrainOptions(out=tmp_path / "a.pt", **options))
    train(TrainOptions(out=tmp_path / "b.pt", **options))
    train(TrainOptions(out=tmp_path / "c.pt", **(options | {"rank_loss": 0.0})))
    a, b, c = (torch.load(tmp_path / f"{name}.pt") for name in "abc")
    start = new_network(0).state_dict()
    assert all(torch.equal(a[name], b[name]) for name in a)            # deterministic for the seed
    assert not all(torch.equal(a[name], start[name]) for name in a)     # it trained
    assert not all(torch.equal(a[name], c[name]) for name in a)         # and the term changed the steps
    assert first["training"]["rank_loss"] == 1.0 and first["training"]["rank_temperature"] == 0.05
    assert "listwise ranking" in first["training"]["loss"] and "--rank-loss 1.0" in first["command"]
    assert first["validation"]["regret_frames"] == first["validation"]["frames"] > 0
    assert 0 <= first["validation"]["mean_regret"] <= 0.7
    by_size = first["validation"]["by_pile_size"]   # the same figures apart for each pile size
    assert by_size and set(by_size) <= {"3", "4"}
    assert sum(f["frames"] for f in by_size.values()) == first["validation"]["frames"]


def test_the_rank_loss_needs_dense_data_with_values(tmp_path):
    fake_dense_collection(tmp_path / "old", n_scenes=6, values=False)
    with pytest.raises(ValueError, match="needs --dense"):
        train(TrainOptions(data=[tmp_path / "old"], out=tmp_path / "w.pt", rank_loss=1.0))
    with pytest.raises(ValueError, match="no training frame has proposal_value"):
        train(TrainOptions(data=[tmp_path / "old"], out=tmp_path / "w.pt", dense=True, rank_loss=1.0))


def test_push_cnn_2_learns_what_only_the_length_tells_apart(tmp_path):
    """One image per frame at three lengths, the middle one positive: push-cnn-2, widened from
    push-cnn-1 weights (--init, its logits unchanged at the start), learns it; the lengths come
    from the frames' proposal_length, and a collection of before push lengths reads 0.2 m."""
    from shared.push_cnn.dense import load_dense_data

    fake_dense_collection(tmp_path / "d", n_scenes=60, lengths=True)
    fake_dense_collection(tmp_path / "old", n_scenes=2, values=False, seed=1)
    data = load_dense_data([tmp_path / "d", tmp_path / "old"])
    assert np.allclose(np.unique(data.lengths[:360]), [0.05, 0.1, 0.2]) and (data.lengths[360:] == 0.2).all()
    train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "a.pt", epochs=1, dense=True))
    manifest = train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "b.pt", epochs=8, dense=True, lr=3e-3,
                                  init=str(tmp_path / "a.pt"), architecture="push-cnn-2"))
    assert manifest["architecture"] == "push-cnn-2" and "widened to push-cnn-2" in manifest["training"]["init"]
    assert manifest["history"][-1]["val"]["average_precision"] > 0.95
    net, _, _ = load_network(str(tmp_path / "b.pt"))
    image = np.zeros((3, 64, 64), np.uint8)
    low, high, short = probabilities(net, image, np.array([0.2, 0.1, 0.05]))
    assert high > max(low, short)
    with pytest.raises(ValueError, match="needs each input's push length"):
        probabilities(net, image)


def test_push_cnn_2_refuses_frames_whose_lengths_are_unknown(tmp_path):
    """A push-length collection (values) made before frames stored proposal_length: NaN lengths."""
    fake_dense_collection(tmp_path / "d", n_scenes=6)
    with pytest.raises(ValueError, match="lack them"):
        train(TrainOptions(data=[tmp_path / "d"], out=tmp_path / "w.pt", dense=True, architecture="push-cnn-2"))


def test_a_blocked_proposal_reads_as_negative_and_old_collections_as_they_were():
    from shared.push_cnn.dense import frame_labels

    arrays = {"proposal_label": np.array([1, 1, 0, 0], np.uint8), "proposal_blocked": np.array([0, 2, 1, 0], np.uint8)}
    assert frame_labels(arrays, slice(0, 4)).tolist() == [1, 0, 0, 0]
    assert frame_labels({"proposal_label": arrays["proposal_label"]}, slice(1, 3)).tolist() == [1, 0]


def test_streamed_inputs_train_the_same_weights_as_inputs_in_memory(tmp_path, monkeypatch, capsys):
    import torch

    from shared.push_cnn.dense import load_dense_data

    fake_dense_collection(tmp_path / "d")
    kept = load_dense_data([tmp_path / "d"])
    streamed = load_dense_data([tmp_path / "d"], stream=tmp_path / "cache" / "inputs.u8")
    assert isinstance(streamed.inputs, np.memmap) and not streamed.inputs.flags.writeable
    assert np.array_equal(streamed.inputs, kept.inputs) and streamed.digest == kept.digest
    options = {"data": [tmp_path / "d"], "epochs": 2, "dense": True, "rank_loss": 1.0, "keep": "best"}
    a = train(TrainOptions(out=tmp_path / "a.pt", stream="off", **options))
    b = train(TrainOptions(out=tmp_path / "b.pt", stream=str(tmp_path / "b.inputs.u8"), **options))
    assert (tmp_path / "b.inputs.u8").stat().st_size == len(kept.inputs) * 64 * 64
    wa, wb = torch.load(tmp_path / "a.pt"), torch.load(tmp_path / "b.pt")
    assert all(torch.equal(wa[name], wb[name]) for name in wa)
    assert a["summary"]["validation"]["mean_regret"] == b["summary"]["validation"]["mean_regret"]
    # a file auto chose is removed when training ends; one the user named stays
    monkeypatch.setattr("shared.memory.available_bytes", lambda: 1)
    capsys.readouterr()
    train(TrainOptions(out=tmp_path / "c.pt", **options))
    assert f"inputs stream to {tmp_path / 'c.inputs.u8'}" in capsys.readouterr().err
    assert not (tmp_path / "c.inputs.u8").exists()
    wc = torch.load(tmp_path / "c.pt")
    assert all(torch.equal(wa[name], wc[name]) for name in wa)


def test_auto_streams_only_inputs_that_would_take_over_half_the_memory_available(tmp_path):
    from shared.push_cnn.training import stream_file

    options = TrainOptions(data=[], out=tmp_path / "w.pt", dense=True)
    rows = 1000                                    # 4.1 MB of inputs
    assert stream_file(options, rows, 10 ** 9) is None
    assert stream_file(options, rows, 8 * 10 ** 6) == tmp_path / "w.inputs.u8"
    assert stream_file(options, rows, None) is None                    # memory unknown: as before
    assert stream_file(TrainOptions(data=[], out=tmp_path / "w.pt", stream="off"), rows, 1) is None
    assert stream_file(TrainOptions(data=[], out=tmp_path / "w.pt", stream="x.u8"), rows, 10 ** 12) == Path("x.u8")
