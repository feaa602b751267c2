"""The trial protocol (the paper's "Experimental Setup") over an abstract set of ports.

``run_trial`` holds every rule and does no I/O itself: the ports reach the robot, perception,
ranker, planner and the referee's ground truth, over Zenoh in the service (``ports.py``) or in
one process for the benchmark. Per push: stop when perception sees the pile singulated (the
"separation" rule) or rank the frame's proposals and stop when none is positive (the "scores"
rule), plan, end when no proposal that may be planned has a plan, execute, check. At most ``push_budget(n)``
pushes; by default the referee ends the trial at the first successful check.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from shared.protocol import ANY_SCORE, DEFAULT_POSITIVE_THRESHOLD, SEPARATION_GAP, groups_apart, is_positive
from shared.scene import table_top_height
from shared.singulation import Check, check_singulation, push_budget
from shared.wire import Body

RECORD_VERSION = "1.1"
TERMINATIONS = ("success", "budget", "no_positive_proposal", "seen_singulated", "no_plan", "aborted")


class PortError(RuntimeError):
    """A service failed (no answer, an error reply, an unusable message): the trial is aborted."""


@dataclass
class Observation:
    frame: Body        # singulate/frame body
    proposals: Body    # singulate/proposals body of that frame
    timing: dict[str, float] = field(default_factory=dict)   # s per stage spent getting it


class Ports(Protocol):
    def reset(self, scene: Body, context: Body) -> Observation: ...
    def rank(self, observation: Observation, trial: Body) -> tuple[np.ndarray, dict[str, float]]: ...
    def plan(self, observation: Observation, scores: np.ndarray, threshold: float | None = None
             ) -> tuple[Body, dict[str, float]]: ...
    def execute(self, trajectory: Body, context: Body) -> tuple[Body, Observation, dict[str, float]]: ...
    def ground_truth(self) -> tuple[list[Body], dict[str, float]]: ...
    def progress(self, event: Body) -> None: ...


@dataclass(frozen=True)
class TrialSpec:
    trial_id: str
    scene: Body
    experiment: str = ""
    method: str = ""
    referee_stop: bool = True
    max_pushes: int | None = None
    step: int = 0           # first value of the run's push timeline for this trial
    seed: int = 0           # the run's --seed: every frame's context carries it (docs/protocol.md, Seeds)
    positive_threshold: float = DEFAULT_POSITIVE_THRESHOLD   # "scores": no score >= it ends the trial
    # "scores" (the paper's), or "separation": perception seeing n groups separation_gap apart ends
    # the trial, and any proposal scored above 0 may be planned (shared/protocol.py, STOP_RULES)
    stop_rule: str = "scores"
    separation_gap: float = SEPARATION_GAP


@dataclass(frozen=True)
class PushOutcome:
    """What one executed push did, for a hook (the data collector's labeller)."""
    push: int                  # 1 for the trial's first push
    observation: Observation   # the frame the push was chosen on
    proposal: int              # its index in that frame's proposals
    scores: np.ndarray         # the ranker's scores of all of them
    before: list[Body]         # ground-truth objects before the push ...
    after: list[Body]          # ... and after it, in the same order
    executed: Body             # the robot's execute reply


def _add(total: dict[str, float], part: dict[str, float]) -> None:
    for name, seconds in part.items():
        total[name] = total.get(name, 0.0) + seconds


def _below(scores: np.ndarray, threshold: float) -> str:
    """Why no proposal counts as positive: the best score against the threshold (or no proposals),
    and how many scored 0 (the cnn ranker's, with its clearance check on, for a push the gripper
    could not stand behind)."""
    if len(scores) == 0:
        return "no proposals"
    return (f"best score {float(np.max(scores)):.3f} of {len(scores)} proposals below the threshold {threshold:.3f}; "
            f"{int(np.count_nonzero(scores == 0))} scored 0")


def _poses(objects: list[Body]) -> dict[str, Body]:
    return {o["name"]: {"position": np.asarray(o["position"]).round(5).tolist(),
                        "quaternion": np.asarray(o["quaternion"]).round(5).tolist()} for o in objects}


def _distance(d: float) -> float | None:
    return None if not np.isfinite(d) else round(d, 5)


def rank_request(observation: Observation, trial: Body) -> Body:
    """The singulate/rank_request body for a frame's proposals."""
    f, p = observation.frame, observation.proposals
    return {"frame_id": f["frame_id"], "trial": trial, "width": f["width"], "height": f["height"],
            "rgb": f["rgb"], "depth": f["depth"], "K": f["K"], "T_base_camera": f["T_base_camera"],
            "table": p["table"], "segments": p["segments"], "proposals": p["proposals"]}


def plan_request(observation: Observation, scores: np.ndarray, threshold: float | None = None) -> Body:
    """The singulate/plan_request body: the frame's proposals with their scores (and the least
    score the planner may try, where the trial sets it)."""
    p = observation.proposals
    body = {"frame_id": p["frame_id"], "table": p["table"], "scores": scores,
            "proposals": {name: p["proposals"][name] for name in ("start", "direction", "length")}}
    if threshold is not None:
        body["threshold"] = float(threshold)
    return body


MAX_PLAN_ROUNDS = 20


def _push_entry(push: int, observation: Observation, k: int, score: float, plan: Body, executed: Body,
                check: Check) -> Body:
    """One push of the record: what was chosen, planned and executed, and the check after it."""
    p = observation.proposals["proposals"]
    return {
        "push": push, "frame_id": observation.frame["frame_id"], "proposal": k, "score": round(float(score), 5),
        "segment": int(p["segment"][k]), "start": np.round(p["start"][k], 4).tolist(),
        "direction": np.round(p["direction"][k], 4).tolist(), "length": round(float(p["length"][k]), 4),
        "push_length": None if plan.get("push_length") is None else round(float(plan["push_length"]), 4),
        "arm": plan["trajectory"]["arm"], "plan_attempts": len(plan["attempts"]), "executed": bool(executed["ok"]),
        "error": executed.get("error") or "", "table_contacts": executed.get("table_contacts") or [],
        "success": check.success, "min_distance": _distance(check.min_distance),
        "closest": list(check.closest) if check.closest else None, "off_table": list(check.off_table),
    }


def plan_positives(ports: Ports, observation: Observation, scores: np.ndarray, stage_time: dict[str, float],
                   threshold: float = DEFAULT_POSITIVE_THRESHOLD) -> Body:
    """Ask for plans until one comes back or every positive proposal was tried: the planner tries
    a bounded number per request, so each new request leaves out the ones already tried."""
    left = np.array(scores, dtype=np.float64)
    attempts: list[Body] = []
    for _ in range(MAX_PLAN_ROUNDS):
        plan, timing = ports.plan(observation, left, threshold)
        _add(stage_time, timing)
        attempts += plan["attempts"]
        tried = [a["proposal"] for a in plan["attempts"]]
        if plan["ok"] or not tried:
            break
        left[tried] = 0.0
        if not any(is_positive(float(s), threshold) for s in left):
            break
    plan["attempts"] = attempts
    if not plan["ok"]:
        positives = sum(is_positive(float(s), threshold) for s in scores)
        plan["reason"] = (f"none of the {positives} positive proposals has a plan ({len(attempts)} tried): "
                          + reason_summary(attempts))
    return plan


def reason_summary(attempts: list[Body], most: int = 5) -> str:
    """The commonest refusal codes ("12 x object_collision"), or, from a planner that sends none,
    the commonest reasons per arm with the numbers left out ("12 x left: ...")."""
    counts = Counter(a["code"] for a in attempts if a.get("code"))
    counts.update(re.sub(r"\d+(\.\d+)?", "#", part.split(" (")[0]).strip()
                  for a in attempts if not a.get("code") for part in (a.get("reason") or "").split("; ") if part)
    return "; ".join(f"{n} x {why}" for why, n in counts.most_common(most))


def new_record(spec: TrialSpec, started: float | None = None) -> Body:
    """A trial record as it starts (docs/protocol.md, singulate/trial_record): no push yet."""
    scene = spec.scene
    n = len(scene["objects"])
    return {
        "format": "singulate/trial_record", "version": RECORD_VERSION, "trial_id": spec.trial_id,
        "scene": scene["name"], "experiment": spec.experiment, "method": spec.method, "n_objects": n,
        "budget": spec.max_pushes if spec.max_pushes is not None else push_budget(n),
        "stopping_rule": "referee" if spec.referee_stop else "robot",
        "stop_rule": spec.stop_rule, "separation_gap": spec.separation_gap,
        "success": False, "pushes": 0, "termination": None, "reason": "",
        "initial_min_distance": None, "initial_success": False, "after_push": [], "success_after_push": [],
        "min_distance_after_push": [],
        "time": {}, "final_poses": {}, "started": time.time() if started is None else started, "seed": spec.seed,
    }


def aborted_record(spec: TrialSpec, reason: str) -> Body:
    """The record of a trial that could not run at all (a service missing, the orchestrator lost)."""
    return new_record(spec) | {"termination": "aborted", "reason": reason, "time": {"total": 0.0},
                               "finished": time.time()}


class _TrialRun:
    """One trial's state between its named steps (``run_trial``)."""

    def __init__(self, ports: Ports, spec: TrialSpec, on_push: Callable[[PushOutcome], None] | None):
        self.ports, self.spec, self.on_push = ports, spec, on_push
        self.began = time.perf_counter()
        self.record = new_record(spec)
        self.budget = self.record["budget"]
        self.specs = {o["name"]: o for o in spec.scene["objects"]}
        self.table_top = table_top_height(spec.scene)
        self.stage_time: dict[str, float] = {}
        self.step = spec.step
        self.previous: Body | None = None   # the last push's frame and proposal, for the ranker

    def context(self, push: int) -> Body:
        return {"trial_id": self.spec.trial_id, "push": push, "step": self.step, "seed": self.spec.seed}

    def referee(self) -> tuple[Check, list[Body]]:
        objects, timing = self.ports.ground_truth()
        t = time.perf_counter()
        result = check_singulation(objects, self.specs, self.table_top)
        _add(self.stage_time, timing)
        _add(self.stage_time, {"referee": time.perf_counter() - t})
        return result, objects

    def report(self, event: str, text: str, check: Check | None = None) -> None:
        # "chosen" is for the local hook only (not part of singulate/trial_progress)
        record = self.record
        self.ports.progress({"trial_id": self.spec.trial_id, "push": record["pushes"], "budget": self.budget,
                             "event": event, "text": text,
                             "min_distance": None if check is None else _distance(check.min_distance),
                             "step": self.step, "chosen": record["after_push"][-1] if event == "pushed" else None})

    def start(self) -> tuple[Observation, Check, list[Body]]:
        """Reset to the scene and check its start."""
        scene = self.spec.scene
        observation = self.ports.reset(scene, self.context(0))
        _add(self.stage_time, observation.timing)
        check, objects = self.referee()
        self.record["initial_min_distance"] = _distance(check.min_distance)
        self.record["initial_success"] = check.success
        seen = self.seen_gaps(observation)
        if seen is not None:
            self.record["initial_seen_gaps"] = seen
        self.report("reset", f"{scene['name']}: {len(scene['objects'])} objects, budget {self.budget}", check)
        return observation, check, objects

    def stop_before_ranking(self, check: Check) -> str | None:
        if self.spec.referee_stop and check.success:
            return "success"
        return "budget" if self.record["pushes"] >= self.budget else None

    def rank(self, observation: Observation) -> np.ndarray:
        proposals = observation.proposals
        if proposals.get("error"):
            raise PortError(f"perception could not use frame {proposals['frame_id']}: {proposals['error']}")
        trial = {"trial_id": self.spec.trial_id, "push": self.record["pushes"], "step": self.step,
                 "seed": self.spec.seed}
        if self.previous is not None:
            trial["previous"] = self.previous
        scores, timing = self.ports.rank(observation, trial)
        _add(self.stage_time, timing)
        return scores

    def push(self, observation: Observation, scores: np.ndarray, plan: Body, objects: list[Body]
             ) -> tuple[Observation, Check, list[Body]]:
        """Execute the planned push, check its outcome and record it; returns the next state."""
        record, k = self.record, int(plan["proposal"])
        self.step += 1
        executed, next_observation, timing = self.ports.execute(plan["trajectory"], self.context(record["pushes"] + 1))
        _add(self.stage_time, timing)
        _add(self.stage_time, next_observation.timing)
        record["pushes"] += 1
        check, after = self.referee()
        if self.on_push is not None:
            self.on_push(PushOutcome(record["pushes"], observation, k, scores, objects, after, executed))
        entry = _push_entry(record["pushes"], observation, k, scores[k], plan, executed, check)
        seen = self.seen_gaps(next_observation)
        if seen is not None:   # what the stop rule saw after the push
            entry["seen_gaps"] = seen
        record["after_push"].append(entry)
        record["success_after_push"].append(check.success)
        record["min_distance_after_push"].append(_distance(check.min_distance))
        self.previous = {"frame_id": observation.frame["frame_id"], "proposal": k}
        self.report("pushed", f"push {record['pushes']}/{self.budget}: proposal {k} (score {scores[k]:.2f}), "
                              f"min distance {100 * check.min_distance:.1f} cm", check)
        return next_observation, check, after

    def seen_gaps(self, observation: Observation) -> list[float] | None:
        """For the record: the widest of perception's separation gaps (as many as the pile has
        objects, m), or None where perception sent none."""
        separation = observation.proposals.get("separation")
        return None if separation is None else np.round(separation["gaps"][:len(self.specs)], 4).tolist()

    def seen_apart(self, observation: Observation) -> int | None:
        """How many groups separation_gap apart perception sees, under the "separation" rule and
        where perception says (a replacement perception may not: the "scores" rule then holds)."""
        separation = observation.proposals.get("separation")
        if self.spec.stop_rule != "separation" or separation is None:
            return None
        return groups_apart(separation["gaps"], self.spec.separation_gap)

    def pushes(self) -> None:
        """Push until the referee, the budget, perception, the scores or the planner end the trial."""
        record, n = self.record, len(self.spec.scene["objects"])
        observation, check, objects = self.start()
        while True:
            stop = self.stop_before_ranking(check)
            if stop:
                record["termination"] = stop
                break
            groups = self.seen_apart(observation)
            if groups is not None and groups >= n:
                record["termination"] = "seen_singulated"
                gap = 100 * self.spec.separation_gap
                record["reason"] = f"perception sees {groups} groups at least {gap:.1f} cm apart"
                break
            scores = self.rank(observation)
            threshold = self.spec.positive_threshold if groups is None else ANY_SCORE
            if not any(is_positive(float(s), threshold) for s in scores):
                record["termination"], record["reason"] = "no_positive_proposal", _below(scores, threshold)
                break
            plan = plan_positives(self.ports, observation, scores, self.stage_time, threshold)
            if not plan["ok"]:
                record["termination"], record["reason"] = "no_plan", plan.get("reason") or ""
                break
            observation, check, objects = self.push(observation, scores, plan, objects)
        record["success"] = check.success
        record["final_poses"] = _poses(objects)

    def finish(self) -> Body:
        record = self.record
        record["time"] = {name: round(seconds, 4) for name, seconds in self.stage_time.items()} | \
            {"total": round(time.perf_counter() - self.began, 3)}
        record["finished"] = time.time()
        self.report("ended", f"{record['termination']}: success {record['success']} after {record['pushes']} pushes")
        return record


def run_trial(ports: Ports, spec: TrialSpec, on_push: Callable[[PushOutcome], None] | None = None) -> Body:
    """Run one trial to its end; returns its record (docs/protocol.md, singulate/trial_record).
    ``on_push`` sees each executed push with the ground truth around it."""
    trial = _TrialRun(ports, spec, on_push)
    try:
        trial.pushes()
    except PortError as exc:
        trial.record.update(termination="aborted", reason=str(exc), success=False)
    return trial.finish()
