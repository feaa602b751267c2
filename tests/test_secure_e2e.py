"""The multi-host setup of docs/deployment.md on loopback: the project's router config (TLS with
client certificates, access control by certificate name) and certificates from
scripts/make_certs.sh. A session without a certificate of the run's CA cannot connect, so it
cannot publish into the run; perception's certificate cannot read ground truth; the referee's can."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
import zenoh

from shared.keys import Keys
from shared.session import SessionConfig
from singulate.compose import REPO_ROOT
from singulate.launcher import free_port, port_open

pytestmark = pytest.mark.e2e
KEYS = Keys("singulate")   # the namespace the config's rules name
ROUTER_CONFIG = REPO_ROOT / "config" / "zenoh" / "router-secure.json5"


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    run, stranger = tmp_path_factory.mktemp("certs"), tmp_path_factory.mktemp("stranger")
    for target in (run, stranger):
        subprocess.run(["bash", str(REPO_ROOT / "scripts" / "make_certs.sh"), str(target)], check=True,
                       capture_output=True, timeout=120)
    return run, stranger


@pytest.fixture(scope="module")
def router(certs):
    port = free_port()
    env = {**os.environ, "SINGULATE_ZENOH_TLS_DIR": str(certs[0]), "SINGULATE_ZENOH_IDENTITY": "router"}
    proc = subprocess.Popen([sys.executable, "-m", "singulate.router", "--listen", f"tls/127.0.0.1:{port}",
                             "--zenoh-config", str(ROUTER_CONFIG)],
                            cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not port_open(port):
        assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read() if proc.poll() else "no port"
        time.sleep(0.1)
    yield port
    proc.terminate()
    proc.wait(timeout=10)


def _config(port: int, tls_dir, identity: str | None) -> SessionConfig:
    return SessionConfig(connect=[f"tls/127.0.0.1:{port}"], tls_dir=str(tls_dir) if tls_dir else None,
                         identity=identity, config_file=str(REPO_ROOT / "config" / "zenoh" / "client-secure.json5"))


def _open(config: SessionConfig) -> zenoh.Session:
    conf = config.zenoh_config()
    conf.insert_json5("connect/timeout_ms", "5000")   # fail instead of waiting for ever
    conf.insert_json5("connect/exit_on_failure", "true")
    return zenoh.open(conf)


@pytest.fixture(scope="module")
def robot(router, certs):
    """The robot's identity serving ground truth and publishing frames."""
    session = _open(_config(router, certs[0], "simrobot"))
    truth = session.declare_queryable(KEYS.ground_truth_query, lambda q: q.reply(KEYS.ground_truth_query, b"truth"))
    yield session
    truth.undeclare()
    session.close()


def _get(session: zenoh.Session, key: str) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, timeout=3.0) if r.ok is not None]



def test_the_referee_reads_ground_truth(router, certs, robot):
    with _open(_config(router, certs[0], "orchestrator")) as referee:
        time.sleep(0.5)
        assert _get(referee, KEYS.ground_truth_query) == [b"truth"]


def test_perception_cannot_read_ground_truth_but_sees_frames(router, certs, robot):
    with _open(_config(router, certs[0], "perception")) as perception:
        seen: list[str] = []
        sub = perception.declare_subscriber("singulate/**", lambda s: seen.append(str(s.key_expr)))
        time.sleep(0.5)
        assert _get(perception, KEYS.ground_truth_query) == []
        robot.put(KEYS.ground_truth_frame, b"truth")
        robot.put(KEYS.frame, b"frame")
        time.sleep(1.0)
        sub.undeclare()
    assert KEYS.frame in seen and KEYS.ground_truth_frame not in seen


@pytest.mark.parametrize("who", ["no certificate", "another CA"])
def test_a_session_without_the_runs_certificate_cannot_join(router, certs, robot, who):
    received: list[bytes] = []
    sub = robot.declare_subscriber(KEYS.frame, lambda s: received.append(s.payload.to_bytes()))
    # it trusts the run's router, and shows no certificate or one of the right name from another CA
    conf = SessionConfig(connect=[f"tls/127.0.0.1:{router}"]).zenoh_config()
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(certs[0] / "ca.pem")))
    if who == "another CA":
        for name, file in (("connect_certificate", "simrobot.pem"), ("connect_private_key", "simrobot.key")):
            conf.insert_json5(f"transport/link/tls/{name}", json.dumps(str(certs[1] / file)))
    conf.insert_json5("connect/timeout_ms", "5000")
    conf.insert_json5("connect/exit_on_failure", "true")
    with pytest.raises(zenoh.ZError):
        with zenoh.open(conf) as intruder:
            intruder.put(KEYS.frame, b"intruder")
    time.sleep(0.5)
    sub.undeclare()
    assert b"intruder" not in received


def test_plain_tcp_is_not_served(router):
    conf = SessionConfig(connect=[f"tcp/127.0.0.1:{router}"]).zenoh_config()
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()


def _listening(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp writes them) with a socket listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.rsplit(":", 1)
                if state == "0A" and int(hex_port, 16) == port:
                    found.add(address)
    return found


def test_the_local_stack_listens_on_loopback_only(stack):
    assert _listening(stack.router_port) == {"0100007F"}   # 127.0.0.1, nothing else
