"""The Kubernetes manifests (deploy/k8s/), checked offline: against the Kubernetes 1.30 schemas
(kubernetes-validate, strict: no unknown field), and each lane container runs what compose.yaml
(and so `singulate up`) runs for its role, with the environment a lane gets there."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import kubernetes_validate
import pytest
import yaml

from singulate.compose import REPO_ROOT, read_compose, services
from singulate.lanes import lane_namespace

K8S = REPO_ROOT / "deploy" / "k8s"
VERSION = "1.30"   # the pod-index label the lanes read is beta from 1.28, GA in 1.32


def _documents() -> list[tuple[Path, dict]]:
    return [(path, doc) for path in sorted(K8S.glob("*.yaml")) for doc in yaml.safe_load_all(path.read_text()) if doc]


def _kind(kind: str, name: str) -> dict:
    return next(doc for _, doc in _documents() if doc["kind"] == kind and doc["metadata"]["name"] == name)


@pytest.mark.parametrize("path, doc", _documents(), ids=lambda v: v.name if isinstance(v, Path) else v["kind"])
def test_every_manifest_passes_the_kubernetes_schemas(path, doc):
    kubernetes_validate.validate(doc, VERSION, strict=True)


def test_the_schema_check_can_fail():
    bad = copy.deepcopy(_kind("StatefulSet", "lane"))
    bad["spec"]["template"]["spec"]["containers"][0]["comand"] = ["python"]
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(bad, VERSION, strict=True)


def _compose_env(service: dict) -> dict[str, str]:
    """A compose service's environment with ${VAR:-default} read as its default."""
    return {k: re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", str(v)) for k, v in (service.get("environment") or {}).items()}


def test_each_lane_container_runs_what_singulate_up_runs_for_its_role():
    pod = _kind("StatefulSet", "lane")["spec"]["template"]["spec"]
    containers = {c["name"]: c for c in pod["containers"]}
    compose = read_compose()["services"]
    specs = {s.role: s for s in services()}
    assert set(containers) == set(specs)
    for role, spec in specs.items():
        c = containers[role]
        assert c["command"] == list(spec.command), role
        env = {e["name"]: e.get("value") for e in c["env"]}
        wanted = _compose_env(compose[spec.name])
        wanted.pop("SINGULATE_RERUN_URL")   # no sink in the cluster: the lanes record nothing
        wanted["SINGULATE_RANKER"] = "cnn" if role == "ranker" else None   # up's default ranker
        wanted["SINGULATE_NAMESPACE"] = lane_namespace("singulate", "$(LANE_INDEX)")   # from the pod's ordinal
        for name, value in wanted.items():
            if value is not None:
                assert env.get(name) == value, (role, name)
        index = next(e for e in c["env"] if e["name"] == "LANE_INDEX")
        assert index["valueFrom"]["fieldRef"]["fieldPath"] == "metadata.labels['apps.kubernetes.io/pod-index']"


def test_the_driver_finds_the_lanes_through_the_router_service():
    job = _kind("Job", "bench")["spec"]["template"]["spec"]["containers"][0]
    assert job["command"][:4] == ["python", "-m", "singulate.cli", "bench"]
    assert job["command"][job["command"].index("--lanes") + 1] == "auto"
    assert job["command"][job["command"].index("--connect") + 1] == "tcp/router:7447"
    router = _kind("Service", "router")["spec"]["ports"][0]
    assert router["port"] == 7447
    assert _kind("Deployment", "router")["spec"]["template"]["spec"]["containers"][0]["command"] == \
        read_compose()["services"]["router"]["command"]
