"""Dense data sets (``singulate collect --dense``): every proposal of every frame, with its
counterfactual label, re-encoded from the frame's stored images; and the data set's manifest.

The manifest's ``sha256`` covers the contents that make the data, in this order: for each
directory as given, for each scene by index, ``frames/NNNNN.npz`` then ``inputs/NNNNN.npz``, each
array by name in sorted order as name, dtype, shape and raw bytes; then each interaction's
``label`` and ``counterfactual_label`` in file order. Bookkeeping (collection.json, trials.jsonl,
frame ids, timings) is left out, so two collections with the same seed have the same hash.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Mapping, NamedTuple

import numpy as np

from shared import records
from shared.protocol import DEFAULT_POSITIVE_THRESHOLD
from shared.push_cnn.input import INPUT_SIZE, LEGACY_LENGTH, SceneImage, encode
from shared.push_cnn.labels import collection_tool_path
from shared.wire import Body

if TYPE_CHECKING:
    from shared.push_cnn.training import Dataset

MANIFEST_FORMAT = "singulate/dataset_manifest"
# a collection's files (docs/push_cnn.md, Data): written by singulate collect, read here
INTERACTIONS, TRIALS, COLLECTION = "interactions.jsonl", "trials.jsonl", "collection.json"
TRAIN_FAMILY, HELD_OUT_SHAPES = "train", "val-shapes"   # object families a collection can label


CONVEX, CONVEX_VAL = "convex", "convex-val"   # procedural convex objects (shared/shapes.py, issue 35)
FAMILIES = (TRAIN_FAMILY, HELD_OUT_SHAPES, CONVEX, CONVEX_VAL)
VALIDATION_ONLY = (HELD_OUT_SHAPES, CONVEX_VAL)   # every scene of these is held out, none trained on


def family_of(trial_id: str) -> str:
    """A collected scene's object family, from its name (``train-S/NNNNN``, ``val-shapes-S/NNNNN``,
    ``convex-S/NNNNN``, ``convex-val-S/NNNNN``; the longest family that prefixes it)."""
    found = [f for f in FAMILIES if trial_id.startswith(f"{f}-")]
    return max(found, key=len) if found else TRAIN_FAMILY


class DenseFrame(NamedTuple):
    line: Body                      # the interaction line
    inputs: np.ndarray              # (P, 64, 64) uint8, re-encoded from the frame's images
    labels: np.ndarray              # (P,) uint8 counterfactual labels
    verdicts: np.ndarray | None     # (P,) uint8 planner verdicts (255: not asked), None without --verdicts
    scores: np.ndarray              # (P,) the collecting ranker's scores
    values: np.ndarray | None = None  # (P,) float32 proposal_value (the one-push oracle's), None before push lengths
    lengths: np.ndarray | None = None  # (P,) float32 push lengths in m (proposal_length; see frame_lengths)
    blocked: np.ndarray | None = None  # (P,) uint8 proposal_blocked (collections since push lengths), else None


def frames_of(lines: list[Body]) -> np.ndarray:
    """(N,) the index of each row's frame (its trial and push; rows of load_dense_data's ``lines``),
    in order of first appearance."""
    keys: dict[tuple, int] = {}
    return np.array([keys.setdefault((line["trial_id"], line["push"]), len(keys)) for line in lines], np.int64)


def dense_frames(directory: Path, limit: int | None = None) -> Iterator[DenseFrame]:
    """Each labelled frame (of the first ``limit`` interactions only, where given)."""
    lines = records.ResultsLog(directory / INTERACTIONS).records()[:limit]
    by_scene: dict[int, list[Body]] = {}
    for line in lines:
        by_scene.setdefault(line["scene_index"], []).append(line)
    for index in sorted(by_scene):
        path = directory / "frames" / f"{index:05d}.npz"
        with np.load(path) as npz:
            if "proposal_label" not in npz.files:
                raise ValueError(f"{path}: no dense labels (collected without --dense)")
            arrays = {name: npz[name] for name in npz.files}
        offsets = arrays["proposal_offsets"]
        for row, line in enumerate(sorted(by_scene[index], key=lambda x: x["push"])):
            rows = slice(int(offsets[row]), int(offsets[row + 1]))
            scene = SceneImage(arrays["segments"][row].astype(np.int32), arrays["grey"][row],
                               arrays["pushed_grey"][row])
            inputs = encode(scene, arrays["proposal_pixel"][rows], arrays["proposal_angle"][rows],
                            arrays["proposal_segment"][rows])
            verdicts = arrays["proposal_verdict"][rows] if "proposal_verdict" in arrays else None
            values = arrays["proposal_value"][rows] if "proposal_value" in arrays else None
            blocked = arrays["proposal_blocked"][rows] if "proposal_blocked" in arrays else None
            yield DenseFrame(line, inputs, frame_labels(arrays, rows), verdicts, arrays["proposal_score"][rows],
                             values, frame_lengths(arrays, rows), blocked)


def frame_labels(arrays: Mapping[str, np.ndarray], rows: slice) -> np.ndarray:
    """A frame's labels as training and validation read them: positive by the four criteria,
    and not ``blocked`` (collections since push lengths store it): a push no gripper can make
    singulates nothing, whatever the kinematic probe, which shoved the object aside, found. In
    the 7-10-object piles of data/convex-val-f9m, 702 of its 1,661 positives were blocked."""
    labels = arrays["proposal_label"][rows]
    if "proposal_blocked" in arrays:
        labels = (labels > 0) & (arrays["proposal_blocked"][rows] == 0)
    return labels.astype(np.uint8)


def frame_lengths(arrays: dict[str, np.ndarray], rows: slice) -> np.ndarray | None:
    """A frame's push lengths: ``proposal_length`` where stored; LEGACY_LENGTH for collections
    made before push lengths (no ``proposal_value``: they pushed nothing else); None for the
    push-length collections made before the column, whose lengths cannot be told apart."""
    if "proposal_length" in arrays:
        return arrays["proposal_length"][rows].astype(np.float32)
    if "proposal_value" not in arrays:
        return np.full(rows.stop - rows.start, LEGACY_LENGTH, np.float32)
    return None


def _hash_arrays(digest: Any, path: Path) -> None:
    with np.load(path) as npz:
        for name in sorted(npz.files):
            a = np.ascontiguousarray(npz[name])
            digest.update(f"{name}|{a.dtype.str}|{a.shape}".encode())
            digest.update(a.tobytes())


def manifest(directories: list[Path], limit: int | None = None) -> Body:
    """The data set's hash (see the module's docstring), counts and positive rates; ``limit``:
    the first N interactions of each directory (a collection that went on after a training)."""
    digest = hashlib.sha256()
    counts = {"scenes": 0, "frames": 0, "proposals": 0, "positives": 0, "executed": 0, "executed_positives": 0,
              "counterfactual_agree": 0, "val_frames": 0}
    sources = []
    for directory in directories:
        lines = records.ResultsLog(directory / INTERACTIONS).records()[:limit]
        scenes = sorted({line["scene_index"] for line in lines})
        for index in scenes:
            for folder in ("frames", "inputs"):
                _hash_arrays(digest, directory / folder / f"{index:05d}.npz")
        for line in lines:
            digest.update(f"{int(line['label'])}{int(line.get('counterfactual_label', False))}".encode())
            dense = line.get("dense", {})
            counts["frames"] += 1
            counts["proposals"] += dense.get("proposals", 0)
            counts["positives"] += dense.get("positives", 0)
            counts["executed"] += 1
            counts["executed_positives"] += bool(line["label"])
            counts["counterfactual_agree"] += bool(line["label"]) == bool(line.get("counterfactual_label"))
            counts["val_frames"] += line["split"] == "val"
        counts["scenes"] += len(scenes)
        document = json.loads((directory / COLLECTION).read_text())
        sources.append({"directory": str(directory), "policy": document["policy"], "seed": document["seed"],
                        "dense": document.get("dense", False), "max_pushes": document.get("max_pushes"),
                        "object_family": document.get("object_family", TRAIN_FAMILY),
                        "positive_threshold": document.get("positive_threshold", DEFAULT_POSITIVE_THRESHOLD),
                        "counterfactual_tool_path": collection_tool_path(document)})
    counts["positive_rate"] = round(counts["positives"] / max(counts["proposals"], 1), 4)
    counts["executed_positive_rate"] = round(counts["executed_positives"] / max(counts["executed"], 1), 4)
    return {"format": MANIFEST_FORMAT, "version": "1.0", "sha256": digest.hexdigest(), "sources": sources,
            "limit": limit, "counts": counts, "hash_order": __doc__.split("\n\n")[1].replace("\n", " ")}


def pile_size(directory: Path, scene_index: int) -> int | None:
    """How many objects a collected scene starts with (its ``scenes/NNNNN.json``), None without the file."""
    path = directory / "scenes" / f"{scene_index:05d}.json"
    return len(json.loads(path.read_text())["objects"]) if path.is_file() else None


class InputStore:
    """Where a data set's inputs go as they are encoded: memory, or (``stream``) a file of raw
    rows that becomes a read-only memory map, so that a data set larger than memory trains from
    the page cache a batch at a time (``singulate train --stream``)."""

    def __init__(self, stream: Path | None = None):
        self.stream, self.rows, self.shape = stream, 0, (INPUT_SIZE, INPUT_SIZE)
        self._parts: list[np.ndarray] = []
        self._file = None
        if stream is not None:
            stream.parent.mkdir(parents=True, exist_ok=True)
            self._file = stream.open("wb")

    def add(self, inputs: np.ndarray) -> None:
        inputs = np.ascontiguousarray(inputs, np.uint8)
        self.rows += len(inputs)
        if self._file is None:
            self._parts.append(inputs)
        else:
            self._file.write(inputs.tobytes())

    def array(self) -> np.ndarray:
        """(N, 64, 64) uint8: in memory, or a memory map of the stream file."""
        if self._file is None:
            return np.concatenate(self._parts) if self._parts else np.zeros((0, *self.shape), np.uint8)
        self._file.close()
        if self.rows == 0:
            return np.zeros((0, *self.shape), np.uint8)
        return np.memmap(self.stream, np.uint8, "r", shape=(self.rows, *self.shape))


def dense_rows(directories: list[Path], limit: int | None = None) -> int:
    """How many proposals the dense data set of ``directories`` holds, by its interaction lines
    (0 for lines without a ``dense`` count: collections before it)."""
    return sum(line.get("dense", {}).get("proposals", 0)
               for directory in directories for line in records.ResultsLog(directory / INTERACTIONS).records()[:limit])


def load_dense_data(directories: list[Path], limit: int | None = None, stream: Path | None = None) -> "Dataset":
    """Every proposal of every labelled frame as a training set (shared/push_cnn/training.Dataset); its
    digest is the data set manifest's. ``values``: each proposal's ``proposal_value``, NaN for the
    frames of collections made before push lengths (none stored). ``stream``: the inputs go to
    this file and come back memory-mapped (``InputStore``), not held in memory."""
    from shared.push_cnn.training import Dataset

    store = InputStore(stream)
    labels, values, lengths, lines, per_directory = [], [], [], [], []
    for directory in directories:
        frames = positives = 0
        sizes: dict[int, int | None] = {}
        for frame in dense_frames(directory, limit):
            line, y, verdicts = frame.line, frame.labels, frame.verdicts
            if line["scene_index"] not in sizes:
                sizes[line["scene_index"]] = pile_size(directory, line["scene_index"])
            objects = sizes[line["scene_index"]]
            store.add(frame.inputs)
            labels.append(y)
            values.append(np.full(len(y), np.nan, np.float32) if frame.values is None else frame.values)
            lengths.append(np.full(len(y), np.nan, np.float32) if frame.lengths is None else frame.lengths)
            executed = line["proposal"]["index"]
            lines += [{"trial_id": line["trial_id"], "split": line["split"], "push": line["push"],
                       "proposal": k, "executed": k == executed, "executed_label": bool(line["label"]),
                       "verdict": None if verdicts is None else int(verdicts[k]), "objects": objects}
                      for k in range(len(y))]
            frames += 1
            positives += int(y.sum())
        n = sum(len(y) for y in labels) - sum(d["used"] for d in per_directory)
        per_directory.append({"directory": str(directory), "frames": frames, "interactions": n, "used": n,
                              "positives": positives, "positive_rate": round(positives / max(n, 1), 4),
                              "policy": json.loads((directory / COLLECTION).read_text())["policy"], "dense": True})
    label_array = np.concatenate(labels).astype(np.float32)
    return Dataset(store.array(), label_array, np.array([line["split"] for line in lines]),
                   lines, manifest(directories, limit)["sha256"], per_directory,
                   np.concatenate(values).astype(np.float32), np.concatenate(lengths).astype(np.float32))
