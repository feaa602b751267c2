"""Ranker implementations behind one contract, in a registry (ManiSkill-style: a name, a class).

A ranker gets a decoded ``singulate/rank_request`` body and returns one score in [0, 1] per
proposal. It may keep state per trial (the baseline's push history); the request's ``trial``
field says which trial and which push it is. Add an implementation with ``@register("name")``.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import numpy as np

from services.ranker import baseline as bl
from services.ranker.config import CLEARANCE_MODES
from shared.push_cnn.clearance import blocked
from shared.seeding import request_seed
from shared.wire import Body

log = logging.getLogger("ranker")


@dataclass(frozen=True)
class RankerOptions:
    weights: str | None = None   # a learned ranker's weight file
    seed: int = 0
    clearance: str = "auto"      # a learned ranker's clearance check: one of CLEARANCE_MODES


class Ranker:
    name = "ranker"
    weights_sha256: str | None = None
    decision_threshold: float | None = None   # a learned ranker's: the probability its score 0.5 stands for
    clearance_check: bool | None = None       # a learned ranker's: crowded pre-push points score 0

    def __init__(self, options: RankerOptions):
        self.options = options

    def rank(self, request: Body) -> np.ndarray:
        raise NotImplementedError


RANKERS: dict[str, Callable[[RankerOptions], Ranker]] = {}


def register(name: str) -> Callable[[type[Ranker]], type[Ranker]]:
    def add(cls: type[Ranker]) -> type[Ranker]:
        cls.name = name
        RANKERS[name] = cls
        return cls
    return add


def make_ranker(name: str, options: RankerOptions | None = None) -> Ranker:
    if name not in RANKERS:
        raise ValueError(f"unknown ranker {name!r}: choose one of {sorted(RANKERS)}")
    return RANKERS[name](options or RankerOptions())


@register("random")
class RandomRanker(Ranker):
    """Uniform scores: the floor every method should beat. Seeded by the run's seed, the trial and
    the push (shared/seeding.py), so a trial's scores repeat."""

    def rank(self, request: Body) -> np.ndarray:
        rng = np.random.default_rng(request_seed(self.options.seed, request["trial"], None, "random-ranker"))
        return rng.random(len(request["proposals"]["angle"]))


@dataclass
class _Seen:
    """What the baseline remembers of one frame of a trial."""
    segments: dict[int, bl.Segment]
    counts: dict[int, int]
    proposal_segment: np.ndarray
    proposal_shift: np.ndarray     # (m, 3) direction * length


TRIALS_KEPT = 16


@register("baseline")
class BaselineRanker(Ranker):
    """The paper's "free space + tracking" (services/ranker/baseline.py)."""

    def __init__(self, options: RankerOptions):
        super().__init__(options)
        self._trials: OrderedDict[str, dict[str, _Seen]] = OrderedDict()  # trial id -> frame id -> seen

    def features(self, request: Body) -> tuple[np.ndarray, np.ndarray]:
        """(f_s, f_h) per proposal; remembers the frame for the trial's next push."""
        table, p = request["table"], request["proposals"]
        plane = bl.plane_frame(table["normal"], table["offset"])
        current = bl.describe_segments(request["depth"], request["K"], request["T_base_camera"],
                                       request["segments"], plane)
        counts = self._history(request, current, plane)
        shift = p["direction"] * p["length"][:, None]
        f_s = bl.free_space(current, p["segment"], p["direction"], p["length"], plane)
        f_h = bl.history_feature(p["segment"], counts)
        frames = self._trials.setdefault(request["trial"]["trial_id"], OrderedDict())
        self._trials.move_to_end(request["trial"]["trial_id"])
        frames[request["frame_id"]] = _Seen(current, counts, p["segment"].copy(), shift)
        while len(frames) > 4:
            frames.popitem(last=False)
        while len(self._trials) > TRIALS_KEPT:
            self._trials.popitem(last=False)
        return f_s, f_h

    def rank(self, request: Body) -> np.ndarray:
        return bl.baseline_scores(*self.features(request))

    def _history(self, request: Body, current: dict[int, bl.Segment], plane: bl.PlaneFrame) -> dict[int, int]:
        trial = request["trial"]
        previous = trial.get("previous")
        if trial["push"] == 0 or previous is None:
            return {}
        seen = self._trials.get(trial["trial_id"], {}).get(previous["frame_id"])
        if seen is None:
            log.warning("trial %s push %d: frame %s of the previous push was never ranked here: "
                        "push history starts afresh", trial["trial_id"], trial["push"], previous["frame_id"])
            return {}
        k = previous["proposal"]
        if k >= len(seen.proposal_segment):
            log.warning("trial %s: previous proposal %d is not among the %d of frame %s: history kept, "
                        "last push not counted", trial["trial_id"], k, len(seen.proposal_segment),
                        previous["frame_id"])
            return bl.carry_history(seen.segments, seen.counts, None, None, current, plane)
        return bl.carry_history(seen.segments, seen.counts, int(seen.proposal_segment[k]), seen.proposal_shift[k],
                                current, plane)


PRIOR_LIMITS = (0.001, 0.999)


@register("cnn")
class CnnRanker(Ranker):
    """The Push-CNN (shared/push_cnn/network.py): every proposal's push-centric input (shared/push_cnn/input.py)
    built in one step, all scored in one forward pass. ``--weights vanilla|aggregated|PATH``.

    The score is the network's probability p corrected by the weights' decision threshold t:
    s = p (1 - t) / (p (1 - t) + (1 - p) t), monotone in p, so the order is p's, and a proposal is
    positive (s >= 0.5) exactly when p >= t. t is the stop threshold chosen on held-out data
    (the manifest's ``stop``, shared/push_cnn/validation.py), else the training set's positive rate
    pi: then s is the probability had positives and negatives been equally common.

    The clearance check (shared/push_cnn/clearance.py) scores 0 every proposal whose gripper
    would have to stand where another object's surface is seen. Weights learnt from executed
    pushes only know p(singulate | executed), so for them it is on. Weights learnt from dense
    counterfactual labels (manifest ``training.dense``) saw every proposal, crowded or not, and
    the planner's own verdict decides what can be executed (it tries the next positive): for them
    it is off. On held-out frames with planner verdicts, half the singulating proposals it zeroed
    had a plan (docs/results/learned_ranker.md). ``clearance`` "on" or "off" overrides.
    """

    TOP_LOGGED = 8

    def __init__(self, options: RankerOptions):
        super().__init__(options)
        # torch is only needed by this ranker
        from shared.push_cnn.network import DEFAULT_WEIGHTS, decision_threshold, load_network

        self.net, self.weights_sha256, self.manifest = load_network(options.weights or DEFAULT_WEIGHTS)
        rate = decision_threshold(self.manifest)
        self.decision_threshold = min(max(rate, PRIOR_LIMITS[0]), PRIOR_LIMITS[1])
        if self.decision_threshold != rate:   # a data set of one class: the scores are of little use
            log.warning("weights %s have a decision threshold of %.3f on p: scores corrected as for %.3f",
                        options.weights, rate, self.decision_threshold)
        self.clearance_check = wants_clearance_check(options.clearance, self.manifest)
        self.last_inputs: tuple[np.ndarray, np.ndarray] | None = None   # (top inputs, their scores)
        log.info("cnn weights %s (sha256 %s..., %d interactions, positive when p >= %.4f, clearance check %s)",
                 options.weights or DEFAULT_WEIGHTS, self.weights_sha256[:12], self.manifest["dataset"]["interactions"],
                 self.decision_threshold, "on" if self.clearance_check else "off")

    def rank(self, request: Body) -> np.ndarray:
        from shared.push_cnn.input import encode_frame
        from shared.push_cnn.network import probabilities, takes_length

        # a handle's proposals of each length share one input image: encoded once; a network that
        # sees no push length (push-cnn-1) gives them one score, push-cnn-2 reads each one's length
        columns, inverse = one_per_handle(request["proposals"])
        images = encode_frame(request["segments"], request["depth"], request["K"], request["T_base_camera"],
                              request["table"], columns)
        if takes_length(self.net):
            images = images[inverse]
            p = probabilities(self.net, images, np.asarray(request["proposals"]["length"], np.float32))
            scores = balanced(p, self.decision_threshold)
        else:
            scores = balanced(probabilities(self.net, images), self.decision_threshold)[inverse]
            images = images[inverse]
        if self.clearance_check:
            scores[blocked(request["depth"], request["K"], request["T_base_camera"], request["segments"],
                           request["table"], request["proposals"])] = 0.0
        top = np.argsort(-scores)[:self.TOP_LOGGED]
        self.last_inputs = (images[top], scores[top])
        return scores


HANDLE_COLUMNS = ("pixel", "angle", "start", "direction", "segment")   # what a handle's lengths share


def one_per_handle(proposals: Body) -> tuple[Body, np.ndarray]:
    """The proposals' columns with one row per handle (the first of its lengths), and for each
    proposal the row of its handle: proposals equal in every column but ``length``."""
    n = len(proposals["angle"])
    if n == 0:
        return proposals, np.zeros(0, np.int64)
    keys = np.column_stack([np.asarray(proposals[name], np.float64).reshape(n, -1) for name in HANDLE_COLUMNS])
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")   # the handles in proposal order
    rows = first[order]
    where = np.empty(len(order), np.int64)
    where[order] = np.arange(len(order))
    return {name: np.asarray(column)[rows] for name, column in proposals.items()}, where[inverse.reshape(-1)]


def wants_clearance_check(mode: str, manifest: dict) -> bool:
    """Whether crowded pre-push points score 0: "on", "off", or "auto" (on unless the weights
    learnt from dense counterfactual labels)."""
    if mode not in CLEARANCE_MODES:
        raise ValueError(f"clearance must be one of {CLEARANCE_MODES}, got {mode!r}")
    if mode != "auto":
        return mode == "on"
    return not manifest.get("training", {}).get("dense", False)


def balanced(p: np.ndarray, prior: float) -> np.ndarray:
    """p re-weighted from a positive rate ``prior`` to equal classes (monotone in p)."""
    up, down = p * (1.0 - prior), (1.0 - p) * prior
    return up / np.maximum(up + down, 1e-300)
