"""The planner's pure core: ranked push proposals in, one reach-push-retract trajectory out.

For a proposal (start point, direction, length in base_footprint) and an arm:
1. pre-push pose: the tool frame ``pre_push`` behind the start, at the start's height (at least
   ``min_tool_height`` above the table), fingers pointing along the push and pitched down;
   ikfast solutions within the joint limits, free of the cloud, nearest the current state first;
2. push: the tool on a straight line through the start to start + length * direction, IK
   waypoints ``waypoint_step`` apart, each a small joint change from the last and each checked
   (the gripper may touch the cloud, and what the push moves does not block the arm);
3. retract: back off, rise above what was pushed (IK waypoints again), then a joint motion home
   checked against the pushed things where the push leaves them;
4. reach: a joint motion from the current joints to the pre-push solution (the gripper kept off
   the cloud). Joint motions are the straight one when it is free, else LBKPIECE1's.
A proposal gets a plan only when all of these exist, before anything moves.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from services.planner import ik
from services.planner.checker import ArmChecker
from services.planner.config import PlannerConfig
from services.planner.motion import plan_joint_path, straight_path_free, time_path
from services.planner.world import DistanceField, PlanningError, World
from shared.protocol import is_positive
from shared.robot import pr2

JOINT_WEIGHTS = np.array([2.0, 2.0, 1.5, 1.0, 0.5, 0.5, 0.3])  # proximal joints move more mass


@dataclass
class Part:
    name: str
    times: np.ndarray       # (n,) s from the part's start
    positions: np.ndarray   # (n, 7) rad, columns pr2.arm_joints(arm)


@dataclass
class PushPlan:
    arm: str
    parts: list[Part]
    tool_path: np.ndarray   # (m, 3) tool frame positions along push and retract lift (for display)
    pitch: float
    length: float           # m the push goes past its start (less than asked where reach cuts it short)

    @property
    def joint_names(self) -> list[str]:
        return pr2.arm_joints(self.arm)

    @property
    def duration(self) -> float:
        return float(sum(p.times[-1] for p in self.parts))


@dataclass
class Attempt:
    index: int
    score: float
    ok: bool
    reason: str             # why not (empty when ok)
    elapsed: float          # s
    arm: str | None = None


@dataclass
class PlanResult:
    index: int | None                    # the proposal that got the plan
    plan: PushPlan | None
    attempts: list[Attempt] = field(default_factory=list)
    elapsed: float = 0.0
    reason: str = ""                     # why no plan, overall


def arm_state(joints: dict[str, float], arm: str) -> np.ndarray:
    missing = [n for n in pr2.arm_joints(arm) if n not in joints]
    if missing:
        raise PlanningError(f"the joint state lacks {missing}")
    return np.array([joints[n] for n in pr2.arm_joints(arm)], dtype=np.float64)


class PushWorlds:
    """The world of one push: ``before`` as sensed (the reach); ``during`` less what the push moves
    (the push, backing off and rising); ``after`` with what was pushed predicted at the push's
    end (going home); ``top``, the height of what the push moves. The last three cost two
    distance fields, so they are built only for a proposal that gets that far."""

    def __init__(self, before: World, start: np.ndarray, direction: np.ndarray, length: float,
                 config: PlannerConfig):
        self.before = before
        self._push = (start, direction, length, config.corridor_half_width, config.voxel)

    @cached_property
    def _moved(self) -> tuple[World, World, float]:
        return self.before.push_worlds(*self._push)

    @property
    def during(self) -> World:
        return self._moved[0]

    @property
    def after(self) -> World:
        return self._moved[1]

    @property
    def top(self) -> float:
        return self._moved[2]


def tool_rotation(direction: np.ndarray, up: np.ndarray, pitch: float) -> np.ndarray:
    """Tool frame axes: x along the horizontal push direction pitched down, y horizontal, z up-ish
    (the closed fingers' thin side is vertical)."""
    x = math.cos(pitch) * direction - math.sin(pitch) * up
    z = math.sin(pitch) * direction + math.cos(pitch) * up
    return np.column_stack([x, np.cross(z, x), z])


MIN_HALVED_STEP = 1e-4   # m: the shortest step a halving may make along a straight line


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def pre_push_poses(start: np.ndarray, direction: np.ndarray, up: np.ndarray,
                   config: PlannerConfig) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """(pitch, tool rotation, tool pose) of the pre-push pose at each pitch to try, preferred first."""
    pre = start - config.pre_push * direction
    out = []
    for pitch in config.pitches():
        R = tool_rotation(direction, up, pitch)
        out.append((pitch, R, _pose(R, pre)))
    return out


class _Planner:
    """Plans one proposal with one arm; every failure is a reason string."""

    def __init__(self, arm: str, worlds: PushWorlds, joints: dict[str, float], config: PlannerConfig,
                 deadline: float):
        self.arm, self.worlds, self.joints, self.config, self.deadline = arm, worlds, joints, config, deadline
        self.world = worlds.before
        self.q0 = arm_state(joints, arm)
        self.torso = pr2.torso_lift(joints)
        self.checker = ArmChecker(arm, worlds.before, joints, config)
        self.lower, self.upper, self.continuous = ik.limits(arm)
        self.speeds = ik.velocities(arm) * config.joint_speed_fraction

    @cached_property
    def push_checker(self) -> ArmChecker:  # during the push the pushed things stay ahead of the tool
        return ArmChecker(self.arm, self.worlds.during, self.joints, self.config)

    @cached_property
    def after_checker(self) -> ArmChecker:  # after it they lie further on
        return ArmChecker(self.arm, self.worlds.after, self.joints, self.config)

    def plan(self, start: np.ndarray, direction: np.ndarray, length: float) -> tuple[PushPlan | None, str]:
        problem = self.checker.problem(self.q0)
        if problem:
            return None, f"the current arm state is not free ({problem})"
        pre, end = start - self.config.pre_push * direction, start + length * direction
        reasons: list[str] = []
        for pitch, R, T in pre_push_poses(start, direction, self.world.normal, self.config):
            candidates, why = self._pre_push_solutions(T)
            if not candidates:
                reasons.append(why)
                continue
            for q_pre in candidates:
                if time.perf_counter() > self.deadline:
                    return None, "planning time used up" + (f" ({reasons[-1]})" if reasons else "")
                plan, why = self._plan_from(q_pre, R, pre, end, pitch)
                if plan is not None:
                    return plan, ""
                reasons.append(why)
        return None, _most_telling(reasons)

    def _pre_push_solutions(self, T: np.ndarray) -> tuple[list[np.ndarray], str]:
        found = ik.sample(self.arm, T, self.torso, self.q0, self.config.ik_samples)
        if len(found) == 0:
            return [], "pre-push pose out of reach (no IK solution within the joint limits)"
        problems = [self.checker.problem(q) for q in found]
        free = [q for q, p in zip(found, problems) if p is None]
        if not free:
            kinds = Counter(" ".join(p.split()[:2]) for p in problems if p)  # "table: forearm", "cloud: palm"
            summary = ", ".join(f"{n} {kind}" for kind, n in kinds.most_common())
            return [], f"pre-push pose in collision (of {len(found)} IK solutions: {summary})"
        free.sort(key=lambda q: float(JOINT_WEIGHTS @ np.abs(q - self.q0)))
        return free[: self.config.ik_candidates], ""

    def _plan_from(self, q_pre: np.ndarray, R: np.ndarray, pre: np.ndarray, end: np.ndarray,
                   pitch: float) -> tuple[PushPlan | None, str]:
        cfg = self.config
        # the arm's reach may end the push early: a push still at least min_push_length long is kept
        line = float(np.linalg.norm(end - pre))
        shortest = min(1.0, (cfg.pre_push + cfg.min_push_length) / line)
        push, why, reached = self._cartesian(q_pre, R, pre, end, keep_from=shortest)
        if push is None:
            return None, f"push: {why}"
        end = pre + (end - pre) * reached
        # back away from the pushed object, rise above it, then go home clear of where it went
        up, direction = self.world.normal, (end - pre) / np.linalg.norm(end - pre)
        backed = end - cfg.back_off * direction
        rise = max(cfg.retract_lift, self.worlds.top + cfg.lift_clearance - float(self.world.height(end[None])[0]))
        lift, why, _ = self._cartesian(push[-1], R, end, backed)
        if lift is not None:
            more, why, _ = self._cartesian(lift[-1], R, backed, backed + rise * up)
            lift = None if more is None else np.vstack([lift, more[1:]])
        if lift is None:
            return None, f"retract: {why}"
        remaining = self.deadline - time.perf_counter()
        reach, why = self._joint_motion(self.checker, self.q0, q_pre, 0.6 * remaining, tool_in_cloud=True)
        if reach is None:
            return None, f"reach: {why}"
        home = ik.unwrap(pr2.home_pose(self.arm), lift[-1], self.continuous)
        back, why = self._joint_motion(self.after_checker, lift[-1], home, self.deadline - time.perf_counter(),
                                       tool_in_cloud=True)
        if back is None:
            return None, f"retract: {why}"
        step_time = cfg.waypoint_step / cfg.push_speed
        push_times = time_path(push, self.speeds / cfg.joint_speed_fraction, cfg.min_segment_time,
                               np.full(len(push) - 1, step_time))
        retract = np.vstack([lift, back[1:]])
        lift_times = np.full(len(lift) - 1, step_time)
        retract_times = time_path(retract, self.speeds, cfg.min_segment_time,
                                  np.concatenate([lift_times, np.zeros(len(back) - 1)]))
        parts = [Part("reach", time_path(reach, self.speeds, cfg.min_segment_time), reach),
                 Part("push", push_times, push), Part("retract", retract_times, retract)]
        tool = np.array([pr2.tool_pose(self.arm, q, self.torso)[:3, 3] for q in np.vstack([push, lift[1:]])])
        return PushPlan(self.arm, parts, tool, pitch, reached * line - cfg.pre_push), ""

    def _cartesian(self, q_from: np.ndarray, R: np.ndarray, p_from: np.ndarray, p_to: np.ndarray,
                   keep_from: float = 1.0) -> tuple[np.ndarray | None, str, float]:
        """Joint waypoints moving the tool on the line p_from -> p_to (orientation R), and the
        fraction of the line they cover; the first is ``q_from``, which must already put the tool at
        ``p_from``. A step whose joints change by more than ``max_joint_step`` is halved (up to 3
        times) before it counts as a discontinuity. Where the line leaves the arm's reach (or its
        IK jumps) past the fraction ``keep_from``, the path ends there; a collision always fails."""
        cfg = self.config
        line = float(np.linalg.norm(p_to - p_from))
        count = max(1, math.ceil(line / cfg.waypoint_step))
        path, q = [q_from], q_from
        fractions = [k / count for k in range(count, 0, -1)]  # a stack: next target on top
        done, halvings = 0.0, 0
        while fractions:
            f = fractions[-1]
            nxt = ik.nearest(self.arm, _pose(R, p_from + (p_to - p_from) * f), self.torso, q)
            where = f"at {100 * f:.0f} % of the line"
            if nxt is None:
                if done >= keep_from:
                    break
                return None, f"{where} out of reach", done
            jump = float(np.abs(nxt - q).max())
            if jump > cfg.max_joint_step:
                # a gap too short to halve (floating point, or IK that jumps at one point of the
                # line however close one gets) is a discontinuity too, not an endless loop
                if halvings >= 3 or (f - done) * line < MIN_HALVED_STEP:
                    if done >= keep_from:
                        break
                    return None, f"{where}: joints jump {jump:.2f} rad (no continuous IK)", done
                fractions.append((done + f) / 2)
                halvings += 1
                continue
            problem = self.push_checker.problem(nxt, tool_in_cloud=False)
            if problem:
                return None, f"{where}: {problem}", done
            fractions.pop()
            path.append(nxt)
            q, done, halvings = nxt, f, 0
        return np.array(path), "", done

    def _joint_motion(self, checker: ArmChecker, a: np.ndarray, b: np.ndarray, seconds: float,
                      tool_in_cloud: bool) -> tuple[np.ndarray | None, str]:
        """A free joint path a -> b: the straight motion when it is free, else LBKPIECE1's."""
        lower = np.where(self.continuous, np.minimum(a, b) - math.pi, self.lower)
        upper = np.where(self.continuous, np.maximum(a, b) + math.pi, self.upper)
        problem = checker.problem(b, tool_in_cloud)
        if problem:
            return None, f"goal not free ({problem})"
        step = self.config.check_resolution * float(np.linalg.norm(upper - lower))
        valid = lambda q: checker.valid(q, tool_in_cloud)  # noqa: E731
        if straight_path_free(a, b, valid, step):
            return np.stack([a, b]), ""
        return plan_joint_path(a, b, valid, lower, upper, seconds, self.config.check_resolution)


def _most_telling(reasons: list[str]) -> str:
    """The reason that got furthest (push beats pre-push, reach beats push), else the first."""
    for stage in ("retract", "reach", "push"):
        for r in reasons:
            if r.startswith(stage):
                return r
    return reasons[0] if reasons else "no pitch to try"


def push_geometry(start: np.ndarray, direction: np.ndarray, world: World,
                  config: PlannerConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """The tool's start (raised to ``min_tool_height`` above the table if lower) and the unit push
    direction along the table; None if the direction is perpendicular to it."""
    direction = direction - (direction @ world.normal) * world.normal
    norm = float(np.linalg.norm(direction))
    if norm < 1e-6:
        return None
    lift = max(0.0, config.min_tool_height - float(world.height(start[None])[0]))
    return start + lift * world.normal, direction / norm


def workspace_length(start: np.ndarray, direction: np.ndarray, length: float, config: PlannerConfig) -> float:
    """How long the push may be and still end inside the workspace (x <= max_end_x,
    |y| <= max_end_y): ``length`` if it ends inside, else where it leaves the workspace (0 for a
    start outside it: pushing an object back in is fine, pushing it along outside is not)."""
    def inside(p: np.ndarray) -> bool:
        return float(p[0]) <= config.max_end_x and abs(float(p[1])) <= config.max_end_y

    if inside(start + length * direction):
        return length
    if not inside(start):
        return 0.0
    exits = [(config.max_end_x - start[0]) / direction[0]] if direction[0] > 1e-9 else []
    if abs(direction[1]) > 1e-9:
        exits.append((np.sign(direction[1]) * config.max_end_y - start[1]) / direction[1])
    return float(min(exits))


def arm_order(start: np.ndarray) -> list[str]:
    """The arm on the start's side first."""
    return ["left", "right"] if start[1] >= 0 else ["right", "left"]


def plan_proposal(start: np.ndarray, direction: np.ndarray, length: float, world: World,
                  joints: dict[str, float], config: PlannerConfig, deadline: float) -> tuple[PushPlan | None, str]:
    """A plan for one proposal with whichever arm has one (its side's arm first), or why not."""
    if not length > 0:
        return None, f"push length {length} is not positive"
    geometry = push_geometry(start, direction, world, config)
    if geometry is None:
        return None, "the push direction is perpendicular to the table"
    start, direction = geometry
    allowed = workspace_length(start, direction, length, config)
    if allowed < min(length, config.min_push_length):
        return None, f"the push would leave its object out of reach (its end beyond x {config.max_end_x} m " \
                     f"or |y| {config.max_end_y} m after {100 * allowed:.0f} cm)"
    length = allowed
    worlds = PushWorlds(world, start, direction, length, config)
    reasons = []
    for arm in arm_order(start):
        if time.perf_counter() > deadline:
            reasons.append(f"{arm}: planning time used up")
            break
        plan, why = _Planner(arm, worlds, joints, config, deadline).plan(start, direction, length)
        if plan is not None:
            return plan, ""
        reasons.append(f"{arm}: {why}")
    return None, "; ".join(reasons)


def pre_push_reachable(start: np.ndarray, direction: np.ndarray, world: World, joints: dict[str, float],
                       config: PlannerConfig, clear_of_table: bool = True) -> bool:
    """Whether some arm can put its tool at the proposal's pre-push pose at some pitch: an IK
    solution within the joint limits that (with ``clear_of_table``) keeps the arm off the table
    and the body. The cloud is left out: getting around the objects is the planner's job."""
    geometry = push_geometry(start, direction, world, config)
    if geometry is None:
        return False
    start, direction = geometry
    bare = World(world.normal, world.offset, world.hull, np.zeros((0, 3)), DistanceField.empty())
    for arm in arm_order(start):
        q0 = arm_state(joints, arm)
        checker = ArmChecker(arm, bare, joints, config)
        for _, _, T in pre_push_poses(start, direction, world.normal, config):
            found = ik.sample(arm, T, pr2.torso_lift(joints), q0, config.ik_samples)
            if any(not clear_of_table or checker.valid(q) for q in found):
                return True
    return False


def plan_ranked(starts: np.ndarray, directions: np.ndarray, lengths: np.ndarray, scores: np.ndarray,
                world: World, joints: dict[str, float], config: PlannerConfig | None = None,
                threshold: float | None = None) -> PlanResult:
    """Try the positive proposals in rank order (highest score first, at most ``max_attempts``);
    the first with a full plan wins."""
    config = config or PlannerConfig()
    began = time.perf_counter()
    total_deadline = began + config.total_time
    order = np.argsort(-np.asarray(scores), kind="stable")
    positives = [int(i) for i in order if is_positive(float(scores[i]), threshold)][: config.max_attempts]
    result = PlanResult(None, None)
    if not positives:
        result.reason = "no positive proposal"
    for i in positives:
        now = time.perf_counter()
        if now >= total_deadline:
            result.reason = f"total planning time ({config.total_time} s) used up after {len(result.attempts)} proposals"
            break
        deadline = min(now + config.time_per_proposal, total_deadline)
        plan, why = plan_proposal(starts[i], directions[i], float(lengths[i]), world, joints, config, deadline)
        result.attempts.append(Attempt(i, float(scores[i]), plan is not None, why, time.perf_counter() - now,
                                       plan.arm if plan else None))
        if plan is not None:
            result.index, result.plan = i, plan
            break
    else:  # every positive tried, none planned
        if positives:
            result.reason = f"none of the {len(positives)} positive proposals tried has a plan"
    result.elapsed = time.perf_counter() - began
    return result
