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

from shared.push_cnn.input import ENCODING_VERSION, INPUT_SIZE, as_network_input

ARCHITECTURE = "push-cnn-1"   # the paper's network; bump a name when its layers change: old weights then refuse to load
BATCH_NORM_ARCHITECTURE = "push-cnn-1-bn"   # the same layers, each convolution followed by batch normalisation
WEIGHTS_DIR = Path(__file__).resolve().parents[2] / "weights"
NAMED_WEIGHTS = ("vanilla", "aggregated", "dense-f1", "dense-p1", "dense-f2", "dense-f3", "dense-f4", "dense-f5",
                 "dense-f6", "dense-f7", "dense-f6f7", "dense-f6f7m", "dense-f8", "dense-f8m",
                 "dense-f9", "dense-f9m")
DEFAULT_WEIGHTS = "dense-f9m"   # --ranker cnn without --weights: chosen by held-out validation alone


class PushNet(nn.Module):
    """(B, 1, 64, 64) float in [0, 1] -> (B,) logits; ``probabilities`` applies the sigmoid.
    ``batch_norm`` gives ``push-cnn-1-bn``: a BatchNorm2d after each convolution, which
    ``fold_batch_norm`` merges into it for ranking, so both rank at the same cost."""

    CHANNELS = (16, 32, 32, 64, 64)

    def __init__(self, batch_norm: bool = False) -> None:
        super().__init__()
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
        self.classifier = nn.Sequential(nn.Flatten(), nn.Linear(c_in * size * size, 128), nn.ReLU(),
                                        nn.Linear(128, 1))
        # training only (``train --dropout``), on the 128 hidden units; it has no weights, so the
        # weights files' keys stay those of the table, and in eval mode it is the identity
        self.dropout = nn.Dropout(0.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        hidden = self.classifier[:3](self.features(x))
        return self.classifier[3](self.dropout(hidden)).squeeze(1)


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


ARCHITECTURES = {ARCHITECTURE: False, BATCH_NORM_ARCHITECTURE: True}   # name -> batch_norm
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
    return PushNet(batch_norm=ARCHITECTURES[architecture])


def new_network(seed: int, architecture: str = ARCHITECTURE) -> PushNet:
    net = network_of(architecture)
    init_uniform(net, torch.Generator().manual_seed(seed))
    return net


def architecture_of(net: nn.Module) -> str:
    return BATCH_NORM_ARCHITECTURE if any(isinstance(m, nn.BatchNorm2d) for m in net.modules()) else ARCHITECTURE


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


def probabilities(net: PushNet, images: np.ndarray, batch: int = 512) -> np.ndarray:
    """(M,) success probabilities of uint8 inputs (M, 64, 64), in one pass per ``batch``."""
    if len(images) == 0:
        return np.zeros(0)
    net.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(images), batch):
            out.append(torch.sigmoid(net(torch.from_numpy(as_network_input(images[i:i + batch])))).numpy())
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
