"""``singulate collect``: labelled push interactions for the Push-CNN, from trials in simulation
through the running stack (simrobot, perception, ranker, planner), on generated scenes of the
training object family only.

The collector runs the trial protocol itself (services/orchestrator/trial.py, referee stop on):
the ranker is ``random`` or ``cnn`` (the policy), every executed push is labelled from ground
truth (shared/push_cnn/labels.py) and stored with its push-centric input. Layout (docs/push_cnn.md):

  DIR/collection.json    policy, seed, encoding, label rules, one entry per sitting
  DIR/trials.jsonl       one trial record per generated scene (appended, fsynced)
  DIR/interactions.jsonl one line per labelled push (appended, fsynced, after its trial's arrays)
  DIR/inputs/NNNNN.npz   a trial's inputs: ``inputs`` uint8 (P, 64, 64), row p for its push p + 1
  DIR/frames/NNNNN.npz   the scene images they came from (shared/push_cnn/input.SceneImage), to re-encode
  DIR/scenes/NNNNN.json  the generated scene

Running it again with the same DIR continues with the next scene until N interactions are in.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import zenoh

from privileged.counterfactual import targets
from privileged.lookahead import LookaheadSettings, LookaheadThread, path_value
from privileged.pool import LabelPool, columns_of, proposals_of
from services.orchestrator.ports import Latest, ZenohPorts
from services.orchestrator.trial import PushOutcome, TrialSpec, run_trial
from services.perception.config import PerceptionConfig
from services.planner.core import CODES as PLANNER_CODES
from shared.client import RequestError, request, settings_in_use
from shared.keys import Keys
from shared.messages import (
    GROUND_TRUTH,
    LABEL_REPLY,
    LABEL_REQUEST,
    PHYSICS_STATE,
    PHYSICS_STATE_REQUEST,
    PLAN_REPLY,
    PLAN_REQUEST,
)
from shared.protocol import DEFAULT_POSITIVE_THRESHOLD, POSITIVE_THRESHOLD_ENV, positive_threshold
from shared.push_cnn.dense import (
    COLLECTION,
    CONVEX,
    CONVEX_VAL,
    INTERACTIONS,
    TRAIN_FAMILY,
    TRIALS,
    VALIDATION_ONLY,
    family_of,
)
from shared.push_cnn.input import ENCODING_VERSION, encode, scene_image
from shared.push_cnn.labels import (
    TOOL_PATH,
    LabelRules,
    collection_tool_path,
    label_push,
    pushed_object,
    rules_document,
)
from shared.scene import table_top_height
from shared.session import SessionConfig
from shared.settings import settings_from_mapping
from shared.wire import Body, WireError
from singulate import runs
from singulate.bench import ranker_env
from singulate.client import connect

log = logging.getLogger("singulate")

FORMAT = "singulate/collection"
VERSION = "1.0"
OBJECTS = (3, 8)          # objects per generated scene, uniform
CONVEX_OBJECTS = (2, 10)  # the same for the procedural convex families: piles of 2 to 10 (issue 35)
VALIDATION_SHARE = 0.2    # of the scenes (not of the pushes): held out by scene
NEED = ("simrobot", "perception", "ranker", "planner")
LABEL_TIMEOUT_S = 900.0   # s a lane's labeller may take over one frame (200 proposals on a busy host)


@dataclass
class CollectOptions:
    policy: str               # random | cnn
    interactions: int
    out: Path
    weights: str | None = None
    seed: int = 0
    dense: bool = False              # also label every proposal of every frame by counterfactual push
    max_pushes: int | None = None    # per scene (default: the trial's budget); fewer: more scenes
    workers: int | None = None       # counterfactual processes (default: the CPU count)
    verdicts: bool = False           # with dense: also the planner's verdict on each proposal of held-out scenes
    positive_threshold: float = field(default_factory=positive_threshold)   # read once, as the services do
    family: str = TRAIN_FAMILY       # or convex; val-shapes and convex-val: for validation only
    lookahead: bool = False          # with dense: also the look-ahead oracle's values (privileged/lookahead.py)
    lengths: tuple[float, ...] | None = None   # perception's push lengths (None: its own setting)
    objects: tuple[int, int] | None = None     # objects per scene, low and high (None: the family's default)
    lanes: bool = False              # spread the scenes over the lanes alive on the router (singulate/lane_collect.py)


FAILED_BITS = ("on_an_object", "singulated", "one_object_moved", "near_centre", "not_already_singulated")


def failed_bits(outcome: Body) -> int:
    """The criteria a counterfactual push failed, as bits (FAILED_BITS order, bit 0 first)."""
    return sum(1 << k for k, name in enumerate(FAILED_BITS) if name in outcome.get("failed", []))


def split_of(trial_id: str, split_seed: int = 0) -> str:
    """"val" for a fixed fifth of the scenes, by a hash of the trial id: the same scene is in the
    same split whatever else was collected. Every scene of val-shapes and convex-val is "val"."""
    if family_of(trial_id) in VALIDATION_ONLY:
        return "val"
    digest = hashlib.sha256(f"{split_seed}:{trial_id}".encode()).digest()
    return "val" if int.from_bytes(digest[:4], "little") / 2**32 < VALIDATION_SHARE else "train"


def objects_for(family: str, objects: tuple[int, int] | None = None) -> tuple[int, int]:
    """The range of objects per scene, both ends included: the one asked for, else the family's."""
    if objects is not None:
        return objects
    return CONVEX_OBJECTS if family in (CONVEX, CONVEX_VAL) else OBJECTS


def scene_for(index: int, seed: int, family: str = TRAIN_FAMILY, objects: tuple[int, int] | None = None) -> Body:
    from services.simrobot.scenegen import generate_scene

    rng = np.random.default_rng([seed, index])
    low, high = objects_for(family, objects)
    n = int(rng.integers(low, high + 1))
    return generate_scene(f"{family}-{seed}/{index:05d}", n, family, seed=1_000_000 * (seed + 1) + index)


def _check_collection(out: Path, options: CollectOptions) -> Body:
    path = out / COLLECTION
    wanted = {"format": FORMAT, "version": VERSION, "policy": options.policy, "weights": options.weights,
              "seed": options.seed, "encoding": ENCODING_VERSION, "object_family": options.family,
              "objects": list(objects_for(options.family, options.objects)), "label_rules": rules_document(),
              "dense": options.dense,
              "max_pushes": options.max_pushes, "verdicts": options.verdicts,
              "positive_threshold": options.positive_threshold,
              "counterfactual_tool_path": TOOL_PATH if options.dense else None,
              "lookahead": asdict(LookaheadSettings()) if options.lookahead else None}
    if path.exists():
        document = json.loads(path.read_text())
        defaults = {"dense": False, "max_pushes": None, "verdicts": False,   # collections made before these
                    "positive_threshold": DEFAULT_POSITIVE_THRESHOLD,
                    "counterfactual_tool_path": collection_tool_path(document), "lookahead": None}
        for key in ("policy", "weights", "seed", "encoding", "label_rules", "dense", "max_pushes", "verdicts",
                    "positive_threshold", "object_family", "counterfactual_tool_path", "lookahead"):
            have = document.get(key, defaults.get(key))
            if have != wanted[key]:
                raise ValueError(f"{out} was collected with {key} {have!r}, not {wanted[key]!r}: "
                                 f"use another --out")
        return document
    return wanted | {"sittings": []}


class Labeller:
    """Turns each executed push of a trial into a stored interaction."""

    def __init__(self, truth: Latest, specs: dict[str, Body], table_top: float, trial_id: str, index: int,
                 policy: str, dense: "DenseLabels | None" = None):
        self.truth, self.specs, self.table_top = truth, specs, table_top
        self.trial_id, self.index, self.policy = trial_id, index, policy
        self.dense = dense
        self.lines: list[Body] = []
        self.inputs: list[np.ndarray] = []
        self.scenes: dict[str, list[np.ndarray]] = {"segments": [], "grey": [], "pushed_grey": []}
        self.proposals: dict[str, list[np.ndarray]] = {name: [] for name in ("pixel", "angle", "segment", "length",
                                                                               "score")}
        self.pending: list[tuple[int, Callable[[], dict[str, np.ndarray]]]] = []
        if dense is not None:
            self.proposals |= {name: [] for name in dense.columns}

    def __call__(self, outcome: PushOutcome) -> None:
        f, p = outcome.observation.frame, outcome.observation.proposals
        props, k = p["proposals"], outcome.proposal
        labels = self.truth.wait(f["frame_id"], 30.0)["labels"]
        target, share = pushed_object(p["segments"], labels, int(props["segment"][k]), LabelRules().min_share)
        label = label_push(outcome.before, outcome.after, self.specs, self.table_top, target, props["start"][k],
                           props["direction"][k])
        table = p["table"]
        scene = scene_image(p["segments"], f["depth"], f["K"], f["T_base_camera"], table["normal"], table["offset"],
                            table["hull"])
        self.inputs.append(encode(scene, props["pixel"][k:k + 1], props["angle"][k:k + 1],
                                  props["segment"][k:k + 1])[0])
        self.scenes["segments"].append(scene.segments.astype(np.int16))
        self.scenes["grey"].append(scene.grey)
        self.scenes["pushed_grey"].append(scene.pushed_grey)
        for name in ("pixel", "angle", "segment", "length"):   # all of the frame's, to study its ranking later
            self.proposals[name].append(np.asarray(props[name]))
        self.proposals["score"].append(np.asarray(outcome.scores, np.float32))
        if self.dense is not None:   # labelled in the workers while the trial goes on; see finish()
            self.pending.append((k, self.dense.frame(f["frame_id"], p, labels, split_of(self.trial_id),
                                                     f.get("context"))))
        self.lines.append({
            "index": len(self.lines), "trial_id": self.trial_id, "scene_index": self.index, "push": outcome.push,
            "split": split_of(self.trial_id), "policy": self.policy, "frame_id": f["frame_id"],
            "input": {"file": f"inputs/{self.index:05d}.npz", "row": len(self.inputs) - 1},
            "proposal": {"index": k, "pixel": props["pixel"][k].tolist(), "angle": round(float(props["angle"][k]), 5),
                         "start": np.round(props["start"][k], 5).tolist(),
                         "direction": np.round(props["direction"][k], 5).tolist(),
                         "length": round(float(props["length"][k]), 4), "segment": int(props["segment"][k])},
            "score": round(float(outcome.scores[k]), 5), "proposals": len(props["angle"]),
            "executed": bool(outcome.executed.get("ok")), "segment_share": share, **label,
        })

    def renumber(self, first: int) -> None:
        """The lines' interaction indices from ``first``, the interactions stored before this
        scene (known once the scenes before it are stored: lanes finish them out of order)."""
        for k, line in enumerate(self.lines):
            line["index"] = first + k

    def finish(self) -> None:
        """Waits for the frames' dense labels and adds them, in push order, to the columns and lines."""
        for line, (k, outcome) in zip(self.lines, self.pending):
            columns = outcome()
            for name, values in columns.items():
                self.proposals[name].append(values)
            line |= {"dense": {"proposals": len(columns["label"]), "positives": int(columns["label"].sum())},
                     "counterfactual_label": bool(columns["label"][k])}
        self.pending = []

    def write(self, out: Path) -> None:
        """The trial's arrays first (atomically), then its lines: a line never names a missing file."""
        self.finish()
        if not self.lines:
            return
        counts = [len(a) for a in self.proposals["angle"]]
        _save(out / "frames" / f"{self.index:05d}.npz", {name: np.stack(a) for name, a in self.scenes.items()}
              | {f"proposal_{name}": np.concatenate(a) for name, a in self.proposals.items()}
              | {"proposal_offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)})
        _save(out / "inputs" / f"{self.index:05d}.npz", {"inputs": np.stack(self.inputs)})
        runs.ResultsLog(out / INTERACTIONS).extend(self.lines)


DENSE_COLUMNS = ("label", "failed", "off_table", "others_moved", "blocked", "value")


# a proposal's planner verdict in a dense frame: its index here (255: not asked)
VERDICTS = ("plan", *PLANNER_CODES, "no_plan")
NOT_ASKED = 255


class LocalLabels:
    """A frame's proposals labelled in this process's workers, from the lane's physics state."""

    def __init__(self, session: zenoh.Session, keys: Keys, pool: LabelPool):
        self.session, self.keys, self.pool = session, keys, pool

    def physx(self, frame_id: str) -> bytes:
        state = request(self.session, self.keys.ground_truth_state, PHYSICS_STATE_REQUEST, {"frame_id": frame_id},
                        PHYSICS_STATE, timeout=30.0)
        return state["physx"].tobytes()

    def submit(self, frame_id: str, scene: Body, proposals: list, aims: list[int | None]) -> Callable[[], list[Body]]:
        return self.pool.submit(scene["name"], scene, self.physx(frame_id), proposals, aims, later=False)


class RemoteLabels:
    """A frame's proposals labelled by the lane's labeller (privileged/labeller.py), asked on a
    thread while the trial goes on; where it fails, by this process's workers instead."""

    def __init__(self, session: zenoh.Session, keys: Keys, fallback: LocalLabels):
        self.session, self.keys, self.fallback = session, keys, fallback
        self.asking = ThreadPoolExecutor(max_workers=4, thread_name_prefix=f"label-{keys.namespace}")

    def submit(self, frame_id: str, scene: Body, proposals: list, aims: list[int | None]) -> Callable[[], list[Body]]:
        body = {"frame_id": frame_id, "targets": np.array([-1 if a is None else a for a in aims], np.int32),
                "later": False, "proposals": columns_of(proposals)}
        asked = self.asking.submit(request, self.session, self.keys.ground_truth_label, LABEL_REQUEST, body,
                                   LABEL_REPLY, timeout=LABEL_TIMEOUT_S)

        def outcomes() -> list[Body]:
            try:
                return asked.result()["outcomes"]
            except (RequestError, WireError) as exc:
                log.warning("the labeller of %s failed on frame %s (%s): labelled here instead",
                            self.keys.namespace, frame_id, exc)
                return self.fallback.submit(frame_id, scene, proposals, aims)()
        return outcomes

    def close(self) -> None:
        self.asking.shutdown(wait=False, cancel_futures=True)


class DenseLabels:
    """Every proposal of a frame labelled by counterfactual push from simrobot's physics state of
    that frame (privileged/counterfactual.py), as columns for the frame's npz; by ``labels`` (this
    process's workers, or the lane's labeller); with ``verdicts``, also the planner's verdict on
    each proposal alone, on the frames of held-out scenes; with ``lookahead`` (a ``Lookahead`` on
    its own thread, on this process's workers), the look-ahead oracle's values too."""

    def __init__(self, session: zenoh.Session, keys: Keys, scene: Body, labels: "LocalLabels | RemoteLabels",
                 verdicts: bool = False, lookahead: "LookaheadThread | None" = None):
        self.session, self.keys, self.scene, self.labels, self.verdicts = session, keys, scene, labels, verdicts
        self.lookahead = lookahead
        self.columns = DENSE_COLUMNS + (("verdict",) if verdicts else ()) + (("lookahead",) if lookahead else ())

    def frame(self, frame_id: str, seen: Body, labels: np.ndarray, split: str,
              context: Body | None = None) -> Callable[[], dict[str, np.ndarray]]:
        """Starts labelling the frame (its state is fetched now), asks the planner where wanted; the
        returned call waits for the columns."""
        proposals = proposals_of(seen["proposals"])
        aims = targets(proposals, seen["segments"], labels)
        if self.lookahead is not None:
            physx = self.labels.physx(frame_id)   # only ever local: collect refuses --lookahead with --lanes
            looked = self.lookahead.submit(self.scene, physx, proposals, aims, context or {})
            pending = lambda: looked.result().first   # noqa: E731
        else:
            pending = self.labels.submit(frame_id, self.scene, proposals, aims)
        verdicts = None
        if self.verdicts:   # while the workers label
            verdicts = self.planner_verdicts(seen) if split == "val" else np.full(len(proposals), NOT_ASKED, np.uint8)
        n = len(self.scene["objects"])

        def columns() -> dict[str, np.ndarray]:
            outcomes = pending()
            out = {"label": np.array([bool(o["label"]) for o in outcomes], np.uint8),
                   "failed": np.array([failed_bits(o) for o in outcomes], np.uint8),
                   "off_table": np.array([len(o["off_table"]) for o in outcomes], np.uint8),
                   "others_moved": np.array([len(o.get("others_moved", [])) for o in outcomes], np.uint8),
                   "blocked": np.array([len(o.get("blocked", [])) for o in outcomes], np.uint8),
                   "value": np.array([path_value(o, n) for o in outcomes], np.float32)}
            if self.lookahead is not None:   # the look-ahead oracle's score where it looked past the push, else NaN
                done = looked.result()
                out["lookahead"] = np.where(np.isnan(done.values), np.nan, done.scores).astype(np.float32)
            return out | ({"verdict": verdicts} if verdicts is not None else {})
        return columns

    def planner_verdicts(self, seen: Body) -> np.ndarray:
        """Each proposal asked of the planner alone (the only positive score, one attempt)."""
        columns = {name: seen["proposals"][name] for name in ("start", "direction", "length")}
        out = np.full(len(columns["length"]), NOT_ASKED, np.uint8)
        for i in range(len(out)):
            scores = np.zeros(len(out))
            scores[i] = 1.0
            reply = request(self.session, self.keys.plan, PLAN_REQUEST,
                            {"frame_id": seen["frame_id"], "table": seen["table"], "proposals": columns,
                             "scores": scores, "max_attempts": 1}, PLAN_REPLY, timeout=120.0)
            code = "plan" if reply["ok"] else next((a.get("code") for a in reply["attempts"] if a.get("code")),
                                                   "no_plan")
            out[i] = VERDICTS.index(code) if code in VERDICTS else VERDICTS.index("no_plan")
        return out


def perception_settings(session: zenoh.Session, keys: Keys) -> PerceptionConfig:
    """The settings the stack's perception runs with (the look-ahead sees as it does)."""
    found = settings_in_use(session, keys, ["perception"])["perception"]
    if "error" in found:
        raise RuntimeError(f"--lookahead needs perception's settings (NS/config/perception): {found['error']}")
    return settings_from_mapping(PerceptionConfig, found["settings"], "perception")


def _save(target: Path, arrays: dict[str, np.ndarray]) -> None:
    partial = target.with_name(target.stem + ".partial.npz")
    np.savez_compressed(partial, **arrays)
    os.replace(partial, target)


def collect(config: SessionConfig, options: CollectOptions) -> Body:
    """Collect until ``options.interactions`` interactions are stored; returns the sitting's figures."""
    out = options.out
    (out / "inputs").mkdir(parents=True, exist_ok=True)
    (out / "scenes").mkdir(exist_ok=True)
    (out / "frames").mkdir(exist_ok=True)
    document = _check_collection(out, options)
    interactions = runs.ResultsLog(out / INTERACTIONS).records()
    trials = runs.ResultsLog(out / TRIALS)
    have = len(interactions)
    if have >= options.interactions:
        print(f"{out}: {have} interactions already, nothing to collect", flush=True)
        return {"interactions": have, "collected": 0}
    # the next scene: after every scene with a record or with stored pushes (a crash may come
    # between the two), so that no scene's pushes are stored twice
    index = max([len(trials.records())] + [line["scene_index"] + 1 for line in interactions])
    print(f"{out}: {have} interactions from {index} scenes; collecting {options.interactions - have} more",
          flush=True)
    sitting = {"started": time.time(), "commit": runs.git_commit(), "interactions_before": have}
    document["sittings"].append(sitting)
    (out / COLLECTION).write_text(json.dumps(document, indent=1) + "\n")
    began = time.perf_counter()
    pool = LabelPool(options.workers) if options.dense else None
    store = SceneStore(out, trials, document, sitting, began, have, options.interactions)
    try:
        if options.lanes:
            from singulate.lane_collect import collect_on_lanes

            collect_on_lanes(config, options, store, pool, index)
        else:
            _collect_here(config, options, store, pool, index)
    finally:
        store.join()
        if pool is not None:
            pool.close()
    sitting.update(_figures(store.collected, store.positives, began, have) | {"finished": time.time()})
    (out / COLLECTION).write_text(json.dumps(document, indent=1) + "\n")
    return sitting


def collect_differences(settings: dict, options: CollectOptions) -> list[str]:
    """What a stack (settings_in_use) runs otherwise than the collection asks: its ranker, the
    policy's weights, perception's push lengths."""
    from singulate.bench import stack_differences

    found = stack_differences(settings, options.lengths, None)
    ranker = settings.get("ranker", {}).get("settings", {})
    if ranker.get("impl") != options.policy:   # the policy is the ranker's name: random or cnn
        found.append(f"ranker {ranker.get('impl')!r} (not {options.policy!r})")
    elif options.policy == "cnn" and ranker.get("weights") != options.weights:
        found.append(f"ranker weights {ranker.get('weights')!r} (not {options.weights!r})")
    return found


def new_labeller(truth: Latest, scene: Body, index: int, options: CollectOptions,
                 dense: "DenseLabels | None") -> "Labeller":
    return Labeller(truth, {o["name"]: o for o in scene["objects"]}, table_top_height(scene), scene["name"], index,
                    options.policy, dense)


def _collect_here(config: SessionConfig, options: CollectOptions, store: "SceneStore", pool: LabelPool | None,
                  index: int) -> None:
    """One stack's scenes in order (a private one where none runs), until enough are stored."""
    # the planner plans only proposals at or above the threshold: the stack's services get the collector's
    env = ranker_env(options.policy, options.weights, options.lengths) | {POSITIVE_THRESHOLD_ENV:
                                                                  repr(options.positive_threshold)}
    with connect(config, NEED, env=env) as session:
        differences = collect_differences(settings_in_use(session, config.keys, ("ranker", "perception")), options)
        if differences:   # a running stack joined: its pushes would not be the policy's
            raise ValueError(f"the stack on {config.namespace} runs {'; '.join(differences)}: start it with "
                             "`singulate up --ranker R --weights W`, or on a free namespace collect starts its own")
        ports = ZenohPorts(session, config.keys)
        truth = Latest(session, config.keys.ground_truth_frame, GROUND_TRUTH)
        labels = LocalLabels(session, config.keys, pool) if pool is not None else None
        lookahead = LookaheadThread(pool, perception_settings(session, config.keys)) if options.lookahead else None
        try:
            while store.have + store.collected < options.interactions:
                scene = scene_for(index, options.seed, options.family, options.objects)
                dense = DenseLabels(session, config.keys, scene, labels, options.verdicts, lookahead) \
                    if labels is not None else None
                labeller = new_labeller(truth, scene, index, options, dense)
                store.after(labeller, collect_scene(ports, scene, index, options, labeller))
                index += 1
        finally:
            store.join()   # the last scene's labels, while the session is open
            truth.close()
            ports.close()
            if lookahead is not None:
                lookahead.close()


def collect_scene(ports: ZenohPorts, scene: Body, index: int, options: CollectOptions, labeller: Labeller) -> Body:
    """One scene's trial, its pushes labelled (dense labels may still be under way); returns its record."""
    (options.out / "scenes" / f"{index:05d}.json").write_text(json.dumps(scene) + "\n")
    record = run_trial(ports, TrialSpec(trial_id=scene["name"], scene=scene, experiment="collect",
                                        method=options.policy, step=1000 * index, seed=options.seed,
                                        max_pushes=options.max_pushes, positive_threshold=options.positive_threshold),
                       on_push=labeller)
    if record["termination"] == "aborted":   # the pushes before it are whole: kept
        log.error("scene %s aborted after %d pushes: %s (the next scene follows)", scene["name"],
                  record["pushes"], record["reason"])
    record["ranker"] = dict(ports.ranker)   # the policy that answered, with its weights' sha256
    record["interactions"] = len(labeller.lines)
    return record


class SceneStore:
    """Writes each scene on a thread of its own, in scene order: its frame's dense labels finish in the
    workers while the next scene's trial runs. A scene counts as collected once its record is written;
    ``collected`` and ``positives`` count the interactions handed over so far."""

    def __init__(self, out: Path, trials: runs.ResultsLog, document: Body, sitting: Body, began: float, have: int,
                 wanted: int):
        self.out, self.trials, self.document, self.sitting = out, trials, document, sitting
        self.began, self.have, self.wanted = began, have, wanted
        self.collected = self.positives = 0
        self.thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def after(self, labeller: "Labeller", record: Body) -> None:
        """Hands a finished scene over (in scene order): its lines take the next interaction indices."""
        labeller.renumber(self.have + self.collected)
        self.collected += len(labeller.lines)
        self.positives += sum(line["label"] for line in labeller.lines)
        self.join()
        self.thread = threading.Thread(target=self._write, args=(labeller, record, self.collected, self.positives))
        self.thread.start()

    def join(self) -> None:
        if self.thread is not None:
            self.thread.join()
            self.thread = None
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def _write(self, labeller: "Labeller", record: Body, collected: int, positives: int) -> None:
        try:
            labeller.write(self.out)
            self.trials.append(record)
            sys.stderr.write(f"{record['trial_id']}: {record['termination']} after {record['pushes']} pushes, "
                             f"{sum(line['label'] for line in labeller.lines)} positive; {self.have + collected}/"
                             f"{self.wanted} interactions, {collected / _minutes(self.began):.1f} per minute\n")
            self.sitting.update(_figures(collected, positives, self.began, self.have) | {"ranker": record["ranker"]})
            (self.out / COLLECTION).write_text(json.dumps(self.document, indent=1) + "\n")
        except BaseException as exc:   # raised again on the collector's thread at the next join
            self.error = exc


def _minutes(began: float) -> float:
    return max((time.perf_counter() - began) / 60.0, 1e-9)


def _figures(collected: int, positives: int, began: float, have: int) -> Body:
    minutes = (time.perf_counter() - began) / 60.0
    return {"collected": collected, "positives": positives, "minutes": round(minutes, 2),
            "interactions_per_minute": round(collected / max(minutes, 1e-9), 2), "interactions": have + collected}
