"""One set of Zenoh session flags for every service and tool, from arguments or the environment.

Flags (environment variable in brackets):
  --mode      client | peer | router            [SINGULATE_ZENOH_MODE, default client]
  --connect   endpoints to connect to, repeated [SINGULATE_ZENOH_CONNECT, comma-separated,
                                                 default tcp/127.0.0.1:7447]
  --listen    endpoints to listen on, repeated  [SINGULATE_ZENOH_LISTEN, comma-separated]
  --namespace key prefix of this stack          [SINGULATE_NAMESPACE, default singulate]
  --zenoh-config  a Zenoh JSON5 config file applied first (TLS, access control)
                                                [SINGULATE_ZENOH_CONFIG]
  --tls-dir   certificates of a multi-host run: ca.pem, IDENTITY.pem, IDENTITY.key
                                                [SINGULATE_ZENOH_TLS_DIR]
  --identity  whose certificate this session shows [SINGULATE_ZENOH_IDENTITY, default: the
                                                 service's role; tools "operator"]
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
    tls_dir: str | None = None
    identity: str | None = None

    @classmethod
    def from_env(cls) -> "SessionConfig":
        return cls(
            mode=os.environ.get("SINGULATE_ZENOH_MODE", "client"),
            connect=_env_list("SINGULATE_ZENOH_CONNECT", [DEFAULT_ROUTER]),
            listen=_env_list("SINGULATE_ZENOH_LISTEN", []),
            namespace=default_namespace(),
            config_file=os.environ.get("SINGULATE_ZENOH_CONFIG") or None,
            tls_dir=os.environ.get("SINGULATE_ZENOH_TLS_DIR") or None,
            identity=os.environ.get("SINGULATE_ZENOH_IDENTITY") or None,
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
        for name, value in (("CONFIG", self.config_file), ("TLS_DIR", self.tls_dir)):
            if value:
                env[f"SINGULATE_ZENOH_{name}"] = value
        return env   # not the identity: each child shows its own

    def zenoh_config(self) -> zenoh.Config:
        if self.mode not in MODES:
            raise ValueError(f"zenoh mode {self.mode!r} is not one of {MODES}")
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        conf.insert_json5("scouting/multicast/enabled", "false")
        # zenoh maps each publisher's shared-memory pool into every subscriber on the host and never
        # unmaps the pool of a publisher that died: ~19 MB per restarted service in each of its
        # subscribers. So frames go over TCP, with room for a whole frame's fragments in flight.
        conf.insert_json5("transport/shared_memory/enabled", "false")
        conf.insert_json5("transport/link/tx/queue/size/data", "16")
        conf.insert_json5("transport/link/tcp/so_sndbuf", "4194304")
        conf.insert_json5("transport/link/tcp/so_rcvbuf", "4194304")
        if self.mode != "router":  # wait for (and keep retrying) the connect endpoints
            conf.insert_json5("connect/exit_on_failure", "false")
            conf.insert_json5("connect/timeout_ms", "-1")
        if self.tls_dir:
            self._insert_tls(conf)
        return conf

    def _insert_tls(self, conf: zenoh.Config) -> None:
        """The run's CA and this identity's certificate, for listening and connecting alike."""
        base = os.path.abspath(self.tls_dir or ".")
        identity = self.identity or ("router" if self.mode == "router" else "operator")
        paths = {"root_ca_certificate": "ca.pem"}
        for side in ("listen", "connect"):
            paths |= {f"{side}_certificate": f"{identity}.pem", f"{side}_private_key": f"{identity}.key"}
        for name, file in paths.items():
            path = os.path.join(base, file)
            if not os.path.isfile(path):
                raise FileNotFoundError(f"TLS: {path} is missing (identity {identity!r}, {self.tls_dir})")
            conf.insert_json5(f"transport/link/tls/{name}", json.dumps(path))


def add_session_args(parser: argparse.ArgumentParser) -> None:
    env = SessionConfig.from_env()
    group = parser.add_argument_group("zenoh session")
    group.add_argument("--mode", choices=MODES, default=env.mode, help="Zenoh session mode")
    group.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                       help=f"endpoint to connect to (default {','.join(env.connect)})")
    group.add_argument("--listen", "-l", action="append", metavar="ENDPOINT",
                       help="endpoint to listen on (default none)")
    group.add_argument("--namespace", default=env.namespace, help="the key prefix NS of every topic (docs/protocol.md)")
    group.add_argument("--zenoh-config", default=env.config_file, metavar="FILE",
                       help="a Zenoh JSON5 configuration to start from (default none)")
    group.add_argument("--tls-dir", default=env.tls_dir, metavar="DIR",
                       help="certificates for TLS endpoints (docs/deployment.md; default none)")
    group.add_argument("--identity", default=env.identity, help="whose certificate to present over TLS (default none)")


def session_config_from_args(args: argparse.Namespace) -> SessionConfig:
    env = SessionConfig.from_env()
    return SessionConfig(
        mode=args.mode,
        connect=args.connect or env.connect,
        listen=args.listen or env.listen,
        namespace=args.namespace,
        config_file=args.zenoh_config,
        tls_dir=args.tls_dir,
        identity=args.identity,
    )


def open_session(config: SessionConfig) -> zenoh.Session:
    zenoh.try_init_log_from_env()
    return zenoh.open(config.zenoh_config())
