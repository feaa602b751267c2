"""simrobot: ``python -m services.simrobot [--width W --height H] [--settle-time S] [--config FILE.yaml]
[zenoh session flags]``."""

from __future__ import annotations

import argparse
import sys

from services.simrobot.config import SimRobotSettings
from shared.memory import pin_mmap_threshold
from shared.runner import ServiceEntry, run_service


def _flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--width", type=int, help="camera image width, px (default 960)")
    parser.add_argument("--height", type=int, help="camera image height, px (default 540)")
    parser.add_argument("--settle-time", type=float, help="max seconds of settling after a motion (default 3)")


def _build(config, settings: SimRobotSettings):
    from services.simrobot.service import SimRobotService  # SAPIEN loads only once flags parse
    from services.simrobot.sim import CameraConfig

    return SimRobotService(config, CameraConfig(width=settings.width, height=settings.height),
                           settle_time=settings.settle_time)


def _before(settings: SimRobotSettings) -> None:
    # each render frees and takes again three float32 pictures of 8.3 MB: from the heap, they
    # fragment it (simrobot grew in steps of about 16 MB over 500 trials); mapped, they go back
    pin_mmap_threshold()


ENTRY = ServiceEntry("simrobot", SimRobotSettings, _build, description=__doc__, flags=_flags, before=_before)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
