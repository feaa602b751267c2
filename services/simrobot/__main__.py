"""simrobot: ``python -m services.simrobot [--width W --height H] [zenoh session flags]``."""

from __future__ import annotations

import argparse

from services.simrobot.sim import CameraConfig
from shared.service import setup_logging
from shared.session import add_session_args, session_config_from_args


def main() -> None:
    parser = argparse.ArgumentParser(prog="simrobot", description=__doc__)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    parser.add_argument("--settle-time", type=float, default=3.0, help="max seconds of settling after a motion")
    add_session_args(parser)
    args = parser.parse_args()
    setup_logging()
    from services.simrobot.service import SimRobotService  # SAPIEN loads only once flags parse

    service = SimRobotService(session_config_from_args(args),
                              CameraConfig(width=args.width, height=args.height),
                              settle_time=args.settle_time)
    service.run()


if __name__ == "__main__":
    main()
