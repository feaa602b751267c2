"""``singulate up``: the stack of compose.yaml as local processes on loopback.

Starts a Zenoh router (``python -m singulate.router``), a headless Rerun sink that saves
``<run dir>/recording.rrd``, and every service of compose.yaml; prefixes each child's log lines
with its name; waits until every service's liveliness token is seen. A child that exits while
the stack runs is started again after a backoff (1, 2, 4 ... 30 s; logged), the router on its
own port and the sink into a new recording file. With ``lanes`` N, every service runs N times,
once per lane namespace ``<namespace>-lane<i>`` (its own recording, ``<run id>-lane<i>``, in the
one sink), all on the one router. On stop, every child's whole process group
ends; a child also gets SIGTERM if the launcher itself dies (even by SIGKILL), so nothing is
left running.
"""

from __future__ import annotations

import atexit
import ctypes
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import zenoh

from shared.keys import Keys
from shared.liveliness import AliveWatch
from shared.protocol import new_run_id
from shared.session import SessionConfig, open_session
from singulate.compose import REPO_ROOT, ServiceSpec, services
from singulate.lanes import lane_namespace

log = logging.getLogger("singulate")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def sink_command(port: int, recording: Path) -> list[str]:
    """A headless Rerun sink on loopback that saves what it receives into ``recording``."""
    return [rerun_executable(), "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port), "--save", str(recording)]


def compact_recording(path: Path, timeout: float = 600.0) -> bool:
    """Rewrite a saved recording with its chunks compacted (``rerun rrd optimize``): the sink
    saves each logged batch as its own chunk, and a viewer loads thousands of tiny chunks
    slowly. The original stays if the optimizer fails; True when the file was replaced."""
    if not path.is_file():
        return False
    partial = path.with_name(path.name + ".compacting")
    try:
        done = subprocess.run([rerun_executable(), "rrd", "optimize", str(path), "-o", str(partial)],
                              capture_output=True, text=True, timeout=timeout)
        if done.returncode != 0 or not partial.is_file() or partial.stat().st_size == 0:
            log.warning("compacting %s failed (%s): kept as saved", path, done.stderr.strip()[-300:])
            return False
        os.replace(partial, path)
        return True
    except (OSError, subprocess.TimeoutExpired, RuntimeError) as exc:
        log.warning("compacting %s failed: %s: kept as saved", path, exc)
        return False
    finally:
        partial.unlink(missing_ok=True)


def _wait_port(port: int, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not port_open(port):
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not open port {port} within {timeout:.0f} s")
        time.sleep(0.1)


def rerun_executable() -> str:
    """The rerun binary itself: the ``rerun`` script of the wheel runs it as a grandchild, which
    the parent-death signal would not reach."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / "rerun"
        if os.access(binary, os.X_OK):
            return str(binary)
    except ImportError:
        pass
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
    lanes: int = 0   # N > 0: N whole stacks under <namespace>-lane0 .. -lane<N-1>, one router (singulate/lanes.py)
    labeller: bool = False   # also compose.yaml's labeller (privileged: counterfactual labels, per lane)
    join: SessionConfig | None = None   # the router to join instead of starting one (``singulate lane``)


BACKOFF_S = (1.0, 2.0, 4.0, 8.0, 16.0, 30.0)
# rankers that read ground truth: never in the default stack, started in the ranker's place only
# when asked for by name (``--ranker oracle``); they live outside services/
PRIVILEGED_RANKERS = {"oracle": "privileged.oracle", "oracle2": "privileged.oracle2"}
STABLE_S = 60.0       # a child that ran this long starts its backoff over
_PR_SET_PDEATHSIG = 1
try:  # looked up once here: the child between fork and exec should call, not load, anything
    _prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux: stop() still ends the group
    _prctl = None


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the launcher's thread that started it ends."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")   # colour and cursor codes


class _Child:
    """One process of the stack; ``argv(k)`` gives the command of its k-th start (0 first)."""

    def __init__(self, name: str, argv: Callable[[int], list[str]], env: dict[str, str], restart: bool = True):
        self.name, self.argv, self.env, self.restart = name, argv, env, restart
        self.starts = 0
        self.failures = 0               # exits in a row that came sooner than STABLE_S
        self.restart_at: float | None = None
        self._spawn()

    def _spawn(self) -> None:
        self.proc = subprocess.Popen(
            self.argv(self.starts), env=self.env, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True, text=True, bufsize=1, preexec_fn=_die_with_parent,
        )
        self.started = time.monotonic()
        self.starts += 1
        threading.Thread(target=self._prefix_lines, args=(self.proc,), daemon=True).start()

    def _prefix_lines(self, proc: subprocess.Popen) -> None:
        """The service's output on this tool's stderr (stdout is the tool's result), each line
        under its name; colour codes only for a terminal."""
        assert proc.stdout is not None
        plain = not sys.stderr.isatty()
        for line in proc.stdout:
            sys.stderr.write(f"{self.name:>12} | {ANSI.sub('', line) if plain else line}")
            sys.stderr.flush()

    def supervise(self) -> None:
        """Called now and then while the stack runs: schedule, then do, the restart of an exit."""
        if not self.restart or self.proc.poll() is None:
            return
        now = time.monotonic()
        if self.restart_at is None:
            ran = now - self.started
            self.failures = self.failures + 1 if ran < STABLE_S else 1
            delay = BACKOFF_S[min(self.failures, len(BACKOFF_S)) - 1]
            self.restart_at = now + delay
            log.warning("%s exited with code %s after %.0f s: restarting it in %.0f s (restart %d)", self.name,
                        self.proc.returncode, ran, delay, self.starts)
        elif now >= self.restart_at:
            self.restart_at = None
            self._kill_group()
            self._spawn()
            log.warning("%s restarted (pid %d)", self.name, self.proc.pid)

    def _kill_group(self) -> None:
        try:  # the whole group, whatever the leader did
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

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
        self._kill_group()
        self.proc.wait()


class Stack:
    def __init__(self, options: StackOptions):
        self.options = options
        self.children: list[_Child] = []
        known = services() + (services(kind="labeller") if options.labeller else [])
        self.specs: list[ServiceSpec] = [
            s for s in known if s.name not in options.skip and (options.only is None or s.name in options.only)
        ]
        unknown = set(options.skip) - {s.name for s in known}
        if unknown:
            raise ValueError(f"--skip names no service of compose.yaml: {sorted(unknown)}")
        self.run_dir = options.run_dir or (REPO_ROOT / "runs" / options.run_id)
        self.watch: AliveWatch | None = None
        self.lane_watches: dict[str, AliveWatch] = {}
        self._session: zenoh.Session | None = None
        self._stopped = False
        self._supervisor_done = threading.Event()
        self.router_port: int | None = None
        self.rerun_port: int | None = None

    # ------------------------------------------------------------ lifecycle

    @property
    def session_config(self) -> SessionConfig:
        if self.options.join is not None:
            return replace(self.options.join, namespace=self.options.namespace, identity=None)
        return SessionConfig(mode="client", connect=[f"tcp/127.0.0.1:{self.router_port}"], listen=[],
                             namespace=self.options.namespace)

    @property
    def rerun_url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.rerun_port}/proxy"

    def start(self) -> "Stack":
        atexit.register(self.stop)
        o = self.options
        if o.rerun:   # only the recording goes there: a stack that records nothing leaves no empty run directory
            self.run_dir.mkdir(parents=True, exist_ok=True)
        if o.join is None:
            self._start_router()
        env = self._env()
        if o.rerun:
            self.rerun_port = o.rerun_port or free_port()
            self.children.append(_Child("rerun", lambda k: sink_command(self.rerun_port, self.recording_path(k)), env))
            _wait_port(self.rerun_port, 30, "the Rerun sink")
            env = self._env()
            if o.viewer:
                web = [rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port",
                       str(o.web_viewer_port), "--port", str(free_port()), self.rerun_url]
                self.children.append(_Child("viewer", lambda k: web, env))
        self._session = open_session(self.session_config)
        self.watch = AliveWatch(self._session, self.session_config.keys)
        self.lane_watches = {ns: AliveWatch(self._session, Keys(ns)) for ns in self.lane_namespaces}
        for spec in self.specs:
            command = spec.local_command()
            if spec.role == "ranker" and env.get("SINGULATE_RANKER") in PRIVILEGED_RANKERS:
                command = [sys.executable, "-m", PRIVILEGED_RANKERS[env["SINGULATE_RANKER"]]]
            if not o.lanes:
                self.children.append(_Child(spec.name, lambda k, command=command: command, env))
            for i, namespace in enumerate(self.lane_namespaces):   # a recording per lane, in one sink
                lane_env = env | {"SINGULATE_NAMESPACE": namespace,
                                  "SINGULATE_RERUN_RECORDING": f"{o.run_id}-lane{i}"}
                self.children.append(_Child(f"{spec.name}.lane{i}", lambda k, command=command: command, lane_env))
        threading.Thread(target=self._supervise, name="supervisor", daemon=True).start()
        return self

    def _start_router(self) -> None:
        self.router_port = self.options.router_port or free_port()
        if port_open(self.router_port):
            raise RuntimeError(f"port {self.router_port} is taken (another stack?): pass --router-port")
        router = [sys.executable, "-m", "singulate.router", "--listen", f"tcp/127.0.0.1:{self.router_port}"]
        self.children.append(_Child("router", lambda k: router, self._env()))
        _wait_port(self.router_port, 30, "the Zenoh router")

    @property
    def lane_namespaces(self) -> list[str]:
        return [lane_namespace(self.options.namespace, i) for i in range(self.options.lanes)]

    def recording_path(self, start: int) -> Path:
        """The sink's file: the recording name, and a new file after each restart (never over one)."""
        path = self.run_dir / self.options.recording
        return path if start == 0 else path.with_name(f"{path.stem}.restart{start}{path.suffix}")

    def _supervise(self) -> None:
        """Restart what exits while the stack runs. This thread started the restarted children, so
        it lives as long as the stack (their parent-death signal follows the thread)."""
        while not self._supervisor_done.wait(0.2):
            for child in list(self.children):
                if not self._stopped:
                    child.supervise()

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
        env.pop("SINGULATE_ZENOH_IDENTITY", None)   # each service shows its own role
        if self.rerun_port is not None:
            env["SINGULATE_RERUN_URL"] = self.rerun_url
        env.update(self.options.extra_env)
        return env

    @property
    def alive(self) -> set[tuple[str, str]]:
        """(role, implementation) of every service whose token is up."""
        return self.watch.implementations() if self.watch is not None else set()

    def roles_alive(self) -> set[str]:
        """The roles up: with lanes, those up in every lane."""
        if self.options.lanes:
            return set.intersection(*(w.roles() for w in self.lane_watches.values()))
        return self.watch.roles() if self.watch is not None else set()

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Block until every started service's liveliness token is seen (in every lane)."""
        wanted = {s.role for s in self.specs}
        deadline = time.monotonic() + timeout
        while not wanted <= self.roles_alive():
            for child in self.children:
                if child.proc.poll() is not None or child.starts > 1:
                    raise RuntimeError(f"{child.name} exited with code {child.proc.returncode} during start")
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"services not up after {timeout:.0f} s: {sorted(wanted - self.roles_alive())}")
            self.watch.wait_change(min(left, 0.5))

    def kill(self, name: str, sig: int = signal.SIGKILL) -> float:
        """Send ``sig`` to one child (fault injection); returns the time.time() just before it was sent
        (taken after, a busy machine can put the loss's detection before it)."""
        child = next((c for c in self.children if c.name == name), None)
        if child is None:
            raise KeyError(f"the stack has no child {name!r}")
        sent = time.time()
        os.kill(child.proc.pid, sig)
        return sent

    def pids(self) -> dict[str, int]:
        """The running process of each child."""
        return {c.name: c.proc.pid for c in self.children if c.proc.poll() is None}

    def restarts(self) -> dict[str, int]:
        """Children started again since the stack came up, and how often."""
        return {c.name: c.starts - 1 for c in self.children if c.starts > 1}

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True   # the supervisor restarts nothing from here on
        time.sleep(0.25)
        if self._session is not None:
            self._session.close()
        # services first, then the sink (so it saves what they sent), then the router
        for child in reversed(self.children):
            child.stop(grace=10.0 if child.name == "rerun" else 8.0)
        self._supervisor_done.set()
        sink = next((c for c in self.children if c.name == "rerun"), None)
        for start in range(sink.starts if sink is not None else 0):
            compact_recording(self.recording_path(start))

    def __enter__(self) -> "Stack":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
