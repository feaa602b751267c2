"""compose.yaml is both the Docker Compose file and what `singulate up` runs: they cannot drift."""

import shutil
import subprocess

import pytest

from singulate.compose import read_compose, services
from singulate.launcher import Stack, StackOptions


def test_every_service_dir_with_an_entry_point_is_declared():
    from singulate.compose import REPO_ROOT

    declared = {s.name for s in services()}
    implemented = {p.parent.name for p in (REPO_ROOT / "services").glob("*/__main__.py")}
    assert implemented == declared


def test_compose_services_are_what_the_launcher_runs():
    compose = read_compose()
    stack = Stack(StackOptions(router_port=0))
    launched = {s.name: s.command for s in stack.specs}
    for name, command in launched.items():
        assert tuple(compose["services"][name]["command"]) == command
        assert command[:2] == ("python", "-m")
    kinds = {spec["labels"]["singulate.kind"] for spec in compose["services"].values()}
    assert kinds == {"router", "rerun", "service", "labeller", "lane"}
    assert "labeller" not in launched   # privileged: only when asked for, in compose by its profile
    assert compose["services"]["labeller"]["profiles"] == ["collect"]
    with_labeller = {s.name: s.command for s in Stack(StackOptions(router_port=0, labeller=True)).specs}
    assert with_labeller["labeller"] == ("python", "-m", "privileged.labeller")


def test_compose_services_reach_the_router_by_its_service_name():
    compose = read_compose()
    for spec in compose["services"].values():
        if spec["labels"]["singulate.kind"] in ("service", "labeller", "lane"):
            assert spec["environment"]["SINGULATE_ZENOH_CONNECT"] == "tcp/router:7447"
            assert "router" in spec["depends_on"]
            assert spec["image"] == compose["services"]["router"]["image"]


def test_skip_leaves_a_service_out_and_unknown_names_are_refused():
    assert "simrobot" not in {s.name for s in Stack(StackOptions(skip=("simrobot",))).specs}
    with pytest.raises(ValueError, match="--skip names no service"):
        Stack(StackOptions(skip=("nosuch",)))


@pytest.mark.skipif(shutil.which("docker") is None, reason="no docker client")
def test_docker_compose_accepts_the_file_if_available():
    result = subprocess.run(["docker", "compose", "-f", "compose.yaml", "config", "-q"], capture_output=True, text=True)
    if "is not a docker command" in result.stderr or "unknown" in result.stderr.lower():
        pytest.skip("docker compose plugin not installed")
    assert result.returncode == 0, result.stderr


def test_the_lane_service_is_replicas_of_singulate_lane_claiming_their_index():
    from singulate.cli import build_parser

    lane = read_compose()["services"]["lane"]
    assert lane["deploy"]["replicas"] >= 2 and lane["profiles"] == ["lanes"]
    command = lane["command"]
    assert command[:4] == ["python", "-m", "singulate.cli", "lane"]
    args = build_parser().parse_args(command[3:])
    assert args.func.__name__ == "cmd_lane" and args.index is None and args.connect == ["tcp/router:7447"]
