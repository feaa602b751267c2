"""States a push leads to, seen as the robot would see them (privileged: ground truth).

A counterfactual push (privileged/counterfactual.py) ends in a physics state no camera has seen.
``Sight`` shows it to the stack's eyes: simrobot's own simulation renders the objects at the poses
the push left them in, the arms at home (where they are when a trial takes its next frame), and
perception proposes on that image with its own settings and seed, as in a trial. What comes out is
a ``Seen`` state: the frame's proposals with the object each aims at, and the packed physics to
push them from. The look-ahead oracle and its benchmarks build on it; nothing here runs in a trial.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import sapien

from privileged.counterfactual import Counterfactual, Proposal, targets
from privileged.oracle import BLOCKED_SCORE, MIN_OPENING, scene_key
from privileged.pool import LabelPool
from services.perception.config import PerceptionConfig
from services.perception.core import Perception, perceive
from services.perception.table import PerceptionError
from services.simrobot.sim import Frame, Simulation
from shared.robot import pr2
from shared.seeding import frame_seed
from shared.singulation import SUCCESS_DISTANCE
from shared.wire import Body


@dataclass
class Seen:
    """A state as the stack would see it: its frame, perception's output and the physics."""
    scene: Body
    objects: list[Body]          # ground truth: name, position, quaternion
    physx: bytes                 # packed physics, for counterfactual pushes from it
    frame: Frame | None          # None where perception could not use the image
    seen: Perception | None
    proposals: list[Proposal]
    targets: list[int | None]    # the object each proposal's segment lies on (ground truth)
    error: str = ""

    @property
    def columns(self) -> Body:
        """The proposals as protocol columns (start, direction, length, segment)."""
        p = self.seen.proposals if self.seen is not None else None
        if p is None:
            return {"start": np.zeros((0, 3)), "direction": np.zeros((0, 3)), "length": np.zeros(0),
                    "segment": np.zeros(0, np.int32)}
        return {"start": p.start, "direction": p.direction, "length": p.length, "segment": p.segment}


class Sight:
    """One rendering simulation (simrobot's, arms home) and perception's settings; it shows a
    scene's objects at any poses. Reuses the loaded scene while the scene document is the same:
    rendering reads poses only, and no physics runs in it."""

    def __init__(self, perception: PerceptionConfig | None = None):
        self.perception = perception or PerceptionConfig()
        self.sim = Simulation()
        self._scene_key: str | None = None

    def start(self, scene: Body, settle: float = 3.0) -> Seen:
        """A scene's start, as simrobot's reset gives it: loaded, settled, seen."""
        self.sim.load(scene)
        self._scene_key = repr(scene)
        self.sim.settle(settle)
        objects = _truth(self.sim)
        return self._seen(scene, objects, self.sim.scene.physx_system.pack(), {"trial_id": scene["name"], "push": 0})

    def look(self, scene: Body, objects: list[Body], physx: bytes, context: Body) -> Seen:
        """The objects at ``objects``' poses, seen; ``physx`` is the state they stand for."""
        key = repr(scene)
        if key != self._scene_key:
            self.sim.load(scene)
            self._scene_key = key
        by_name = {o["name"]: o for o in objects}
        for spec_entity in zip(self.sim.scene_doc["objects"], self.sim.object_entities()):
            spec, entity = spec_entity
            o = by_name[spec["name"]]
            entity.set_pose(sapien.Pose(np.asarray(o["position"], np.float64), np.asarray(o["quaternion"], np.float64)))
        return self._seen(scene, objects, physx, context)

    def _seen(self, scene: Body, objects: list[Body], physx: bytes, context: Body) -> Seen:
        frame = self.sim.render()
        joints = dict(zip(frame.joint_names, frame.joint_positions.tolist()))
        try:
            seed = frame_seed(self.perception.seed, context, frame.depth, joints, "perception")
            seen = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera, self.perception,
                            pr2.reported_arm_capsules(joints), seed)
        except PerceptionError as exc:
            return Seen(scene, objects, physx, frame, None, [], [], str(exc))
        p = seen.proposals
        proposals = [Proposal(p.start[i], p.direction[i], float(p.length[i]), int(p.segment[i])) for i in range(len(p))]
        return Seen(scene, objects, physx, frame, seen, proposals, targets(proposals, seen.segments, frame.labels))


def pushed(copy: Counterfactual, physx: bytes, proposal: Proposal) -> tuple[list[Body], bytes]:
    """The objects after a counterfactual push of ``proposal`` from ``physx``, and the packed
    state they are in (the copy's: restorable by any copy of the same scene)."""
    _, after = copy.push(physx, proposal)
    return after, copy.sim.scene.physx_system.pack()


def _truth(sim: Simulation) -> list[Body]:
    return [{"name": s["spec"]["name"], "position": np.asarray(s["position"], np.float64),
             "quaternion": np.asarray(s["quaternion"], np.float64)} for s in sim.object_states()]


@dataclass(frozen=True)
class LookaheadSettings:
    k: int = 6               # the best proposals of one push whose follow-ups are looked at
    discount: float = 0.9    # of a path's gain, when it takes two pushes instead of one


def path_value(outcome: Body, n_objects: int) -> float:
    """How far one push, or two in a row, took the pile toward singulated, in [0, 1]: 1.0 when
    every object is singulated; above 0.5 by the progress made, the objects singulated plus the
    clearance opened (3 cm of it counting as one object), over the objects left to singulate; 0.5
    when nothing changed; below it for harm: clearance closed 0.4, a singulated object lost 0.3, an
    object off the table 0.1; 0.4 for a push no gripper could make (``blocked``)."""
    if outcome.get("blocked"):
        return BLOCKED_SCORE
    if outcome.get("off_table") or outcome.get("off_table_later"):
        return 0.1
    before, after = outcome.get("singulated_before", 0), outcome.get("singulated_after", 0)
    if after >= n_objects:
        return 1.0
    gained, opened = after - before, outcome.get("clearance_after", 0.0) - outcome.get("clearance_before", 0.0)
    if gained < 0:
        return 0.3
    if gained == 0 and opened < MIN_OPENING:
        return 0.5 if opened > -MIN_OPENING else 0.4
    progress = (gained + min(max(opened, 0.0) / SUCCESS_DISTANCE, 1.0)) / max(n_objects - before, 1)
    return min(0.5 + 0.49 * progress, 0.99)


def two_push_outcome(first: Body, second: Body) -> Body:
    """Two counterfactual pushes in a row as one outcome: from the first's state before to the
    second's after (objects off the table in either count, and so does a blocked second push)."""
    out = {name: list(first.get(name) or []) + list(second.get(name) or [])
           for name in ("off_table", "off_table_later", "blocked")}
    return out | {"singulated_before": first.get("singulated_before", 0),
                  "singulated_after": second.get("singulated_after", 0),
                  "clearance_before": first.get("clearance_before", 0.0),
                  "clearance_after": second.get("clearance_after", 0.0)}


@dataclass
class Looked:
    """The look-ahead oracle's view of one frame."""
    scores: np.ndarray          # what it ranks by: ``path_value`` of one push, or of the best two
    one_push: np.ndarray        # each proposal's ``path_value`` of its push alone
    values: np.ndarray          # the best two-push path through each looked-at proposal; NaN elsewhere
    follow_ups: dict[int, int]  # proposal -> how many follow-up proposals its state had
    seconds: float
    first: list[Body] = field(default_factory=list)   # each proposal's counterfactual outcome


class Lookahead:
    """The look-ahead oracle's work on a frame: every proposal pushed (its one-push value), then
    for the best k that harm nothing and leave something to do, the state each leads to seen as
    a trial would see it (``Sight``), and every proposal there pushed in turn. A proposal scores
    the best of its one push and, its gain discounted, of the best two-push path through it; both
    by ``path_value``, so a score is below 0.5 only where every path through it does harm."""

    def __init__(self, pool: LabelPool, sight: Sight, settings: LookaheadSettings | None = None):
        self.pool, self.sight, self.settings = pool, sight, settings or LookaheadSettings()
        self._copies: dict[str, Counterfactual] = {}

    def rank(self, scene: Body, physx: bytes, proposals: list[Proposal], aims: list[int | None],
             context: Body) -> Looked:
        """``context``: the frame's (trial id, push, seed), which seeds perception of the next."""
        began, n, key = time.perf_counter(), len(scene["objects"]), scene_key(scene)
        first = self.pool.label(key, scene, physx, proposals, aims) if proposals else []
        one = np.array([path_value(o, n) for o in first], np.float64)
        top = [int(a) for a in np.argsort(-one, kind="stable")[: self.settings.k] if 0.5 <= one[a] < 1.0]
        copy = self._copies.setdefault(key, Counterfactual(scene))
        if len(self._copies) > 4:
            self._copies = {key: copy}
        after = {"trial_id": context.get("trial_id", scene["name"]), "push": int(context.get("push", 0)) + 1,
                 "seed": context.get("seed", 0)}
        pending = {}
        for a in top:   # each state is seen while the pool labels the ones before
            objects, packed = pushed(copy, physx, proposals[a])
            state = self.sight.look(scene, objects, packed, after)
            pending[a] = (self.pool.submit(key, scene, packed, state.proposals, state.targets) if state.proposals
                          else list)
        values, follow_ups, scores = np.full(len(proposals), np.nan), {}, one.copy()
        for a, wait in pending.items():
            second = wait()
            follow_ups[a] = len(second)
            values[a] = max((path_value(two_push_outcome(first[a], b), n) for b in second), default=0.0)
            if values[a] > 0.5:
                scores[a] = max(one[a], 0.5 + self.settings.discount * (values[a] - 0.5))
        return Looked(scores, one, values, follow_ups, time.perf_counter() - began, first)


class LookaheadThread:
    """A ``Lookahead`` on a thread of its own (its ``Sight`` renders there), so that a caller goes
    on while a frame is looked at: the dense collector runs the trial's next push meanwhile."""

    def __init__(self, pool: LabelPool, perception: PerceptionConfig, settings: LookaheadSettings | None = None):
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="lookahead")
        self._lookahead = self._executor.submit(lambda: Lookahead(pool, Sight(perception), settings)).result()

    def submit(self, scene: Body, physx: bytes, proposals: list[Proposal], aims: list[int | None],
               context: Body) -> "Future[Looked]":
        return self._executor.submit(self._lookahead.rank, scene, physx, proposals, aims, context)

    def close(self) -> None:
        self._executor.shutdown(wait=True)
