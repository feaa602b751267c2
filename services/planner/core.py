"""The planner's pure core: ranked push proposals in, one reach-push-retract trajectory out.

For a proposal (start point, direction, length in base_footprint), an arm and a stance (how the
gripper is held, ``stances.py``):
1. pre-push pose: the tool frame just behind the start, the fingers' front ``pre_push_gap``
   short of it; ikfast solutions within the joint limits whose gripper keeps clear of every
   object but the pushed one and whose links are clear of everything, nearest the current state;
2. push: the tool on a straight line until the fingers' front is ``length`` past the start, IK
   waypoints ``waypoint_step`` apart, each a small joint change from the last and each checked
   (the gripper may touch the cloud, and what the push moves does not block the arm);
3. descent: the tool straight down onto the pre-push pose from ``approach_rise`` above it (the
   gap behind the object is entered from above);
4. retract: back off, rise above what was pushed, then a joint motion home checked against the
   pushed things where the push leaves them;
5. reach: a joint motion from the current joints to the top of the descent (the gripper kept off
   the cloud). Joint motions are the straight one when it is free, else LBKPIECE1's.
A proposal gets a plan only when all of these exist, before anything moves. The work each may
take is counted (ikfast solves, configurations checked) and every random draw comes from the
proposal's seed, so the same request gives the same plan whatever the load and whatever came
before. Every refusal carries a code (``CODES``).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from services.planner import ik
from services.planner.checker import ArmChecker, problem_code
from services.planner.config import PlannerConfig
from services.planner.motion import plan_joint_path, straight_path_free, time_path
from services.planner.stances import DOWN_PITCH, FINGER_CENTRE_X, FINGER_HALVES, Stance, lead, rotation
from services.planner.world import PlanningError, StartView, World
from shared.protocol import is_positive, rank_order
from shared.robot import pr2
from shared.seeding import stable_hash

JOINT_WEIGHTS = np.array([2.0, 2.0, 1.5, 1.0, 0.5, 0.5, 0.3])  # proximal joints move more mass

# why a proposal has no plan (docs/protocol.md lists them)
CODES = ("object_collision", "table_collision", "self_collision", "out_of_reach", "push_blocked",
         "leaves_workspace", "effort_cap", "time_cap", "arm_not_free", "invalid_proposal")
STAGES = ("proposal", "pre-push", "push", "descent", "retract", "reach", "home")  # later: got further


@dataclass(frozen=True)
class Refusal:
    stage: str
    code: str
    text: str

    def __str__(self) -> str:
        return f"{self.stage}: {self.text}"


class Exhausted(Exception):
    """A work budget (``effort_cap``) or the safety clock (``time_cap``) ran out."""

    def __init__(self, code: str, text: str):
        super().__init__(text)
        self.code = code


@dataclass
class Part:
    name: str
    times: np.ndarray       # (n,) s from the part's start
    positions: np.ndarray   # (n, 7) rad, columns pr2.arm_joints(arm)


@dataclass
class PushPlan:
    arm: str
    parts: list[Part]
    tool_path: np.ndarray   # (m, 3) tool frame positions along descent, push and retract lift (for display)
    stance: Stance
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
    code: str = ""          # one of CODES (empty when ok)
    stance: str = ""        # the plan's stance (when ok)


@dataclass
class PlanResult:
    index: int | None                    # the proposal that got the plan
    plan: PushPlan | None
    attempts: list[Attempt] = field(default_factory=list)
    elapsed: float = 0.0
    reason: str = ""                     # why no plan, overall
    safety_stop: bool = False            # the wall-clock safety stop ended the request


class Budget:
    """What one proposal may still spend, and the request's share; the safety clock beside."""

    def __init__(self, config: PlannerConfig, request: list[int], deadline: float):
        self.ik_left, self.checks_left = config.ik_budget, config.check_budget
        self.request, self.deadline = request, deadline  # request: [checks left], shared

    def solves(self, n: int) -> None:
        self.ik_left -= n
        if self.ik_left < 0:
            raise Exhausted("effort_cap", "IK budget used up")

    def checks(self, n: int = 1) -> None:
        self.checks_left -= n
        self.request[0] -= n
        if self.checks_left < 0 or self.request[0] < 0:
            raise Exhausted("effort_cap", "check budget used up" + (" (request)" if self.request[0] < 0 else ""))
        if self.checks_left % 256 == 0 and self.late():
            raise Exhausted("time_cap", "safety time stop")

    def late(self) -> bool:
        return time.perf_counter() > self.deadline


def arm_state(joints: dict[str, float], arm: str) -> np.ndarray:
    missing = [n for n in pr2.arm_joints(arm) if n not in joints]
    if missing:
        raise PlanningError(f"the joint state lacks {missing}")
    return np.array([joints[n] for n in pr2.arm_joints(arm)], dtype=np.float64)


class PushWorlds:
    """The world of one push: ``before`` as sensed (the reach); ``start`` less what lies ahead of
    the fingers' front (the gripper at the pre-push pose and on the descent); ``during`` less what
    the push moves (the push, backing off and rising); ``after`` with what was pushed predicted at
    the push's end (going home); ``top``, the height of what the push moves."""

    def __init__(self, before: World, start: np.ndarray, direction: np.ndarray, length: float,
                 config: PlannerConfig):
        self.before = before
        self.start, self.during, self.after, self.top = before.push_worlds(
            start, direction, length, config.corridor_half_width, config.pre_push_gap)


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


MIN_HALVED_STEP = 1e-4   # m: the shortest step a halving may make along a straight line


@dataclass(frozen=True)
class Line:
    """The tool's straight push of one stance: from ``pre`` to ``end`` (tool frame positions)."""
    stance: Stance
    R: np.ndarray
    pre: np.ndarray
    end: np.ndarray
    gap: float          # m the tool travels before its front reaches the start

    @staticmethod
    def of(stance: Stance, start: np.ndarray, direction: np.ndarray, up: np.ndarray, height: float,
           length: float, config: PlannerConfig, tip: float | None = None) -> "Line":
        """``height``: the start's above the table. The fingers' lowest point stays at least
        ``finger_height`` above the table; pointing down, it is put there, under the whole face,
        or at ``tip`` when given."""
        R = rotation(direction, up, stance)
        lowest = height - lead(R, -up)
        rise = (tip if tip is not None else config.finger_height) - lowest
        start = start + (rise if stance.pitch >= DOWN_PITCH else max(0.0, rise)) * up
        front, gap = lead(R, direction), config.pre_push_gap
        return Line(stance, R, start - (front + gap) * direction, start + (length - front) * direction, gap)


def push_line(stance: Stance, start: np.ndarray, direction: np.ndarray, length: float, before: World,
              at_start: World | StartView, config: PlannerConfig) -> Line:
    """The tool's push line for one stance. ``before``: the world as sensed; ``at_start``: less
    what lies ahead of the fingers' front (``PushWorlds.start``).

    Fingers pointing down whose gap holds a neighbour lower than the pushed object push above it,
    as a person would: the fingertips ``cloud_margin`` above the neighbour's top, if the fingers
    still cover at least ``min_contact`` of the object there and stay within ``max_tip_rise`` of
    the start. So the top object of a stack is pushed off the one under it, not with it. The
    counterfactual labeller calls this too, with a cloud of the objects' true surfaces."""
    height = float(before.height(start[None])[0])
    line = Line.of(stance, start, direction, before.normal, height, length, config)
    if stance.pitch < DOWN_PITCH:
        return line
    centre = line.pre + line.R[:, 0] * FINGER_CENTRE_X
    blocking = at_start.field.near_box(centre, line.R, FINGER_HALVES, config.cloud_margin)
    if not len(blocking):
        return line
    tip = float(at_start.height(blocking).max()) + config.cloud_margin + 0.002
    if tip > min(_object_top(before, start, direction, config) - config.min_contact, height + config.max_tip_rise):
        return line
    return Line.of(stance, start, direction, before.normal, height, length, config, tip=tip)


def _object_top(world: World, start: np.ndarray, direction: np.ndarray, config: PlannerConfig) -> float:
    """The height of what the fingers meet first: the cloud in the column just ahead of the
    start (as wide as the fingers, 2 cm deep)."""
    along, lateral = world.along_and_across(start, direction)
    ahead = (along > -config.pre_push_gap / 2) & (along < 0.02) & (lateral < FINGER_HALVES[1])
    return float(world.height(world.cloud[ahead]).max()) if ahead.any() else 0.0


class _Planner:
    """Plans one proposal with one arm over the stances; every failure is a Refusal."""

    def __init__(self, arm: str, worlds: PushWorlds, joints: dict[str, float], config: PlannerConfig,
                 budget: Budget, rng: np.random.Generator):
        self.arm, self.worlds, self.joints, self.config = arm, worlds, joints, config
        self.budget, self.rng = budget, rng
        self.world = worlds.before
        self.q0 = arm_state(joints, arm)
        self.torso = pr2.torso_lift(joints)
        self.checker = ArmChecker(arm, worlds.before, joints, config)
        self.lower, self.upper, self.continuous = ik.limits(arm)
        self.speeds = ik.velocities(arm) * config.joint_speed_fraction

    @cached_property
    def approach_checker(self) -> ArmChecker:  # the gripper near the pushed object, the links clear of all
        return ArmChecker(self.arm, self.worlds.before, self.joints, self.config, tool_world=self.worlds.start)

    @cached_property
    def push_checker(self) -> ArmChecker:  # during the push the pushed things stay ahead of the tool
        return ArmChecker(self.arm, self.worlds.during, self.joints, self.config)

    @cached_property
    def after_checker(self) -> ArmChecker:  # after it they lie further on
        return ArmChecker(self.arm, self.worlds.after, self.joints, self.config)

    def problem(self, checker: ArmChecker, q: np.ndarray, tool_in_cloud: bool = True) -> str | None:
        self.budget.checks()
        return checker.problem(q, tool_in_cloud)

    def plan(self, start: np.ndarray, direction: np.ndarray, length: float,
             shortest: float) -> tuple[PushPlan | None, Refusal | None]:
        """``length``: what the workspace allows of the push; ``shortest``: how short the arm's
        reach may cut it (``shortest_push`` of the proposal's own length)."""
        problem = self.problem(self.checker, self.q0)
        if problem:
            return None, Refusal("proposal", "arm_not_free", f"the current arm state is not free ({problem})")
        refusals: list[Refusal] = []
        for stance in self.config.stance_list():
            line = push_line(stance, start, direction, length, self.world, self.worlds.start, self.config)
            candidates, refusal = self._pre_push_solutions(line)
            if not candidates:
                refusals.append(refusal)
                continue
            for q_pre in candidates:
                plan, refusal = self._plan_from(q_pre, line, length, shortest)
                if plan is not None:
                    return plan, None
                refusals.append(refusal)
        return None, most_telling(refusals)

    def _pre_push_solutions(self, line: Line) -> tuple[list[np.ndarray], Refusal | None]:
        cfg = self.config
        self.budget.solves(cfg.ik_samples)
        found = ik.sample(self.arm, _pose(line.R, line.pre), self.torso, self.q0, cfg.ik_samples, self.rng.random())
        if len(found) == 0:
            return [], Refusal("pre-push", "out_of_reach",
                               f"{line.stance.name}: no IK solution within the joint limits")
        problems = [self.problem(self.approach_checker, q) for q in found]
        free = [q for q, p in zip(found, problems) if p is None]
        if not free:
            kinds = Counter(" ".join(p.split()[:2]) for p in problems if p)  # "table: forearm", "cloud: palm"
            codes = Counter(problem_code(p) for p in problems if p)
            code = "object_collision" if codes["object_collision"] else codes.most_common(1)[0][0]
            summary = ", ".join(f"{n} {kind}" for kind, n in kinds.most_common())
            return [], Refusal("pre-push", code,
                               f"{line.stance.name}: in collision (of {len(found)} IK solutions: {summary})")
        free.sort(key=lambda q: float(JOINT_WEIGHTS @ np.abs(q - self.q0)))
        return free[: cfg.ik_candidates], None

    def _plan_from(self, q_pre: np.ndarray, line: Line, length: float,
                   shortest: float) -> tuple[PushPlan | None, Refusal | None]:
        cfg, up = self.config, self.world.normal
        # the arm's reach may end the push early: a push still at least ``shortest`` long is kept
        span = length + line.gap
        push, refusal, reached = self._cartesian(q_pre, line.R, line.pre, line.end, self.push_checker, False, "push",
                                                 keep_from=min(1.0, (line.gap + shortest) / span))
        if push is None:
            return None, refusal
        end = line.pre + (line.end - line.pre) * reached
        pre_height = float(self.world.height(line.pre[None])[0])
        rise = max(cfg.approach_rise, self.worlds.top + cfg.approach_clearance - pre_height)
        descent, refusal, _ = self._cartesian(q_pre, line.R, line.pre, line.pre + rise * up, self.approach_checker,
                                              True, "descent")
        if descent is None:
            return None, refusal
        descent = descent[::-1]
        lift, refusal = self._lift(push[-1], line.R, end, (line.end - line.pre) / np.linalg.norm(line.end - line.pre))
        if lift is None:
            return None, refusal
        reach, refusal = self._joint_motion(self.checker, self.q0, descent[0], "reach")
        if reach is None:
            return None, refusal
        home = ik.unwrap(pr2.home_pose(self.arm), lift[-1], self.continuous)
        back, refusal = self._joint_motion(self.after_checker, lift[-1], home, "home")
        if back is None:
            return None, refusal
        parts = self._timed(reach, descent, push, lift, back)
        path = np.vstack([descent, push[1:], lift[1:]])
        tool = np.array([pr2.tool_pose(self.arm, q, self.torso)[:3, 3] for q in path])
        return PushPlan(self.arm, parts, tool, line.stance, reached * span - line.gap), None

    def _lift(self, q_end: np.ndarray, R: np.ndarray, end: np.ndarray,
              direction: np.ndarray) -> tuple[np.ndarray | None, Refusal | None]:
        """Back away from the pushed object, then rise above it."""
        cfg, up = self.config, self.world.normal
        back = end - cfg.back_off * direction
        rise = max(cfg.retract_lift, self.worlds.top + cfg.lift_clearance - float(self.world.height(end[None])[0]))
        lift, refusal, _ = self._cartesian(q_end, R, end, back, self.push_checker, False, "retract")
        if lift is None:
            return None, refusal
        more, refusal, _ = self._cartesian(lift[-1], R, back, back + rise * up, self.push_checker, False, "retract")
        if more is None:
            return None, refusal
        return np.vstack([lift, more[1:]]), None

    def _cartesian(self, q_from: np.ndarray, R: np.ndarray, p_from: np.ndarray, p_to: np.ndarray,
                   checker: ArmChecker, tool_in_cloud: bool, stage: str,
                   keep_from: float = 1.0) -> tuple[np.ndarray | None, Refusal | None, float]:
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
            self.budget.solves(len(ik.NUDGES))
            nxt = ik.nearest(self.arm, _pose(R, p_from + (p_to - p_from) * f), self.torso, q)
            where = f"at {100 * f:.0f} % of the line"
            if nxt is None:
                if done >= keep_from:
                    break
                return None, Refusal(stage, "out_of_reach", f"{where} out of reach"), done
            jump = float(np.abs(nxt - q).max())
            if jump > cfg.max_joint_step:
                # a gap too short to halve (floating point, or IK that jumps at one point of the
                # line however close one gets) is a discontinuity too, not an endless loop
                if halvings >= 3 or (f - done) * line < MIN_HALVED_STEP:
                    if done >= keep_from:
                        break
                    why = f"{where}: joints jump {jump:.2f} rad (no continuous IK)"
                    return None, Refusal(stage, "push_blocked", why), done
                fractions.append((done + f) / 2)
                halvings += 1
                continue
            problem = self.problem(checker, nxt, tool_in_cloud)
            if problem:
                return None, Refusal(stage, problem_code(problem), f"{where}: {problem}"), done
            fractions.pop()
            path.append(nxt)
            q, done, halvings = nxt, f, 0
        return np.array(path), None, done

    def _joint_motion(self, checker: ArmChecker, a: np.ndarray, b: np.ndarray,
                      stage: str) -> tuple[np.ndarray | None, Refusal | None]:
        """A free joint path a -> b (the gripper kept off the cloud): the straight motion when it
        is free, else LBKPIECE1's within its share of the check budget."""
        lower = np.where(self.continuous, np.minimum(a, b) - math.pi, self.lower)
        upper = np.where(self.continuous, np.maximum(a, b) + math.pi, self.upper)
        problem = self.problem(checker, b)
        if problem:
            return None, Refusal(stage, problem_code(problem), f"goal not free ({problem})")
        step = self.config.check_resolution * float(np.linalg.norm(upper - lower))

        def valid(q: np.ndarray) -> bool:
            return self.problem(checker, q) is None

        if straight_path_free(a, b, valid, step):
            return np.stack([a, b]), None
        checks = min(self.config.motion_checks, self.budget.checks_left)
        path, why = plan_joint_path(a, b, valid, lower, upper, checks, self.config.check_resolution,
                                    int(self.rng.integers(2**31 - 1)), stop=self.budget.late)
        if path is None:
            if self.budget.late():
                raise Exhausted("time_cap", "safety time stop")
            return None, Refusal(stage, "effort_cap", why)
        return path, None

    def _timed(self, reach: np.ndarray, descent: np.ndarray, push: np.ndarray, lift: np.ndarray,
               back: np.ndarray) -> list[Part]:
        """The parts with times: joint motions within the speed limits, Cartesian ones at the
        tool speeds (the descent is the end of the reach, the lift the start of the retract)."""
        cfg = self.config
        approach = np.vstack([reach, descent[1:]])
        approach_times = time_path(approach, self.speeds, cfg.min_segment_time, np.concatenate(
            [np.zeros(len(reach) - 1), np.full(len(descent) - 1, cfg.waypoint_step / cfg.approach_speed)]))
        step_time = cfg.waypoint_step / cfg.push_speed
        push_times = time_path(push, self.speeds / cfg.joint_speed_fraction, cfg.min_segment_time,
                               np.full(len(push) - 1, step_time))
        retract = np.vstack([lift, back[1:]])
        retract_times = time_path(retract, self.speeds, cfg.min_segment_time,
                                  np.concatenate([np.full(len(lift) - 1, step_time), np.zeros(len(back) - 1)]))
        return [Part("reach", approach_times, approach), Part("push", push_times, push),
                Part("retract", retract_times, retract)]


def most_telling(refusals: list[Refusal]) -> Refusal:
    """The refusal that got furthest (the push beats the pre-push pose, the reach beats the push),
    the first of those; an object collision among the pre-push refusals names objects as the cause."""
    if not refusals:
        return Refusal("proposal", "invalid_proposal", "no stance to try")
    furthest = max(STAGES.index(r.stage) for r in refusals)
    tied = [r for r in refusals if STAGES.index(r.stage) == furthest]
    return next((r for r in tied if r.code == "object_collision"), tied[0])


def push_direction(direction: np.ndarray, world: World) -> np.ndarray | None:
    """The unit push direction along the table; None if it is perpendicular to the table."""
    direction = direction - (direction @ world.normal) * world.normal
    norm = float(np.linalg.norm(direction))
    return direction / norm if norm >= 1e-6 else None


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


def shortest_push(length: float, config: PlannerConfig) -> float:
    """How short a push cut by the arm's reach (or the workspace) may end and still be made:
    ``min_push_fraction`` of its length, at most ``min_push_length``."""
    return min(config.min_push_length, config.min_push_fraction * length)


def arm_order(start: np.ndarray) -> list[str]:
    """The arm on the start's side first."""
    return ["left", "right"] if start[1] >= 0 else ["right", "left"]


def plan_proposal(start: np.ndarray, direction: np.ndarray, length: float, world: World,
                  joints: dict[str, float], config: PlannerConfig, seed: int,
                  budget: Budget | None = None) -> tuple[PushPlan | None, Refusal | None]:
    """A plan for one proposal with whichever arm has one (its side's arm first), or why not.
    Everything random in it is drawn from ``seed``; ``budget`` is what it may spend."""
    if not length > 0:
        return None, Refusal("proposal", "invalid_proposal", f"push length {length} is not positive")
    direction = push_direction(direction, world)
    if direction is None:
        return None, Refusal("proposal", "invalid_proposal", "the push direction is perpendicular to the table")
    allowed, shortest = workspace_length(start, direction, length, config), shortest_push(length, config)
    if allowed < min(length, shortest):
        return None, Refusal("proposal", "leaves_workspace",
                             f"the push would leave its object out of reach (its end beyond x {config.max_end_x} m "
                             f"or |y| {config.max_end_y} m after {100 * allowed:.0f} cm)")
    budget = budget or Budget(config, [config.request_checks], time.perf_counter() + config.safety_time)
    worlds = PushWorlds(world, start, direction, allowed, config)
    rng = np.random.default_rng(seed)
    refusals: list[tuple[str, Refusal]] = []
    try:
        for arm in arm_order(start):
            plan, refusal = _Planner(arm, worlds, joints, config, budget, rng).plan(start, direction, allowed, shortest)
            if plan is not None:
                return plan, None
            refusals.append((arm, refusal))
    except Exhausted as exc:
        best = Refusal("proposal", exc.code, str(exc))
        refusals.append(("stopped", best))
    else:
        best = most_telling([r for _, r in refusals])
    return None, Refusal(best.stage, best.code, "; ".join(f"{arm}: {r}" for arm, r in refusals))


def proposal_seed(request: int, index: int) -> int:
    return stable_hash(request, index)


def attempt_order(scores: np.ndarray, threshold: float, max_attempts: int,
                  lengths: np.ndarray | None = None) -> list[int]:
    """The proposals a plan request tries, in order: the positive ones, highest score first, ties
    by the longer push, then by index; at most ``max_attempts``."""
    return [int(i) for i in rank_order(scores, lengths) if is_positive(float(scores[i]), threshold)][:max_attempts]


def plan_ranked(starts: np.ndarray, directions: np.ndarray, lengths: np.ndarray, scores: np.ndarray,
                world: World, joints: dict[str, float], config: PlannerConfig | None = None,
                threshold: float | None = None, seed: int = 0) -> PlanResult:
    """Try the positive proposals in rank order (highest score first, ties by the longer push, at
    most ``max_attempts``);
    the first with a full plan wins. Proposal i draws from ``proposal_seed(seed, i)``."""
    config = config or PlannerConfig()
    began = time.perf_counter()
    request, deadline = [config.request_checks], began + config.safety_time
    threshold = config.positive_threshold if threshold is None else threshold
    positives = attempt_order(scores, threshold, config.max_attempts, lengths)
    result = PlanResult(None, None)
    if not positives:
        result.reason = "no positive proposal"
    for i in positives:
        if request[0] <= 0 or time.perf_counter() > deadline:
            result.safety_stop = request[0] > 0
            result.reason = ("the safety time stop" if result.safety_stop else "the request's check budget") + \
                f" ended the search after {len(result.attempts)} proposals"
            break
        now = time.perf_counter()
        plan, refusal = plan_proposal(starts[i], directions[i], float(lengths[i]), world, joints, config,
                                      proposal_seed(seed, i), Budget(config, request, deadline))
        result.attempts.append(Attempt(i, float(scores[i]), plan is not None, refusal.text if refusal else "",
                                       time.perf_counter() - now, plan.arm if plan else None,
                                       refusal.code if refusal else "", plan.stance.name if plan else ""))
        if plan is not None:
            result.index, result.plan = i, plan
            break
        result.safety_stop |= refusal.code == "time_cap"
    else:  # every positive tried, none planned
        if positives:
            result.reason = f"none of the {len(positives)} positive proposals tried has a plan"
    result.elapsed = time.perf_counter() - began
    return result
