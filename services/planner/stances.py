"""The push repertoire: how the closed gripper is held for a push.

A stance gives the tool frame's orientation relative to the push direction ``d`` (horizontal):
the fingers point along ``yaw`` (rad from ``d``, counter-clockwise seen from above) and ``pitch``
(rad below the horizontal). At pitch pi/2 the fingers point straight down and ``yaw`` turns the
gripper about the vertical: yaw 0 presses the fingers' wide side (3.5 cm) into the object, pi/2
their narrow side. At smaller pitches the fingertips lead (yaw 0, as a person pokes) or the side
of the fingers sweeps (yaw +-pi/2). The stances are tried in the configured order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from services.planner.body import BOX_CENTRE_X, BOX_HALVES, BOX_PARTS
from shared.robot import pr2

# the closed fingers as a box in the tool frame: centre x and half sizes
_FINGERS = BOX_PARTS.index("fingers")
FINGER_CENTRE_X = float(BOX_CENTRE_X[_FINGERS]) - pr2.TOOL_X
FINGER_HALVES = BOX_HALVES[_FINGERS]


@dataclass(frozen=True)
class Stance:
    yaw: float
    pitch: float

    @property
    def name(self) -> str:
        return f"yaw {math.degrees(self.yaw):.0f} pitch {math.degrees(self.pitch):.0f}"


@lru_cache(maxsize=16)
def parse_all(text: str) -> tuple[Stance, ...]:
    """Space-separated ``"yaw,pitch"`` pairs (degrees), parsed once per settings text."""
    return tuple(parse(item) for item in text.split())


def parse(text: str) -> Stance:
    """``"yaw,pitch"`` in degrees."""
    yaw, pitch = (float(v) for v in text.split(","))
    return Stance(math.radians(yaw), math.radians(pitch))


def rotation(direction: np.ndarray, up: np.ndarray, stance: Stance) -> np.ndarray:
    """(3, 3) tool frame axes in base_footprint: x along the fingers, z the fingers' thin side
    (up-ish when the fingers are near level, along the yaw's heading when they point down)."""
    side = np.cross(up, direction)
    heading = math.cos(stance.yaw) * direction + math.sin(stance.yaw) * side
    x = math.cos(stance.pitch) * heading - math.sin(stance.pitch) * up
    z = math.sin(stance.pitch) * heading + math.cos(stance.pitch) * up
    return np.column_stack([x, np.cross(z, x), z])


DOWN_PITCH = 1.4  # rad: a stance this steep holds the fingers (about) vertical


def lead(R: np.ndarray, direction: np.ndarray) -> float:
    """How far the fingers reach past the tool frame along ``direction`` (m): the push's contact
    face, so the pre-push pose need stand only that far (plus a gap) behind the start."""
    local = R.T @ direction
    return float(FINGER_CENTRE_X * local[0] + FINGER_HALVES @ np.abs(local))
