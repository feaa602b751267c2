"""One set of Zenoh session flags for every service and tool, from arguments or the environment.

Flags (environment variable in brackets):
  --mode      client | peer | router            [SINGULATE_ZENOH_MODE, default client]
  --connect   endpoints to connect to, repeated [SINGULATE_ZENOH_CONNECT, comma-separated,
                                                 default tcp/127.0.0.1:7447]
  --listen    endpoints to listen on, repeated  [SINGULATE_ZENOH_LISTEN, comma-separated]
  --namespace key prefix of this stack          [SINGULATE_NAMESPACE, default singulate]
  --zenoh-config  a Zenoh JSON5 config file applied first (TLS, access control)
                                                [SINGULATE_ZENOH_CONFIG]
Multicast scouting is always off: a stack only talks to the endpoints it is given. Services are
clients of one router by default (peers would need listen endpoints of their own to reach each
other); opening a session waits until a connect endpoint answers, so a service may start before
its router.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, field

import zenoh

from shared.keys import Keys, default_namespace

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
MODES = ("client", "peer", "router")


def _env_list(name: str, default: list[str]) -> list[str]:
    raw = os.environ.get(name)
    return [e.strip() for e in raw.split(",") if e.strip()] if raw is not None else default


@dataclass
class SessionConfig:
    mode: str = "client"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: list[str] = field(default_factory=list)
    namespace: str = "singulate"
    config_file: str | None = None

    @classmethod
    def from_env(cls) -> "SessionConfig":
        return cls(
            mode=os.environ.get("SINGULATE_ZENOH_MODE", "client"),
            connect=_env_list("SINGULATE_ZENOH_CONNECT", [DEFAULT_ROUTER]),
            listen=_env_list("SINGULATE_ZENOH_LISTEN", []),
            namespace=default_namespace(),
            config_file=os.environ.get("SINGULATE_ZENOH_CONFIG") or None,
        )

    @property
    def keys(self) -> Keys:
        return Keys(self.namespace)

    def env(self) -> dict[str, str]:
        """The environment variables that give a child process this same configuration."""
        env = {
            "SINGULATE_ZENOH_MODE": self.mode,
            "SINGULATE_ZENOH_CONNECT": ",".join(self.connect),
            "SINGULATE_ZENOH_LISTEN": ",".join(self.listen),
            "SINGULATE_NAMESPACE": self.namespace,
        }
        if self.config_file:
            env["SINGULATE_ZENOH_CONFIG"] = self.config_file
        return env

    def zenoh_config(self) -> zenoh.Config:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode {self.mode!r} is not one of {MODES}")
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if self.mode != "router":  # wait for (and keep retrying) the connect endpoints
            conf.insert_json5("connect/exit_on_failure", "false")
            conf.insert_json5("connect/timeout_ms", "-1")
        return conf


def add_session_args(parser: argparse.ArgumentParser) -> None:
    env = SessionConfig.from_env()
    group = parser.add_argument_group("zenoh session")
    group.add_argument("--mode", choices=MODES, default=env.mode)
    group.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                       help=f"endpoint to connect to (default {','.join(env.connect)})")
    group.add_argument("--listen", "-l", action="append", metavar="ENDPOINT")
    group.add_argument("--namespace", default=env.namespace)
    group.add_argument("--zenoh-config", default=env.config_file, metavar="FILE")


def session_config_from_args(args: argparse.Namespace) -> SessionConfig:
    env = SessionConfig.from_env()
    return SessionConfig(
        mode=args.mode,
        connect=args.connect or env.connect,
        listen=args.listen or env.listen,
        namespace=args.namespace,
        config_file=args.zenoh_config,
    )


def open_session(config: SessionConfig) -> zenoh.Session:
    zenoh.try_init_log_from_env()
    return zenoh.open(config.zenoh_config())
