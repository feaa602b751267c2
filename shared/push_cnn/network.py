"""The Push-CNN (the paper's "Push Proposal Network"): 5 convolutions and 2 fully connected
layers, ReLU, max pooling, one sigmoid output, the probability that a push singulates.

Weights are a ``state_dict`` saved with ``torch.save`` and loaded with ``weights_only=True``
(never unpickled), next to a manifest ``<file>.json`` whose sha256 for the file is checked
before loading.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from shared.push_cnn.input import ENCODING_VERSION, INPUT_SIZE, LENGTH_SCALE, as_network_input

ARCHITECTURE = "push-cnn-1"   # the paper's network; bump a name when its layers change: old weights then refuse to load
BATCH_NORM_ARCHITECTURE = "push-cnn-1-bn"   # the same layers, each convolution followed by batch normalisation
LENGTH_ARCHITECTURE = "push-cnn-2"   # push-cnn-1 that also reads the push's length, beside the image features
WEIGHTS_DIR = Path(__file__).resolve().parents[2] / "weights"
NAMED_WEIGHTS = ("vanilla", "aggregated", "dense-f1", "dense-p1", "dense-f3", "dense-f9", "dense-f9m",
                 "convex-g1-cnn1", "convex-g1-sharp", "convex-g1-sharpm",
                 "convex-g6-bce2", "convex-g6-bce2m", "convex-g6-cnn1", "convex-g6-cnn1m",
                 "convex-g7-own", "convex-g7-ownm", "convex-g7-cnn1", "convex-g7-cnn1m",
                 "convex-g8-own", "convex-g8-ownm", "convex-g8-cnn1", "convex-g8-cnn1m")
# --ranker cnn without --weights: since issue 35's round G7 the most successes in trials on the
# validation families (cval4-8, seeds 0-2), never on exp1-exp4 (docs/push_cnn.md); this is G8's choice
DEFAULT_WEIGHTS = "convex-g8-ownm"


class PushNet(nn.Module):
    """(B, 1, 64, 64) float in [0, 1] -> (B,) logits; ``probabilities`` applies the sigmoid.
    ``batch_norm`` gives ``push-cnn-1-bn``: a BatchNorm2d after each convolution, which
    ``fold_batch_norm`` merges into it for ranking, so both rank at the same cost.
    ``length_input`` gives ``push-cnn-2``: the input has a second plane, the push's length
    (shared/push_cnn/input.as_network_input), which joins the image features at the first fully
    connected layer as ``length_features`` (1024 + 5 inputs): the three lengths of one handle
    share one image, and only the length tells them apart."""

    CHANNELS = (16, 32, 32, 64, 64)

    def __init__(self, batch_norm: bool = False, length_input: bool = False) -> None:
        super().__init__()
        self.length_input = length_input
        norm = (lambda c: [nn.BatchNorm2d(c)]) if batch_norm else (lambda c: [])
        # the first convolution has stride 2: at full input resolution it alone took 100 ms per
        # 200 proposals on two cores, 5 times the whole network's time now
        layers: list[nn.Module] = [nn.Conv2d(1, self.CHANNELS[0], 5, stride=2, padding=2), *norm(self.CHANNELS[0])]
        size = INPUT_SIZE // 2
        for k, c_out in enumerate(self.CHANNELS[1:]):
            if k < 3:       # pool before the next three convolutions: 32 -> 4
                # ReLU and max pooling commute; pooling first leaves ReLU a quarter of the work.
                # The layers' indices, and so the weights files' keys, are those of ReLU first.
                layers.append(nn.MaxPool2d(2))
                size //= 2
            layers += [nn.ReLU(), nn.Conv2d(self.CHANNELS[k], c_out, 3, padding=1), *norm(c_out)]
        layers.append(nn.ReLU())
        c_in = self.CHANNELS[-1]
        self.features = nn.Sequential(*layers)
        width = c_in * size * size + length_input * len(LENGTH_CENTRES)
        self.classifier = nn.Sequential(nn.Flatten(), nn.Linear(width, 128), nn.ReLU(),
                                        nn.Linear(128, 1))
        # training only (``train --dropout``), on the 128 hidden units; it has no weights, so the
        # weights files' keys stay those of the table, and in eval mode it is the identity
        self.dropout = nn.Dropout(0.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # the image plane only (a push-cnn-1 member of an ensemble with push-cnn-2 gets both)
        features = self.classifier[0](self.features(x[:, :1]))
        if self.length_input:
            features = torch.cat([features, length_features(x[:, 1, 0, 0] * LENGTH_SCALE)], 1)
        hidden = self.classifier[1:3](features)
        return self.classifier[3](self.dropout(hidden)).squeeze(1)


# m: a push's length reaches push-cnn-2 as hat functions centred here, each 1 at its centre and 0
# from the next centre on: one scalar alone, in a ReLU layer, learnt a monotone effect only (a
# test's middle length that singulates stayed out of reach), and each band of lengths needs its own
LENGTH_CENTRES = (0.05, 0.1, 0.15, 0.2, 0.25)
LENGTH_WIDTH = 0.05


def length_features(lengths: torch.Tensor) -> torch.Tensor:
    """(B,) lengths in m -> (B, 5) hat features; lengths beyond the centres take the nearest one's."""
    centres = torch.tensor(LENGTH_CENTRES, dtype=lengths.dtype)
    clamped = lengths.clamp(LENGTH_CENTRES[0], LENGTH_CENTRES[-1])[:, None]
    return (1.0 - (clamped - centres).abs() / LENGTH_WIDTH).clamp(min=0.0)


def with_length_input(net: PushNet) -> PushNet:
    """A push-cnn-1 network widened to push-cnn-2, its logits unchanged: the length's weights
    start at 0, so a fine-tuning starts from what the network knew."""
    if architecture_of(net) != ARCHITECTURE:
        raise ValueError(f"only {ARCHITECTURE} weights widen to {LENGTH_ARCHITECTURE}, not {architecture_of(net)}")
    wide = PushNet(length_input=True)
    state = {name: t.detach().clone() for name, t in net.state_dict().items()}
    weight = state["classifier.1.weight"]
    state["classifier.1.weight"] = torch.cat([weight, torch.zeros(weight.shape[0], len(LENGTH_CENTRES))], 1)
    wide.load_state_dict(state)
    return wide


def init_uniform(net: nn.Module, generator: torch.Generator) -> None:
    """The paper's random uniform initialisation: U(-b, b) with b = sqrt(6 / fan_in) for weights
    (He's bound for ReLU layers) and b = 1 / sqrt(fan_in) for biases."""
    for module in net.modules():
        if isinstance(module, (nn.Conv2d, nn.Linear)):
            fan_in = module.weight[0].numel()
            with torch.no_grad():
                bound = math.sqrt(6.0 / fan_in)
                module.weight.uniform_(-bound, bound, generator=generator)
                module.bias.uniform_(-1 / math.sqrt(fan_in), 1 / math.sqrt(fan_in), generator=generator)


# name -> (batch_norm, length_input)
ARCHITECTURES = {ARCHITECTURE: (False, False), BATCH_NORM_ARCHITECTURE: (True, False),
                 LENGTH_ARCHITECTURE: (False, True)}
ENSEMBLE_ARCHITECTURE = "logit-mean"   # several networks above, their logits averaged (shared/push_cnn/ensemble.py)


class LogitMean(nn.Module):
    """An ensemble: the mean of its members' logits; its state_dict keys are ``members.K.<key>``.
    With ``mirror``, each member also sees every input mirrored about the push line (rows flipped,
    as in training's augmentation: the physics is symmetric about it), and those logits join the
    mean: twice the cost, one member is enough."""

    def __init__(self, members: list[PushNet], mirror: bool = False) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)
        self.mirror = mirror

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        inputs = [x, x.flip(-2)] if self.mirror else [x]
        return torch.stack([member(view) for member in self.members for view in inputs]).mean(0)


def network_of(architecture: str) -> PushNet:
    if architecture not in ARCHITECTURES:
        raise ValueError(f"architecture {architecture!r}: this code knows {', '.join(ARCHITECTURES)}")
    batch_norm, length_input = ARCHITECTURES[architecture]
    return PushNet(batch_norm=batch_norm, length_input=length_input)


def new_network(seed: int, architecture: str = ARCHITECTURE) -> PushNet:
    net = network_of(architecture)
    init_uniform(net, torch.Generator().manual_seed(seed))
    return net


def architecture_of(net: nn.Module) -> str:
    batch_norm = any(isinstance(m, nn.BatchNorm2d) for m in net.modules())
    return next(name for name, kind in ARCHITECTURES.items() if kind == (batch_norm, takes_length(net)))


def takes_length(net: nn.Module) -> bool:
    """Whether the network (or an ensemble's members) reads each push's length."""
    return any(getattr(m, "length_input", False) for m in net.modules())


def fold_batch_norm(net: PushNet) -> PushNet:
    """In eval mode, each BatchNorm2d merged into the convolution before it (an Identity in its
    place): the same logits, to ~1e-6, at push-cnn-1's cost."""
    layers = list(net.features)
    for i, layer in enumerate(layers):
        if isinstance(layer, nn.BatchNorm2d):
            layers[i - 1] = fuse_conv_bn_eval(layers[i - 1].eval(), layer.eval())
            layers[i] = nn.Identity()
    net.features = nn.Sequential(*layers)
    return net


def probabilities(net: nn.Module, images: np.ndarray, lengths: np.ndarray | None = None,
                  batch: int = 512, rows: np.ndarray | None = None) -> np.ndarray:
    """(M,) success probabilities of uint8 inputs (M, 64, 64), in one pass per ``batch``; a
    network that reads push lengths (push-cnn-2) needs ``lengths`` (M,) in m, others ignore them.
    ``rows``: score only these M rows of ``images``, gathered a batch at a time (a memory-mapped
    data set is never read whole); ``lengths`` are then the M rows' own."""
    m = len(images) if rows is None else len(rows)
    if m == 0:
        return np.zeros(0)
    wants = takes_length(net)
    if wants and (lengths is None or len(lengths) != m):
        raise ValueError(f"{LENGTH_ARCHITECTURE} needs each input's push length")
    net.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, m, batch):
            chunk = images[i:i + batch] if rows is None else images[rows[i:i + batch]]
            x = as_network_input(chunk, lengths[i:i + batch] if wants else None)
            out.append(torch.sigmoid(net(torch.from_numpy(x))).numpy())
    return np.concatenate(out).astype(np.float64)


def sha256_of(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class WeightsError(RuntimeError):
    """Weights that cannot be used: missing, tampered with, or of another architecture."""


def resolve_weights(name_or_path: str) -> Path:
    """A name of NAMED_WEIGHTS (the shipped files under weights/) or a path to a .pt file."""
    if name_or_path in NAMED_WEIGHTS:
        return WEIGHTS_DIR / f"{name_or_path}.pt"
    return Path(name_or_path)


def read_manifest(weights: Path) -> dict[str, Any]:
    """A weights file's manifest: ``<file>.json`` beside it (written by ``singulate train``)."""
    manifest = weights.with_suffix(".json")
    try:
        return json.loads(manifest.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise WeightsError(f"{weights}: its manifest {manifest} cannot be read ({exc})") from None


def decision_threshold(manifest: dict[str, Any]) -> float:
    """The probability at which the weights call a proposal positive: the stop threshold chosen on
    held-out data (manifest ``stop``, ``singulate dataset validate --write-stop``), else the
    training set's positive rate (a push likelier to singulate than a random one)."""
    stop = manifest.get("stop") or {}
    if stop.get("threshold") is not None:
        return float(stop["threshold"])
    return float(manifest["dataset"]["positive_rate"])


def load_network(name_or_path: str, fold: bool = True) -> tuple[PushNet, str, dict[str, Any]]:
    """The network, the file's sha256 and its manifest entry; refuses a file whose sha256 or
    architecture does not match its manifest. ``fold=False`` keeps batch normalisation apart
    (to train on)."""
    path = resolve_weights(name_or_path)
    if not path.is_file():
        raise WeightsError(f"no weights file {path}")
    entry = read_manifest(path)
    digest = sha256_of(path)
    if entry.get("sha256") != digest:
        raise WeightsError(f"{path}: sha256 {digest} does not match its manifest's {entry.get('sha256')}")
    if entry.get("encoding") != ENCODING_VERSION:
        raise WeightsError(f"{path}: encoding {entry.get('encoding')!r}, this code needs {ENCODING_VERSION!r}")
    net = _network_for(path, entry)
    try:
        net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    except (RuntimeError, ValueError, EOFError, OSError) as exc:   # not torch's, or not this network's
        raise WeightsError(f"{path}: not weights of a {entry.get('architecture')} network torch can read "
                           f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None
    except Exception as exc:   # torch's unpickler raises its own kinds for a file that is no checkpoint
        raise WeightsError(f"{path}: not a weights file ({type(exc).__name__})") from None
    net.eval()
    if fold:
        for member in net.members if isinstance(net, LogitMean) else [net]:
            fold_batch_norm(member)
    # channels-last convolutions take about 60 % of the time on this CPU (benchmarks/bench_ranker.py);
    # the logits differ by ~1e-6
    net.to(memory_format=torch.channels_last)
    return net, digest, entry


def _network_for(path: Path, entry: dict[str, Any]) -> nn.Module:
    """The untrained network a manifest's architecture (and an ensemble's ``members``) describes."""
    architecture = entry.get("architecture")
    if architecture == ENSEMBLE_ARCHITECTURE:
        members = entry.get("members") or []
        if not members or any(m.get("architecture") not in ARCHITECTURES for m in members):
            raise WeightsError(f"{path}: an ensemble whose members are missing or of unknown architectures")
        return LogitMean([network_of(m["architecture"]) for m in members], mirror=bool(entry.get("mirror", False)))
    if architecture not in ARCHITECTURES:
        raise WeightsError(f"{path}: architecture {architecture!r}, this code knows "
                           f"{', '.join([*ARCHITECTURES, ENSEMBLE_ARCHITECTURE])}")
    return network_of(architecture)
