"""Planner settings: time caps, the push geometry, collision margins and trajectory speeds."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from shared.settings import settings_from_mapping


@dataclass(frozen=True)
class PlannerConfig:
    # which proposals are tried, and for how long
    max_attempts: int = 20             # positive proposals tried, in rank order
    time_per_proposal: float = 1.0     # s, both arms together
    total_time: float = 3.0            # s for the whole request
    # the push: tool frame (closed fingertips) path in base_footprint
    pre_push: float = 0.06             # m behind the start where the reach ends
    min_push_length: float = 0.08      # m past the start a push cut short by the arm's reach keeps
    # the push's end stays where the arms reach again (base_footprint x <= max_end_x, |y| <= max_end_y):
    # pushed farther, an object is out of reach for every later push
    max_end_x: float = 0.90
    max_end_y: float = 0.45
    min_tool_height: float = 0.03      # m above the table for the tool frame (fingers clear it)
    tool_pitch: float = 0.45           # rad the fingers point down from the push direction ...
    pitch_spread: float = 0.25         # ... then steps of this, nearest first ...
    max_pitch: float = 1.2             # ... between 0 (level) and this
    waypoint_step: float = 0.01        # m between IK waypoints of Cartesian motions
    max_joint_step: float = 0.2        # rad any joint may change between neighbouring waypoints
    back_off: float = 0.03             # m the tool backs away from the pushed object after the push ...
    retract_lift: float = 0.10         # ... then rises at least this far, and this much above
    lift_clearance: float = 0.05       #     the top of what it pushed, before going home
    ik_samples: int = 24               # upper-arm roll values sampled for the pre-push pose
    ik_candidates: int = 4             # pre-push IK solutions tried per arm, nearest first
    # speeds (the PR2's velocity limits scaled down)
    push_speed: float = 0.08           # m/s of the tool along the push
    joint_speed_fraction: float = 0.4  # of each joint's velocity limit, for reach and retract
    min_segment_time: float = 0.05     # s between two trajectory points
    # collision world, from the frame's depth and the table plane
    cloud_stride: int = 2              # every n-th pixel of the depth image
    voxel: float = 0.01                # m, distance field resolution
    min_obstacle_height: float = 0.012 # m above the plane: lower points are the table itself
    max_obstacle_range: float = 1.6    # m from the base: farther points cannot be reached
    robot_margin: float = 0.03         # m around the arms' links: the robot's own points
    cloud_margin: float = 0.005        # m kept between link spheres and the cloud (the distance field
    #                                    adds up to a voxel diagonal on top)
    corridor_half_width: float = 0.08  # m: cloud points this close to the push line, ahead of the
    #                                    start, move with the push and do not block the arm there
    table_margin: float = 0.008        # m kept between any link and the table plane
    hull_margin: float = 0.02          # m the seen table hull is grown by
    body_margin: float = 0.02          # m kept between the arm and the body, other arm included
    # OMPL
    check_resolution: float = 0.002    # fraction of the joint space's extent between checks
    seed: int = 0

    def __post_init__(self) -> None:
        non_negative = ("pre_push", "min_push_length", "max_end_x", "max_end_y", "back_off", "lift_clearance", "min_tool_height", "pitch_spread", "tool_pitch", "retract_lift", "robot_margin",
                        "cloud_margin", "table_margin", "hull_margin", "body_margin", "min_obstacle_height", "seed")
        bad = [f.name for f in fields(self) if f.name not in non_negative and not getattr(self, f.name) > 0]
        bad += [name for name in non_negative if getattr(self, name) < 0]
        if not 0 <= self.tool_pitch <= self.max_pitch < 1.5 or self.check_resolution >= 0.1 or self.joint_speed_fraction > 1.0:
            bad.append("tool_pitch / check_resolution / joint_speed_fraction")
        if bad:
            raise ValueError(f"planner settings out of range: {', '.join(bad)}")

    @classmethod
    def from_mapping(cls, values: Any) -> "PlannerConfig":
        return settings_from_mapping(cls, values, "planner")

    def pitches(self) -> list[float]:
        """The tool pitches to try, the preferred one first."""
        if self.pitch_spread == 0:
            return [self.tool_pitch]
        steps = int(self.max_pitch / self.pitch_spread) + 1
        options = [self.tool_pitch + k * self.pitch_spread for k in range(-steps, steps + 1)]
        options = [p for p in options if -1e-9 <= p <= self.max_pitch + 1e-9]
        return sorted(options, key=lambda p: abs(p - self.tool_pitch))
