"""The Push-CNN's shape, initialisation and guarded loading (shared/push_cnn/network.py)."""

import json

import numpy as np
import pytest
import torch

from shared.push_cnn import network as push_net
from shared.push_cnn.input import ENCODING_VERSION


def test_one_probability_per_input_and_seeded_init():
    net = push_net.new_network(3)
    p = push_net.probabilities(net, np.random.default_rng(0).integers(0, 256, (5, 64, 64), dtype=np.uint8))
    assert p.shape == (5,) and ((p > 0) & (p < 1)).all()
    assert push_net.probabilities(net, np.zeros((0, 64, 64), np.uint8)).shape == (0,)
    again = push_net.new_network(3)
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), again.state_dict().values()))
    convs = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(convs) == 5 and len(linears) == 2


def test_dropout_acts_only_while_training_and_adds_no_weights():
    net = push_net.new_network(1)
    keys = list(net.state_dict())
    x = torch.rand(16, 1, 64, 64)
    net.eval()
    plain = net(x)
    net.dropout.p = 0.5
    assert torch.equal(net(x), plain) and list(net.state_dict()) == keys
    net.train()
    assert not torch.allclose(net(x), plain)


def test_batch_norm_folds_into_the_convolutions_and_loads_by_its_manifest(tmp_path):
    net = push_net.new_network(2, push_net.BATCH_NORM_ARCHITECTURE)
    net.train()
    net(torch.rand(64, 1, 64, 64) * 0.5 + 0.2)        # the running statistics move away from 0 / 1
    net.eval()
    x = torch.rand(8, 1, 64, 64)
    plain = net(x).detach()
    path = save(tmp_path, net, architecture=push_net.BATCH_NORM_ARCHITECTURE)
    loaded, _, _ = push_net.load_network(str(path))
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in loaded.modules())
    assert torch.allclose(loaded(x), plain, atol=1e-5)
    kept, _, _ = push_net.load_network(str(path), fold=False)
    assert push_net.architecture_of(kept) == push_net.BATCH_NORM_ARCHITECTURE
    assert push_net.architecture_of(push_net.new_network(0)) == push_net.ARCHITECTURE
    with pytest.raises(ValueError, match="knows"):
        push_net.new_network(0, "push-cnn-9")


def test_the_cli_offers_every_architecture():
    from singulate import cli

    action = next(a for a in cli.build_parser()._subparsers._group_actions[0].choices["train"]._actions
                  if a.dest == "architecture")
    assert tuple(action.choices) == tuple(push_net.ARCHITECTURES)


def save(tmp_path, net, **manifest):
    path = tmp_path / "w.pt"
    torch.save(net.state_dict(), path)
    entry = {"sha256": push_net.sha256_of(path), "architecture": push_net.ARCHITECTURE,
             "encoding": ENCODING_VERSION} | manifest
    path.with_suffix(".json").write_text(json.dumps(entry))
    return path


def test_load_checks_sha256_architecture_and_manifest(tmp_path):
    net = push_net.new_network(0)
    path = save(tmp_path, net)
    loaded, digest, _ = push_net.load_network(str(path))
    x = np.full((2, 64, 64), 100, np.uint8)
    assert np.allclose(push_net.probabilities(loaded, x), push_net.probabilities(net, x))
    with open(path, "ab") as f:
        f.write(b"tampered")
    with pytest.raises(push_net.WeightsError, match="sha256"):
        push_net.load_network(str(path))
    path = save(tmp_path, net, architecture="other")
    with pytest.raises(push_net.WeightsError, match="architecture"):
        push_net.load_network(str(path))
    path.with_suffix(".json").unlink()
    with pytest.raises(push_net.WeightsError, match="manifest"):
        push_net.load_network(str(path))
    with pytest.raises(push_net.WeightsError, match="no weights file"):
        push_net.load_network(str(tmp_path / "missing.pt"))


def test_a_pickled_object_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"x": object()}, path)     # not a plain state_dict: weights_only refuses it
    path.with_suffix(".json").write_text(json.dumps({"sha256": push_net.sha256_of(path), "encoding": ENCODING_VERSION,
                                                     "architecture": push_net.ARCHITECTURE}))
    with pytest.raises(push_net.WeightsError, match="not .*weights") as refused:   # one line, no advice to unpickle
        push_net.load_network(str(path))
    assert "weights_only" not in str(refused.value)


def test_shipped_weights_load_and_name_their_data():
    for name in push_net.NAMED_WEIGHTS:
        net, digest, manifest = push_net.load_network(name)
        assert len(digest) == 64 and manifest["file"] == f"{name}.pt"
        data = manifest["dataset"]
        assert data["interactions"] > 1000 and 0 < data["positive_rate"] < 0.5
        if manifest["architecture"] == push_net.ENSEMBLE_ARCHITECTURE:   # members shipped beside it
            assert all(member["weights"] in push_net.NAMED_WEIGHTS for member in manifest["members"])
            assert manifest["command"].startswith("singulate ensemble --weights ")
            continue
        assert data["val"]["n"] > 0 and manifest["command"].startswith("singulate train --data ")
        assert push_net.resolve_weights(name).with_suffix(".curves.png").stat().st_size > 1000


def test_an_ensemble_ranks_by_the_mean_of_its_members_logits(tmp_path):
    from shared.push_cnn.ensemble import make_ensemble

    dataset = {"sha256": "d", "interactions": 10, "positive_rate": 0.1, "directories": [{"directory": "data/x"}]}
    paths = []
    for seed, architecture in ((0, push_net.ARCHITECTURE), (1, push_net.BATCH_NORM_ARCHITECTURE)):
        (tmp_path / str(seed)).mkdir()
        paths.append(save(tmp_path / str(seed), push_net.new_network(seed, architecture), architecture=architecture,
                          dataset=dataset, training={"dense": True}))
    manifest = make_ensemble([str(p) for p in paths], tmp_path / "e.pt")
    assert manifest["architecture"] == push_net.ENSEMBLE_ARCHITECTURE and manifest["training"]["dense"]
    assert manifest["dataset"]["interactions"] == 20 and len(manifest["dataset"]["directories"]) == 1
    ensemble, digest, entry = push_net.load_network(str(tmp_path / "e.pt"))
    assert digest == entry["sha256"] == manifest["sha256"]
    members = [push_net.load_network(str(p))[0] for p in paths]
    x = torch.rand(6, 1, 64, 64)
    with torch.inference_mode():
        assert torch.allclose(ensemble(x), (members[0](x) + members[1](x)) / 2, atol=1e-6)
    with pytest.raises(ValueError, match="ensemble already"):
        make_ensemble([str(tmp_path / "e.pt"), str(paths[0])], tmp_path / "f.pt")
    with pytest.raises(ValueError, match="at least two"):
        make_ensemble([str(paths[0])], tmp_path / "g.pt")
    # mirrored: each member also sees the input with its rows (across the push line) flipped
    mirrored = make_ensemble([str(paths[0])], tmp_path / "m.pt", mirror=True)
    assert mirrored["mirror"] and mirrored["command"].endswith(f"--mirror --out {tmp_path / 'm.pt'}")
    net = push_net.load_network(str(tmp_path / "m.pt"))[0]
    with torch.inference_mode():
        assert torch.allclose(net(x), (members[0](x) + members[0](x.flip(-2))) / 2, atol=1e-6)
        assert torch.allclose(net(x), net(x.flip(-2)), atol=1e-6)   # a mirror image ranks the same
        assert not torch.allclose(net(x), members[0](x), atol=1e-3)
    entry["members"][1]["architecture"] = "push-cnn-9"
    (tmp_path / "e.json").write_text(json.dumps(entry))
    with pytest.raises(push_net.WeightsError, match="members"):
        push_net.load_network(str(tmp_path / "e.pt"))


def test_widening_to_push_cnn_2_keeps_the_logits_and_ensembles_mix_both():
    """with_length_input: push-cnn-1 weights in push-cnn-2, the length's weights 0, so every
    length scores as before; an ensemble of both kinds takes the two-plane input."""
    net = push_net.new_network(3)
    wide = push_net.with_length_input(net)
    images = np.random.default_rng(0).integers(0, 255, (5, 64, 64), dtype=np.uint8)
    before = push_net.probabilities(net, images)
    assert push_net.architecture_of(wide) == push_net.LENGTH_ARCHITECTURE and push_net.takes_length(wide)
    for length in (0.05, 0.2):
        assert np.allclose(push_net.probabilities(wide, images, np.full(5, length)), before, atol=1e-6)
    with torch.no_grad():
        wide.classifier[1].weight[:, -5] = 1.0   # the 0.05 m band
    mixed = push_net.LogitMean([net, wide])
    assert push_net.takes_length(mixed)
    short, long = (push_net.probabilities(mixed, images, np.full(5, length)) for length in (0.05, 0.2))
    assert not np.allclose(short, long)
