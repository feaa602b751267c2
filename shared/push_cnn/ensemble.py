"""``singulate ensemble --weights A B ... [--mirror] --out FILE.pt``: one weights file whose network
is the mean of the members' logits (architecture ``logit-mean``; with ``--mirror`` also of their
logits on each input mirrored about the push line, manifest ``mirror``), with a manifest like a trained one's,
so the cnn ranker, ``dataset validate`` (and its ``--write-stop``) and ``bench_ranker.py`` take it
as they take any weights. Nothing is trained: the members' tensors are copied as they are."""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from shared import records
from shared.push_cnn.input import ENCODING_VERSION
from shared.push_cnn.network import ENSEMBLE_ARCHITECTURE, load_network, resolve_weights, sha256_of
from shared.wire import Body


def _dataset_of(manifests: list[Body]) -> Body:
    """What the members learnt from: every directory once, the labels counted once per member."""
    directories, seen = [], set()
    for manifest in manifests:
        for entry in manifest["dataset"].get("directories", []):
            if entry["directory"] not in seen:
                seen.add(entry["directory"])
                directories.append(entry)
    return {"members": [m["dataset"]["sha256"] for m in manifests],
            "interactions": sum(m["dataset"]["interactions"] for m in manifests),
            "positive_rate": round(sum(m["dataset"]["positive_rate"] for m in manifests) / len(manifests), 4),
            "directories": directories}


def make_ensemble(weights: list[str], out: Path, mirror: bool = False) -> Body:
    """Write ``out`` (the members' state_dicts as ``members.K.<key>``) and its manifest; returns it."""
    if len(weights) < (1 if mirror else 2):
        raise ValueError("an ensemble needs at least two weights, or one with --mirror")
    state, members, manifests = {}, [], []
    for k, name in enumerate(weights):
        _, digest, manifest = load_network(name)   # checks the member's sha256 and architecture
        if manifest["architecture"] == ENSEMBLE_ARCHITECTURE:
            raise ValueError(f"{name} is an ensemble already: name its members instead")
        tensors = torch.load(resolve_weights(name), map_location="cpu", weights_only=True)
        state |= {f"members.{k}.{key}": tensor for key, tensor in tensors.items()}
        members.append({"weights": name, "sha256": digest, "architecture": manifest["architecture"],
                        "command": manifest.get("command")})
        manifests.append(manifest)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, out)
    manifest = {
        "format": "singulate/weights_manifest", "version": "1.0", "file": out.name, "sha256": sha256_of(out),
        "architecture": ENSEMBLE_ARCHITECTURE, "encoding": ENCODING_VERSION, "members": members,
        "mirror": mirror, "dataset": _dataset_of(manifests),
        "training": {"ensemble": "the mean of the members' logits" + (", on each input and its mirror image"
                                                                      if mirror else ""),
                     "dense": all(m.get("training", {}).get("dense", False) for m in manifests)},
        "command": " ".join(["singulate ensemble --weights", *weights, *(["--mirror"] if mirror else []),
                             "--out", str(out)]),
        "commit": records.git_commit(), "torch": torch.__version__, "created": time.time(),
    }
    out.with_suffix(".json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest
