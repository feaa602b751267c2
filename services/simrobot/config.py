"""simrobot settings: the head camera's image size and the settling after a motion."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SimRobotSettings:
    width: int = 960            # px of the head camera's images (the paper's Kinect 2, halved)
    height: int = 540
    settle_time: float = 3.0    # s of simulated settling after a motion, at most

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.settle_time < 0:
            raise ValueError(f"simrobot settings out of range: {self}")
