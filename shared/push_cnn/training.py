"""``singulate train --data DIR... --out FILE``: the Push-CNN trained on collected interactions,
with the paper's settings (Adam, lr 0.001, betas (0.9, 0.999), eps 1e-8, 25 epochs, batch 64,
binary cross-entropy on the sigmoid output, random uniform initialisation). On dense data,
``--frame-loss W`` adds W times a per-frame ranking loss: batches are then whole frames, and for
each frame with a positive proposal the loss is -log of the softmax mass (over the frame's
proposals' logits) on its positives, which is small when positives rank first in their frame.
``--rank-loss W`` (dense data with ``proposal_value``) adds W times a listwise loss on the
values, on batches of whole frames too: per frame, the cross-entropy between softmax(value / tau)
and softmax(logits) over its proposals with a value.
``--teacher W [--distill A]`` distils: each training target becomes (1 - A) x its label + A x the
probability the weights W give the input (W is any weights file, an ensemble or a mirrored one
among them), so one network learns what several know at one network's ranking cost. Validation
losses and figures stay on the labels alone.

Writes FILE (a state_dict), FILE's manifest ``<FILE>.json`` (sha256, data set hash, counts,
positive rates, command, commit, curves and figures) and ``<FILE>.curves.png``.
The validation split is by scene (singulate/collect.split_of); pushes the robot could not finish
(``executed`` false: the arm stopped before the push) teach nothing about the push and are left out.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from shared import records
from shared.push_cnn.dense import INTERACTIONS, frames_of
from shared.push_cnn.input import ENCODING_VERSION, INPUT_SIZE, LEGACY_LENGTH, length_planes
from shared.push_cnn.network import (
    ARCHITECTURE,
    ARCHITECTURES,
    LENGTH_ARCHITECTURE,
    architecture_of,
    load_network,
    new_network,
    probabilities,
    sha256_of,
    takes_length,
    with_length_input,
)
from shared.wire import Body

# the target's temperature on the value scale: outcomes a step apart on it (0.5 no change, 0.4
# blocked, 0.6 or so some progress) differ by 0.1, so e^(0.1 / 0.05) = 7.4 times the target mass;
# the best few proposals share most of it, with no one-hot target on a value's small differences
RANK_TEMPERATURE = 0.05
# --stream auto: the inputs stream from a file once they would take more than this share of the
# memory available (the network, the batches, the evaluation's scores and the page cache need the rest)
STREAM_SHARE = 0.5


@dataclass
class TrainOptions:
    data: list[Path]
    out: Path
    epochs: int = 25
    batch: int = 64
    lr: float = 1e-3
    seed: int = 0
    flip: bool = True        # mirror inputs across the push line at random (the physics is symmetric)
    balanced: bool = False   # weigh positives by negatives / positives in the loss
    weight_decay: float = 0.0  # Adam's L2 penalty
    keep: str = "last"       # "last" epoch's weights, or the "best" by validation loss
    limit: int | None = None  # only the first N interactions of each directory
    dense: bool = False      # every proposal's counterfactual label (collect --dense), not the executed pushes
    init: str | None = None  # weights to start from (a name in weights/ or a .pt): fine-tuning; else uniform
    frame_loss: float = 0.0  # dense only: weight of the per-frame ranking loss (batches of whole frames)
    dropout: float = 0.0     # dropout on the hidden fully connected layer, while training only
    architecture: str = ARCHITECTURE  # of a new network (a fine-tuning keeps its weights' own)
    teacher: str | None = None  # weights whose probabilities join the training targets (distillation)
    distill: float = 0.5     # with a teacher: its probability's share of each training target
    rank_loss: float = 0.0   # dense only: weight of the listwise loss on proposal values (batches of whole frames)
    rank_temperature: float = RANK_TEMPERATURE   # the listwise target's temperature on the value scale
    stream: str = "auto"     # dense only: "auto", "off" or a file for the inputs (stream_file)


@dataclass
class Dataset:
    inputs: np.ndarray       # (N, 64, 64) uint8
    labels: np.ndarray       # (N,) float32
    split: np.ndarray        # (N,) str, "train" | "val"
    lines: list[Body]
    digest: str              # sha256 of every input and label, in order
    per_directory: list[Body]
    values: np.ndarray | None = None  # (N,) float32, dense only: proposal_value, NaN where the collection has none
    lengths: np.ndarray | None = None  # (N,) float32, each push's length in m (push-cnn-2 reads it)


def load_data(directories: list[Path], limit: int | None = None) -> Dataset:
    inputs, lines, per_directory = [], [], []
    for directory in directories:
        found = records.ResultsLog(directory / INTERACTIONS).records()
        if not found:
            raise ValueError(f"{directory} holds no interactions ({directory / INTERACTIONS})")
        found = found[:limit] if limit else found
        cache: dict[str, np.ndarray] = {}
        kept = []
        for line in found:
            if not line.get("executed", True):
                continue
            name = line["input"]["file"]
            if name not in cache:
                with np.load(directory / name) as npz:
                    cache[name] = npz["inputs"]
            inputs.append(cache[name][line["input"]["row"]])
            kept.append(line)
        positives = sum(bool(line["label"]) for line in kept)
        per_directory.append({"directory": str(directory), "interactions": len(found), "used": len(kept),
                              "not_executed": len(found) - len(kept), "positives": positives,
                              "positive_rate": round(positives / max(len(kept), 1), 4),
                              "policy": kept[0]["policy"] if kept else None})
        lines += kept
    images = np.stack(inputs).astype(np.uint8)
    labels = np.array([bool(line["label"]) for line in lines], np.float32)
    lengths = np.array([line.get("proposal", {}).get("length", LEGACY_LENGTH) for line in lines], np.float32)
    digest = hashlib.sha256()
    digest.update(images.tobytes())
    digest.update(labels.tobytes())
    return Dataset(images, labels, np.array([line["split"] for line in lines]), lines, digest.hexdigest(),
                   per_directory, lengths=lengths)


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the precision-recall curve, as the mean precision at each positive's rank."""
    positives = labels.sum()
    if positives == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    hits = labels[order] > 0
    precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float(precision[hits].sum() / positives)


def evaluate(net: nn.Module, images: np.ndarray, labels: np.ndarray, lengths: np.ndarray | None = None,
             rows: np.ndarray | None = None) -> Body:
    """Loss, accuracy, AP, precision and recall on ``labels``; ``rows``: of these rows of ``images`` only
    (``labels`` and ``lengths`` are theirs), read a batch at a time."""
    p = probabilities(net, images, lengths, rows=rows)
    eps = 1e-7
    loss = -np.mean(labels * np.log(p + eps) + (1 - labels) * np.log(1 - p + eps)) if len(p) else float("nan")
    predicted = p >= 0.5
    truth = labels > 0
    return {"loss": round(float(loss), 5), "accuracy": round(float((predicted == truth).mean()), 5),
            "average_precision": round(average_precision(p, labels), 5),
            "precision": round(float((predicted & truth).sum() / max(predicted.sum(), 1)), 5),
            "recall": round(float((predicted & truth).sum() / max(truth.sum(), 1)), 5),
            "predicted_positive": int(predicted.sum()), "n": int(len(p))}


# the options that have a flag on ``singulate train`` (a bool's flag turns it from its default)
FLAGS = {"epochs": "--epochs", "seed": "--seed", "limit": "--limit", "flip": "--no-flip", "balanced": "--balanced",
         "weight_decay": "--weight-decay", "keep": "--keep", "dense": "--dense", "lr": "--lr", "init": "--init",
         "frame_loss": "--frame-loss", "dropout": "--dropout", "architecture": "--architecture",
         "teacher": "--teacher", "distill": "--distill", "rank_loss": "--rank-loss",
         "rank_temperature": "--rank-temperature"}


def command_line(options: TrainOptions) -> str:
    """The ``singulate train`` command that gives these options: only what differs from the defaults."""
    defaults = TrainOptions(data=[], out=Path())
    parts = ["singulate train --data", *(str(d) for d in options.data), "--out", str(options.out)]
    for name, flag in FLAGS.items():
        value = getattr(options, name)
        if value != getattr(defaults, name):
            parts += [flag] if isinstance(value, bool) else [flag, str(value)]
    return " ".join(parts)


def stream_file(options: TrainOptions, rows: int, available: int | None) -> Path | None:
    """Where a dense data set's inputs stream to (``--stream``), or None to hold them in memory:
    ``--stream auto`` (the default) streams when the inputs (``rows`` of 4 kB) would take more than
    STREAM_SHARE of the memory available now, ``--stream off`` never does, a path always does."""
    if options.stream == "off":
        return None
    if options.stream != "auto":
        return Path(options.stream)
    if available is None or rows * INPUT_SIZE * INPUT_SIZE <= STREAM_SHARE * available:
        return None
    return options.out.with_suffix(".inputs.u8")


def _load(options: TrainOptions) -> Dataset:
    if options.dense:
        from shared.memory import available_bytes
        from shared.push_cnn.dense import dense_rows, load_dense_data

        stream = stream_file(options, dense_rows(options.data, options.limit), available_bytes())
        if stream is not None:
            sys.stderr.write(f"inputs stream to {stream} (memory-mapped, read a batch at a time)\n")
        return load_dense_data(options.data, options.limit, stream)
    return load_data(options.data, options.limit)


def _initial_network(options: TrainOptions) -> tuple[nn.Module, str]:
    """The network training starts from, and how it was made (for the manifest)."""
    if options.init is None:
        return new_network(options.seed, options.architecture), "uniform"
    net, sha256, manifest = load_network(options.init, fold=False)
    if manifest["architecture"] not in ARCHITECTURES:   # an ensemble: fine-tune its members instead
        raise ValueError(f"--init {options.init}: architecture {manifest['architecture']!r} cannot be trained")
    if options.architecture == LENGTH_ARCHITECTURE and not takes_length(net):
        wide = with_length_input(net).to(memory_format=torch.channels_last)
        return wide, f"weights {options.init} (sha256 {sha256}), widened to {LENGTH_ARCHITECTURE} (length weights 0)"
    return net, f"weights {options.init} (sha256 {sha256})"


def _rows(column: np.ndarray | None, rows: np.ndarray) -> np.ndarray | None:
    return None if column is None else column[rows]


def training_targets(options: TrainOptions, data: Dataset, train_idx: np.ndarray) -> tuple[np.ndarray, str | None]:
    """The training loss's targets: the labels, or with a teacher the labels mixed with its
    probabilities (the training split's only: no held-out input is ever shown to the teacher),
    and the teacher's sha256."""
    if options.teacher is None:
        return data.labels, None
    if not 0.0 < options.distill <= 1.0:
        raise ValueError(f"--distill {options.distill}: the teacher's share must be in (0, 1]")
    teacher, digest, _ = load_network(options.teacher)
    targets = data.labels.copy()
    taught = probabilities(teacher, data.inputs, _rows(data.lengths, train_idx), rows=train_idx).astype(np.float32)
    targets[train_idx] = (1.0 - options.distill) * targets[train_idx] + options.distill * taught
    return targets, digest


def training_batches(train_idx: np.ndarray, frame: np.ndarray | None, size: int, rng: np.random.Generator):
    """Shuffled batches of samples; with ``frame``, of whole frames (at least ``size`` samples, a
    frame never split)."""
    if frame is None:
        order = rng.permutation(train_idx)
        yield from (order[start:start + size] for start in range(0, len(order), size))
        return
    members: dict[int, list[int]] = {}
    for i in train_idx:
        members.setdefault(int(frame[i]), []).append(int(i))
    batch: list[int] = []
    for f in rng.permutation(sorted(members)):
        batch += members[int(f)]
        if len(batch) >= size:
            yield np.array(batch)
            batch = []
    if batch:
        yield np.array(batch)


def frame_ranking_loss(logits: torch.Tensor, labels: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:
    """Mean over the frames with a positive of logsumexp(all logits) - logsumexp(positive logits)."""
    losses = []
    for f in torch.unique(frame):
        mine = frame == f
        positive = labels[mine] > 0
        if positive.any():
            z = logits[mine]
            losses.append(torch.logsumexp(z, 0) - torch.logsumexp(z[positive], 0))
    return torch.stack(losses).mean() if losses else logits.sum() * 0.0


def listwise_rank_loss(logits: torch.Tensor, values: torch.Tensor, frame: torch.Tensor,
                       temperature: float = RANK_TEMPERATURE) -> torch.Tensor:
    """Mean over the frames with at least 2 proposals of finite value of the cross-entropy between
    softmax(values / temperature) and softmax(logits) over those proposals; 0 without such frames."""
    losses = []
    for f in torch.unique(frame):
        mine = (frame == f) & torch.isfinite(values)
        if int(mine.sum()) >= 2:
            target = torch.softmax(values[mine] / temperature, 0)
            losses.append(-(target * torch.log_softmax(logits[mine], 0)).sum())
    return torch.stack(losses).mean() if losses else logits.sum() * 0.0


def frame_terms(options: TrainOptions, logits: torch.Tensor, labels: torch.Tensor, values: torch.Tensor | None,
                frame: torch.Tensor) -> torch.Tensor:
    """The per-frame losses the options weigh in (a batch of whole frames)."""
    total = logits.sum() * 0.0
    if options.frame_loss:
        total = total + options.frame_loss * frame_ranking_loss(logits, labels, frame)
    if options.rank_loss and values is not None:
        total = total + options.rank_loss * listwise_rank_loss(logits, values, frame, options.rank_temperature)
    return total


def _train_epoch(net: nn.Module, optimiser: torch.optim.Optimizer, loss_fn: nn.Module, x_all: np.ndarray,
                 y_all: torch.Tensor, train_idx: np.ndarray, options: TrainOptions, rng: np.random.Generator,
                 frame: np.ndarray | None = None, values: torch.Tensor | None = None,
                 lengths: np.ndarray | None = None) -> None:
    net.train()
    for batch in training_batches(train_idx, frame, options.batch, rng):
        # the uint8 inputs become the network's floats a batch at a time (as_network_input's
        # division, so the same values): all of them as floats took 4 times the memory
        x = (torch.from_numpy(x_all[batch]).to(torch.float32) / 255.0)[:, None]
        if options.flip:   # rows are across the push: flipping them mirrors the scene about its line
            flip = torch.from_numpy(rng.random(len(batch)) < 0.5)
            x = torch.where(flip[:, None, None, None], x.flip(2), x)
        if lengths is not None:   # push-cnn-2's second plane, made per batch too
            x = torch.cat([x, torch.from_numpy(length_planes(lengths[batch], x.shape[-1]))], 1)
        optimiser.zero_grad()
        logits = net(x)
        loss = loss_fn(logits, y_all[batch])
        if frame is not None:
            loss = loss + frame_terms(options, logits, y_all[batch], None if values is None else values[batch],
                                      torch.from_numpy(frame[batch]))
        loss.backward()
        optimiser.step()


def _report_epoch(entry: Body) -> None:
    val = entry["val"] or {}
    sys.stderr.write(f"epoch {entry['epoch']:2d}: train loss {entry['train']['loss']:.4f} "
                     f"acc {entry['train']['accuracy']:.3f}"
                     f" | val loss {val.get('loss', float('nan')):.4f} acc {val.get('accuracy', float('nan')):.3f}"
                     f" AP {val.get('average_precision', float('nan')):.3f}\n")


def _check_options(options: TrainOptions) -> None:
    if options.frame_loss and not options.dense:
        raise ValueError("--frame-loss needs --dense: executed pushes have one label per frame")
    if options.frame_loss and options.teacher:
        raise ValueError("--frame-loss and --teacher do not mix: the ranking loss needs hard labels")
    if options.rank_loss and not options.dense:
        raise ValueError("--rank-loss needs --dense: the values are per proposal of dense frames")
    if options.rank_loss < 0:
        raise ValueError(f"--rank-loss {options.rank_loss}: a weight must be >= 0")
    if not options.rank_temperature > 0:
        raise ValueError(f"--rank-temperature {options.rank_temperature}: it must be > 0")


def rank_values(options: TrainOptions, data: Dataset, train_idx: np.ndarray) -> torch.Tensor | None:
    """The listwise loss's targets (each proposal's value, NaN where none), or None without the loss."""
    if not options.rank_loss:
        return None
    if data.values is None or not np.isfinite(data.values[train_idx]).any():
        raise ValueError("--rank-loss: no training frame has proposal_value (collections made before push lengths)")
    return torch.from_numpy(data.values.astype(np.float32))


def train(options: TrainOptions) -> Body:
    """Train a network on ``options.data``; writes the weights, their manifest and curves, and
    returns the manifest."""
    began = time.perf_counter()
    torch.manual_seed(options.seed)
    _check_options(options)
    data = _load(options)
    train_idx = np.flatnonzero(data.split == "train")
    val_idx = np.flatnonzero(data.split == "val")
    if len(train_idx) == 0:
        raise ValueError("no training interactions (every scene fell in the validation split)")
    net, init = _initial_network(options)
    options = replace(options, architecture=architecture_of(net))   # a fine-tuning's is its weights'
    net.dropout.p = options.dropout
    optimiser = torch.optim.Adam(net.parameters(), lr=options.lr, betas=(0.9, 0.999), eps=1e-8,
                                 weight_decay=options.weight_decay)
    positives = float(data.labels[train_idx].sum())
    weight = (len(train_idx) - positives) / max(positives, 1.0) if options.balanced else 1.0
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=torch.tensor(weight))
    rng = np.random.default_rng(options.seed)
    x_all = data.inputs   # uint8 (N, 64, 64), in memory or memory-mapped (--stream)
    targets, teacher_sha256 = training_targets(options, data, train_idx)
    y_all = torch.from_numpy(targets)
    frame = frames_of(data.lines) if options.frame_loss or options.rank_loss else None
    values = rank_values(options, data, train_idx)
    lengths = data.lengths if takes_length(net) else None
    if lengths is not None and not np.isfinite(lengths).all():
        raise ValueError(f"{LENGTH_ARCHITECTURE} reads push lengths, and some frames lack them (push-length "
                         "collections made before frames stored proposal_length)")
    history: list[Body] = []
    for epoch in range(1, options.epochs + 1):
        _train_epoch(net, optimiser, loss_fn, x_all, y_all, train_idx, options, rng, frame, values, lengths)
        entry = {"epoch": epoch, "train": evaluate(net, data.inputs, data.labels[train_idx], _rows(lengths, train_idx),
                                                   train_idx),
                 "val": evaluate(net, data.inputs, data.labels[val_idx], _rows(lengths, val_idx), val_idx)
                 if len(val_idx) else None}
        history.append(entry)
        if options.keep == "best" and entry["val"] and entry["val"]["loss"] <= min(h["val"]["loss"] for h in history):
            best = {name: t.clone() for name, t in net.state_dict().items()}
            entry["kept"] = True
        _report_epoch(entry)
    options.out.parent.mkdir(parents=True, exist_ok=True)
    if options.keep == "best" and len(val_idx):
        net.load_state_dict(best)
    torch.save(net.state_dict(), options.out)
    manifest = _manifest(options, data, history, weight, train_idx, val_idx, time.perf_counter() - began)
    manifest["training"]["init"] = init
    if teacher_sha256:
        manifest["training"]["teacher_sha256"] = teacher_sha256
    if options.dense and len(val_idx):
        from shared.push_cnn.validation import stop_entry, validation_of

        manifest["validation"] = manifest["summary"]["validation"] = validation_of(net, data)
        if manifest["validation"]["stop"]["threshold"] is not None:   # the ranker's decision threshold
            manifest["stop"] = stop_entry(manifest["validation"]["stop"], data.digest, list(options.data))
    options.out.with_suffix(".json").write_text(json.dumps(manifest, indent=1) + "\n")
    plot_curves(history, options.out.with_suffix(".curves.png"), options.out.stem)
    if options.stream == "auto" and isinstance(data.inputs, np.memmap):   # a file it chose, not the user
        Path(data.inputs.filename).unlink(missing_ok=True)
    return manifest


def _manifest(options: TrainOptions, data: Dataset, history: list[Body], weight: float, train_idx: np.ndarray,
              val_idx: np.ndarray, seconds: float) -> Body:
    kept = [h for h in history if h.get("kept")] if options.keep == "best" else []
    final = kept[-1] if kept else history[-1]
    labels = data.labels
    summary = {"weights": str(options.out), "sha256": sha256_of(options.out), "epoch": final["epoch"],
               "interactions": len(labels), "positives": int(labels.sum()), "train": final["train"],
               "val": final["val"], "seconds": round(seconds, 1)}
    return {
        "format": "singulate/weights_manifest", "version": "1.0", "file": options.out.name,
        "sha256": summary["sha256"], "architecture": options.architecture, "encoding": ENCODING_VERSION,
        "dataset": {
            "sha256": data.digest, "interactions": len(labels), "positives": int(labels.sum()),
            "positive_rate": round(float(labels.mean()), 4),
            "train": {"n": int(len(train_idx)), "positives": int(labels[train_idx].sum())},
            "val": {"n": int(len(val_idx)), "positives": int(labels[val_idx].sum()),
                    "scenes": sorted({data.lines[i]["trial_id"] for i in val_idx})},
            "directories": data.per_directory,
        },
        "training": _training_entry(options, weight),
        "command": command_line(options),
        "commit": records.git_commit(), "torch": torch.__version__, "created": time.time(),
        "history": history, "summary": summary,
    }


def _training_entry(options: TrainOptions, weight: float) -> Body:
    """The manifest's ``training``: every option but the paths, the optimiser and the loss."""
    entry = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(options).items() if k not in ("data", "out")}
    entry |= {"optimiser": "Adam(betas=(0.9, 0.999), eps=1e-8)", "loss": loss_name(options), "positive_weight": weight}
    return entry


def loss_name(options: TrainOptions) -> str:
    """The training loss in words, for the manifest."""
    name = "binary cross-entropy"
    if options.frame_loss:
        name += f" + {options.frame_loss} x per-frame ranking"
    if options.rank_loss:
        name += f" + {options.rank_loss} x listwise ranking on proposal values (tau {options.rank_temperature})"
    return name


def plot_curves(history: list[Body], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, metric in zip(axes, ("loss", "accuracy")):
        ax.plot(epochs, [h["train"][metric] for h in history], label="train")
        if history[0]["val"] is not None:
            ax.plot(epochs, [h["val"][metric] for h in history], label="validation (held-out scenes)")
        ax.set_xlabel("epoch")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"Push-CNN {title}")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
