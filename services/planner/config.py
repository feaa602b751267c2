"""Planner settings: the push repertoire, work budgets, collision margins and trajectory speeds."""

from __future__ import annotations

from dataclasses import dataclass, fields

from services.planner.stances import Stance, parse_all
from shared.protocol import DEFAULT_POSITIVE_THRESHOLD, POSITIVE_THRESHOLD_ENV

ENV = {"positive_threshold": POSITIVE_THRESHOLD_ENV}   # settings field -> its environment alias

# fingers down at every 45 degrees of yaw (wide side first), then tilted and sideways sweeps, then
# the fingertips leading at the old pitches: "yaw,pitch" in degrees, tried in this order
DEFAULT_STANCES = ("0,90 180,90 90,90 -90,90 45,90 -45,90 135,90 -135,90 "
                   "0,70 90,65 -90,65 0,50 0,26 90,40 -90,40 180,75 45,60 -45,60")


@dataclass(frozen=True)
class PlannerConfig:
    # which proposals are tried, and how much work each may cost (counted, not timed: a plan does
    # not depend on the machine's load)
    max_attempts: int = 20             # positive proposals tried, in rank order
    positive_threshold: float = DEFAULT_POSITIVE_THRESHOLD   # a proposal is positive when its score >= this
    ik_budget: int = 12000             # ikfast solves per proposal, both arms together
    check_budget: int = 60000          # configurations checked per proposal (OMPL's included)
    motion_checks: int = 6000          # ... of which one LBKPIECE1 joint motion may use
    request_checks: int = 250000       # configurations checked per request
    safety_time: float = 30.0          # s: wall-clock stop for a request (a fault, not a budget)
    # the repertoire: gripper stances, and how the tool gets to the push
    stances: str = DEFAULT_STANCES
    pre_push_gap: float = 0.01         # m between the fingers' front and the start at the pre-push pose
    approach_rise: float = 0.06        # m above the pre-push pose the reach ends, then descends ...
    approach_clearance: float = 0.03   # ... and at least this much above what the push moves
    min_push_length: float = 0.08      # m past the start a push cut short by the arm's reach keeps ...
    min_push_fraction: float = 0.4     # ... or this share of its length, if less (a 5 cm push: 2 cm)
    # the push's end stays where the arms reach again (base_footprint x <= max_end_x, |y| <= max_end_y):
    # pushed farther, an object is out of reach for every later push
    max_end_x: float = 0.90
    max_end_y: float = 0.45
    finger_height: float = 0.012       # m above the table for the fingers' lowest point: at least
    #                                    that, exactly that when they point down (their face covers the object) ...
    min_contact: float = 0.02          # ... unless a lower neighbour fills the gap: then above it, if
    #                                    this much of the object's side stays under the fingers
    max_tip_rise: float = 0.03         #     and the fingertips stay this close above the start (the
    #                                    handle's height: on a stacked pile the top is another object)
    waypoint_step: float = 0.01        # m between IK waypoints of Cartesian motions
    max_joint_step: float = 0.2        # rad any joint may change between neighbouring waypoints
    back_off: float = 0.02             # m the tool backs away from the pushed object after the push ...
    retract_lift: float = 0.10         # ... then rises at least this far, and this much above
    lift_clearance: float = 0.05       #     the top of what it pushed, before going home
    ik_samples: int = 12               # upper-arm roll values sampled for the pre-push pose
    ik_candidates: int = 3             # pre-push IK solutions tried per arm and stance, nearest first
    # speeds (the PR2's velocity limits scaled down)
    push_speed: float = 0.08           # m/s of the tool along the push
    approach_speed: float = 0.10       # m/s of the tool descending to the pre-push pose
    joint_speed_fraction: float = 0.4  # of each joint's velocity limit, for reach and retract
    min_segment_time: float = 0.05     # s between two trajectory points
    # collision world, from the frame's depth and the table plane
    cloud_stride: int = 2              # every n-th pixel of the depth image
    min_obstacle_height: float = 0.012 # m above the plane: lower points are the table itself
    max_obstacle_range: float = 1.6    # m from the base: farther points cannot be reached
    robot_margin: float = 0.03         # m around the arms' links: the robot's own points
    cloud_margin: float = 0.006        # m kept between link spheres and the nearest cloud point
    corridor_half_width: float = 0.08  # m: cloud points this close to the push line, ahead of the
    #                                    start, move with the push and do not block the arm there
    table_margin: float = 0.008        # m kept between any link and the table plane
    hull_margin: float = 0.02          # m the seen table hull is grown by ...
    table_back_to_x: float = 0.0       # ... and run back to this x (the camera does not see the near edge)
    body_margin: float = 0.02          # m kept between the arm and the body, other arm included
    # OMPL
    check_resolution: float = 0.002    # fraction of the joint space's extent between checks
    seed: int = 0                      # mixed into every request's seed (the run's --seed comes in the context)

    def __post_init__(self) -> None:
        non_negative = ("pre_push_gap", "min_push_length", "max_end_x", "max_end_y", "back_off", "lift_clearance",
                        "finger_height", "retract_lift", "robot_margin", "approach_clearance",
                        "cloud_margin", "table_margin", "hull_margin", "body_margin", "min_obstacle_height", "seed",
                        "table_back_to_x", "positive_threshold")
        bad = [f.name for f in fields(self) if f.type != "str" and f.name not in non_negative
               and not getattr(self, f.name) > 0]
        bad += [name for name in non_negative if getattr(self, name) < 0]
        if not 0.0 <= self.positive_threshold <= 1.0:
            bad.append("positive_threshold")
        if self.check_resolution >= 0.1 or self.joint_speed_fraction > 1.0 or self.motion_checks > self.check_budget:
            bad.append("check_resolution / joint_speed_fraction / motion_checks")
        try:
            if not self.stance_list():
                bad.append("stances")
        except ValueError:
            bad.append("stances (\"yaw,pitch\" in degrees, space-separated)")
        if bad:
            raise ValueError(f"planner settings out of range: {', '.join(bad)}")

    def stance_list(self) -> list[Stance]:
        """The stances to try, in order; pitches lie in (0, 90] degrees."""
        out = list(parse_all(self.stances))
        if any(not 0 < s.pitch <= 1.5708 + 1e-6 for s in out):
            raise ValueError("a stance's pitch must lie in (0, 90] degrees")
        return out
