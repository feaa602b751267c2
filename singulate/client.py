"""A tool's connection to a stack: join a running one, or start what is needed for the call."""

from __future__ import annotations

import logging
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator
from urllib.parse import quote

import zenoh

from shared.client import request
from shared.frames import FrameSubscription
from shared.keys import Keys
from shared.liveliness import roles_alive
from shared.messages import ACK, FRAME, PROPOSALS, RESET_REQUEST
from shared.session import SessionConfig, open_session
from singulate.launcher import Stack, StackOptions, port_open

log = logging.getLogger("singulate")


@contextmanager
def connect(config: SessionConfig, need: tuple[str, ...], record_dir: Path | None = None,
            env: dict[str, str] | None = None, recording: str | None = None,
            viewer: bool = False) -> Iterator[zenoh.Session]:
    """A session to a stack serving the roles in ``need``; starts a private stack if none runs
    (with ``env`` for its services, recording to ``record_dir/recording`` when given; a running
    stack records on its own)."""
    router_port = _local_router_port(config)
    if router_port is None or port_open(router_port):
        session = open_session(config)
        missing = set(need) - roles_alive(session, config.keys)
        if not missing:
            log.info("joined the running stack on %s", ",".join(config.connect))
            try:
                yield session
            finally:
                session.close()
            return
        session.close()
        if router_port is None:
            raise RuntimeError(f"no {sorted(missing)} reachable on {config.connect}")
    log.info("no stack running: starting %s", ", ".join(need))
    options = StackOptions(namespace=config.namespace, router_port=0, rerun=record_dir is not None, rerun_port=0,
                           only=need, run_dir=record_dir, extra_env=dict(env or {}),
                           recording=recording or "recording.rrd", viewer=viewer and record_dir is not None)
    with Stack(options) as stack:
        if options.viewer:
            print(f"singulate: watch live at http://127.0.0.1:{options.web_viewer_port}"
                  f"?url={quote(stack.rerun_url, safe='')}  (or: rerun --connect {stack.rerun_url})", flush=True)
        stack.wait_ready()
        session = open_session(stack.session_config)
        try:
            yield session
        finally:
            session.close()


def running_stack(config: SessionConfig, need: tuple[str, ...]) -> set[tuple[str, str]] | None:
    """The (role, implementation) pairs alive on the stack ``connect`` would join, or None where it
    would start its own (no router on the local port, or a role missing)."""
    from shared.liveliness import implementations_alive

    router_port = _local_router_port(config)
    if router_port is not None and not port_open(router_port):
        return None
    session = open_session(config)
    try:
        alive = implementations_alive(session, config.keys)
    finally:
        session.close()
    return alive if set(need) <= {role for role, _ in alive} else None


def _local_router_port(config: SessionConfig) -> int | None:
    """The port of a loopback tcp router endpoint (one we could start ourselves), else None."""
    for endpoint in config.connect:
        if endpoint.startswith(("tcp/127.0.0.1:", "tcp/localhost:")):
            return int(endpoint.rsplit(":", 1)[1])
    return None


def frame_waiter(session: zenoh.Session, keys: Keys) -> FrameSubscription:
    return FrameSubscription(session, keys.frame, FRAME, kept=16)


def reset_and_perceive(session: zenoh.Session, keys: Keys, scene: dict, timeout: float = 120.0) -> tuple[dict, dict]:
    """Reset the robot to a scene; (the frame it published, perception's message for that frame)."""
    frames = frame_waiter(session, keys)
    results = FrameSubscription(session, keys.proposals, PROPOSALS, kept=16)
    try:
        ack = request(session, keys.reset, RESET_REQUEST, {"scene": scene}, ACK, timeout=timeout)
        if not ack["ok"]:
            raise RuntimeError(f"reset failed: {ack['error']}")
        return frames.wait(ack["frame_id"]), results.wait(ack["frame_id"])
    finally:
        frames.close()
        results.close()
