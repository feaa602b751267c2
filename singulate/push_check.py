"""One push, in process, for tests and benchmarks of the planner: render, perceive, rank with the
stand-in ranking, plan, execute with physics, and measure what the push did to the object it
was aimed at (from ground truth). The services do the same over Zenoh; this skips the transport.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from services.perception.config import PerceptionConfig
from services.perception.core import Perception, perceive
from services.planner.config import PlannerConfig
from services.planner.core import PlanResult, PushPlan, plan_ranked
from services.planner.world import World, build_world
from services.simrobot.sim import Frame, Simulation
from shared.robot import pr2
from singulate.evaluation import EFFECT_ANGLE, EFFECT_SHARE, centred_push_scores, push_effect

CLEAN_DISTURBANCE = 0.01  # m another object may move before the push part begins


@dataclass
class PushOutcome:
    planned: bool
    plan: PlanResult
    world_s: float                        # s building the collision world
    executed: bool = False                # every part ran to its end
    failed: str = ""                      # part: error, when one failed
    table_contacts: list[str] = field(default_factory=list)
    target: int | None = None             # index of the object the push was aimed at
    distance: float = 0.0                 # m it moved
    angle: float = 180.0                  # degrees between its motion and the push
    within_limits: bool = True            # every part inside the joint limits and velocity limits
    others_moved_in_reach: float = 0.0    # m the most moved object but the target moved before the push began
    after_reach: list[np.ndarray] = field(default_factory=list)  # object positions when the push began
    robot_disturbance: float = 0.0        # m the robot moved another object before the push (bench: vs an idle run)
    aimed_away: bool = False              # the push points away from its object's centre (seen from above)
    fell: bool = False                    # its object ended below the table top: pushed off
    length: float = 0.2                   # m: the proposal's push length

    @property
    def clean(self) -> bool:
        """Ran to its end, touched no table, and disturbed no other object before the push."""
        return self.executed and not self.table_contacts and self.others_moved_in_reach <= CLEAN_DISTURBANCE

    @property
    def effective(self) -> bool:
        """Ran to its end and moved its object a quarter of the push's length, near its direction."""
        return self.executed and self.distance >= EFFECT_SHARE * self.length and self.angle <= EFFECT_ANGLE


@dataclass
class Observation:
    """A frame as the stack sees it: perception's output, the planner's world, stand-in scores."""
    frame: Frame
    joints: dict[str, float]
    seen: Perception
    world: World
    world_s: float          # s building the collision world
    scores: np.ndarray


def observe(sim: Simulation, config: PlannerConfig, perception: PerceptionConfig | None = None) -> Observation:
    """Render and perceive the scene as it is (``perception``: perception's settings, default its own)."""
    frame = sim.render()
    joints = dict(zip(frame.joint_names, frame.joint_positions.tolist()))
    arms = pr2.arm_capsules(joints)
    seen = perceive(frame.rgb, frame.depth, frame.K, frame.T_base_camera, robot=arms, config=perception)
    began = time.perf_counter()
    world = build_world(frame.depth, frame.K, frame.T_base_camera, seen.table.normal, seen.table.offset,
                        seen.table.hull, arms, config)
    world_s = time.perf_counter() - began
    p = seen.proposals
    columns = {"start": p.start, "direction": p.direction, "segment": p.segment}
    scores = centred_push_scores(columns, seen.segments, frame.depth, frame.K, frame.T_base_camera) if len(p) \
        else np.zeros(0)
    return Observation(frame, joints, seen, world, world_s, scores)


def push_once(sim: Simulation, config: PlannerConfig | None = None, seen: Observation | None = None,
              seed: int = 0) -> PushOutcome:
    """Plan and execute the best-ranked plannable proposal of the current scene."""
    config = config or PlannerConfig()
    seen = seen or observe(sim, config)
    p = seen.seen.proposals
    result = plan_ranked(p.start, p.direction, p.length, seen.scores, seen.world, seen.joints, config, seed=seed)
    outcome = PushOutcome(result.plan is not None, result, seen.world_s)
    if result.plan is not None:
        execute(sim, seen, result.index, result.plan, outcome)
    return outcome


def target_object(seen: Observation, i: int) -> int | None:
    """The object proposal ``i`` is aimed at: the one most of its segment's pixels see (ground truth)."""
    labels = seen.frame.labels[seen.seen.segments == seen.seen.proposals.segment[i]]
    labels = labels[labels > 0]
    return int(np.bincount(labels).argmax()) - 1 if len(labels) else None


def execute(sim: Simulation, seen: Observation, i: int, plan: PushPlan, outcome: PushOutcome) -> PushOutcome:
    """Execute a plan of proposal ``i`` with physics and fill in what it did."""
    outcome.target = target_object(seen, i)
    outcome.length = float(seen.seen.proposals.length[i])
    before = [s["position"].copy() for s in sim.object_states()]
    outcome.executed = True
    for part in plan.parts:
        outcome.within_limits &= sim.check_trajectory(plan.joint_names, part.times, part.positions) is None
        done = sim.track(plan.joint_names, part.times, part.positions)
        outcome.table_contacts += [c for c in done.table_contacts if c not in outcome.table_contacts]
        if part.name == "reach":
            outcome.after_reach = [s["position"].copy() for s in sim.object_states()]
            moved = [float(np.linalg.norm(a - b)) for k, (a, b) in enumerate(zip(outcome.after_reach, before))
                     if k != outcome.target]
            outcome.others_moved_in_reach = max(moved, default=0.0)
        if not done.ok:
            outcome.executed, outcome.failed = False, f"{part.name}: {done.error}"
            break
    sim.settle(3.0)  # as simrobot does after a motion
    if outcome.target is not None:
        p = seen.seen.proposals
        after = sim.object_states()[outcome.target]["position"]
        outcome.distance, outcome.angle = push_effect(before[outcome.target], after, p.direction[i])
        outcome.aimed_away = float((before[outcome.target] - p.start[i])[:2] @ p.direction[i][:2]) < 0.0
        outcome.fell = float(seen.world.height(after[None])[0]) < -0.05
    return outcome
