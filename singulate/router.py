"""A Zenoh router as a Python session: ``python -m singulate.router --listen ENDPOINT``."""

from __future__ import annotations

import argparse
import logging

from shared.service import StopOnSignal, setup_logging
from shared.session import SessionConfig, open_session


def main() -> None:
    parser = argparse.ArgumentParser(prog="singulate-router", description=__doc__)
    parser.add_argument("--listen", "-l", action="append", required=True, metavar="ENDPOINT")
    parser.add_argument("--zenoh-config", default=None, metavar="FILE")
    args = parser.parse_args()
    setup_logging()
    stop = StopOnSignal()
    env = SessionConfig.from_env()   # TLS directory and identity, for a secure run
    config = SessionConfig(mode="router", connect=[], listen=args.listen, config_file=args.zenoh_config,
                           tls_dir=env.tls_dir, identity=env.identity)
    with open_session(config):
        logging.getLogger("router").info("listening on %s", ", ".join(args.listen))
        while not stop.wait(0.5):
            pass


if __name__ == "__main__":
    main()
