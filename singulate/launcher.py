"""``singulate up``: the stack of compose.yaml as local processes on loopback.

Starts a Zenoh router (``python -m singulate.router``), a headless Rerun sink that saves
``<run dir>/recording.rrd``, and every service of compose.yaml; prefixes each child's log lines
with its name; waits until every service's liveliness token is seen; on stop, ends every child's
whole process group, so nothing is left running.
"""

from __future__ import annotations

import atexit
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from shared.protocol import new_run_id
from shared.session import SessionConfig, open_session
from singulate.compose import REPO_ROOT, ServiceSpec, services

log = logging.getLogger("singulate")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _wait_port(port: int, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not port_open(port):
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not open port {port} within {timeout:.0f} s")
        time.sleep(0.1)


def rerun_executable() -> str:
    found = shutil.which("rerun", path=os.path.dirname(sys.executable)) or shutil.which("rerun")
    if not found:
        raise RuntimeError("the rerun command (from rerun-sdk) is not installed")
    return found


@dataclass
class StackOptions:
    namespace: str = "singulate"
    router_port: int = 7447          # 0: pick a free port
    rerun_port: int = 9876           # 0: pick a free port
    web_viewer_port: int = 9090
    viewer: bool = False
    rerun: bool = True
    skip: tuple[str, ...] = ()
    only: tuple[str, ...] | None = None   # start just these services (tools that need a part)
    run_id: str = field(default_factory=new_run_id)
    run_dir: Path | None = None
    recording: str = "recording.rrd"       # file name in the run directory
    extra_env: dict[str, str] = field(default_factory=dict)


class _Child:
    def __init__(self, name: str, argv: list[str], env: dict[str, str]):
        self.name = name
        self.proc = subprocess.Popen(
            argv, env=env, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True, text=True, bufsize=1,
        )
        self._pump = threading.Thread(target=self._prefix_lines, daemon=True)
        self._pump.start()

    def _prefix_lines(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            sys.stdout.write(f"{self.name:>12} | {line}")
            sys.stdout.flush()

    def stop(self, grace: float) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop within %.0f s: killing it", self.name, grace)
        try:  # the whole group, whatever the leader did
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.proc.wait()


class Stack:
    def __init__(self, options: StackOptions):
        self.options = options
        self.children: list[_Child] = []
        self.specs: list[ServiceSpec] = [
            s for s in services()
            if s.name not in options.skip and (options.only is None or s.name in options.only)
        ]
        unknown = set(options.skip) - {s.name for s in services()}
        if unknown:
            raise ValueError(f"--skip names no service of compose.yaml: {sorted(unknown)}")
        self.run_dir = options.run_dir or (REPO_ROOT / "runs" / options.run_id)
        self.alive: set[tuple[str, str]] = set()
        self._alive_changed = threading.Condition()
        self._session: zenoh.Session | None = None
        self._stopped = False
        self.router_port: int | None = None
        self.rerun_port: int | None = None

    # ------------------------------------------------------------ lifecycle

    @property
    def session_config(self) -> SessionConfig:
        return SessionConfig(mode="client", connect=[f"tcp/127.0.0.1:{self.router_port}"], listen=[],
                             namespace=self.options.namespace)

    @property
    def rerun_url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.rerun_port}/proxy"

    def start(self) -> "Stack":
        atexit.register(self.stop)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        o = self.options
        self.router_port = o.router_port or free_port()
        if port_open(self.router_port):
            raise RuntimeError(f"port {self.router_port} is taken (another stack?): pass --router-port")
        self.children.append(_Child("router", [sys.executable, "-m", "singulate.router", "--listen",
                                               f"tcp/127.0.0.1:{self.router_port}"], self._env()))
        _wait_port(self.router_port, 30, "the Zenoh router")
        env = self._env()
        if o.rerun:
            self.rerun_port = o.rerun_port or free_port()
            recording = self.run_dir / o.recording
            self.children.append(_Child("rerun", [rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1",
                                                  "--port", str(self.rerun_port), "--save", str(recording)], env))
            _wait_port(self.rerun_port, 30, "the Rerun sink")
            env = self._env()
            if o.viewer:
                self.children.append(_Child("viewer", [rerun_executable(), "--serve-web", "--bind", "127.0.0.1",
                                                       "--web-viewer-port", str(o.web_viewer_port),
                                                       "--port", str(free_port()), self.rerun_url], env))
        self._session = open_session(self.session_config)
        self._session.liveliness().declare_subscriber(
            self.session_config.keys.all_alive, self._on_alive, history=True)
        for spec in self.specs:
            self.children.append(_Child(spec.name, spec.local_command(), env))
        return self

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env.update(self.session_config.env())
        env.update({
            "SINGULATE_RUN_ID": self.options.run_id,
            "SINGULATE_RERUN_RECORDING": self.options.run_id,
            "SINGULATE_RERUN_APP": "singulate",
            "PYTHONUNBUFFERED": "1",
            "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO_ROOT), env.get("PYTHONPATH")])),
        })
        env.pop("SINGULATE_RERUN_URL", None)
        if self.rerun_port is not None:
            env["SINGULATE_RERUN_URL"] = self.rerun_url
        env.update(self.options.extra_env)
        return env

    def _on_alive(self, sample: zenoh.Sample) -> None:
        parsed = self.session_config.keys.parse_alive(str(sample.key_expr))
        if parsed is None:
            return
        with self._alive_changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(parsed)
            else:
                self.alive.discard(parsed)
            self._alive_changed.notify_all()

    def roles_alive(self) -> set[str]:
        return {role for role, _ in self.alive}

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Block until every started service's liveliness token is seen."""
        wanted = {s.role for s in self.specs}
        deadline = time.monotonic() + timeout
        with self._alive_changed:
            while not wanted <= self.roles_alive():
                for child in self.children:
                    if child.proc.poll() is not None:
                        raise RuntimeError(f"{child.name} exited with code {child.proc.returncode} during start")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError(f"services not up after {timeout:.0f} s: {sorted(wanted - self.roles_alive())}")
                self._alive_changed.wait(min(left, 0.5))

    def failed_children(self) -> list[str]:
        return [f"{c.name} (exit {c.proc.returncode})" for c in self.children if c.proc.poll() is not None]

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        if self._session is not None:
            self._session.close()
        # services first, then the sink (so it saves what they sent), then the router
        for child in reversed(self.children):
            child.stop(grace=10.0 if child.name == "rerun" else 8.0)

    def __enter__(self) -> "Stack":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
