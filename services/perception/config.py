"""Perception settings. Defaults follow the paper where it gives a value (l_a = 0.2 m, the longest
of the push lengths)."""

from __future__ import annotations

import math
from dataclasses import dataclass

DEFAULT_LENGTHS = (0.2, 0.1, 0.05)
MAX_LENGTH = 0.5   # m: no push is longer than the table is deep
LENGTHS_ENV = "SINGULATE_PUSH_LENGTHS"   # comma-separated metres: the alias of ``lengths``
ENV = {"lengths": LENGTHS_ENV}


@dataclass(frozen=True)
class PerceptionConfig:
    # working resolution: segmentation runs on every `stride`-th pixel; outputs are full resolution
    stride: int = 2
    # table plane (RANSAC)
    ransac_iterations: int = 150
    ransac_samples: int = 4000          # points scored per hypothesis
    plane_tolerance: float = 0.01       # m, inlier distance
    max_plane_tilt: float = math.radians(25.0)  # table normal vs base_footprint z
    min_table_share: float = 0.1        # of the valid depth a plane must cover; the highest such is the table
    seed: int = 0
    # what counts as standing on the table
    min_height: float = 0.008           # m above the plane
    max_height: float = 0.45            # m above the plane
    robot_margin: float = 0.03          # m around the arms' links that is never an object
    # surface-based over-segmentation
    depth_jump: float = 0.012           # m between neighbours at 1 m range (scales with range)
    normal_jump: float = math.radians(22.0)  # between neighbouring surface normals
    colour_jump: float = 60.0           # RGB distance (0..441) between neighbours
    min_segment_pixels: int = 30        # at working resolution; smaller patches merge or drop
    min_piece_pixels: int = 8           # an object's visible part smaller than this is dropped
    grow_pixels: int = 2                # boundary pixels join a segment this close (working px)
    # push handles and proposals
    handles_per_segment: int = 10
    handle_height_fraction: float = 0.5  # push at this fraction of the way from its object's bottom
    #                                      (the lowest point under its footprint) to the segment's top ...
    max_handle_rise: float = 0.03       # ... but at most this far above that bottom (tall objects tip)
    min_handle_height: float = 0.01     # m above the plane
    # m: each handle gives one proposal per length (in this order) whose end stays on the table; the
    # paper's one l_a = 0.2 m is ``lengths: [0.2]``. Shorter pushes free an object from a pile without
    # dragging its neighbours along (docs/protocol.md, "Push lengths")
    lengths: tuple[float, ...] = DEFAULT_LENGTHS
    max_proposals: int = 200
    hull_margin: float = 0.08           # m the end point must stay inside the table hull: the pushed
    #                                     object lies beyond it and may slide on (0 pushed objects off)
    angle_step: float = 0.05            # m along the push used to measure the image angle
    gripper_spot: float = 0.015         # m behind a handle where the gripper stands to push: a handle
    #                                     whose spot another object hides is dropped (see make_proposals)

    def __post_init__(self) -> None:
        positive = ("stride", "ransac_iterations", "ransac_samples", "plane_tolerance", "handles_per_segment",
                    "angle_step", "depth_jump", "normal_jump", "min_segment_pixels")
        bad = [name for name in positive if not getattr(self, name) > 0]
        bad += [name for name in ("max_proposals", "min_height", "robot_margin", "grow_pixels", "min_piece_pixels",
                                  "min_handle_height", "max_handle_rise", "hull_margin", "gripper_spot")
                if getattr(self, name) < 0]
        if not self.lengths or any(not (0.0 < length <= MAX_LENGTH) for length in self.lengths) \
                or len(set(self.lengths)) != len(self.lengths):
            bad.append(f"lengths (distinct, each in (0, {MAX_LENGTH}] m)")
        if not 0.0 <= self.handle_height_fraction <= 1.0:
            bad.append("handle_height_fraction")
        if not 0.0 < self.min_table_share <= 1.0:
            bad.append("min_table_share")
        if self.max_height <= self.min_height:
            bad.append("max_height")
        if bad:
            raise ValueError(f"perception settings out of range: {', '.join(bad)}")
