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
YAML12_NUMBER = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")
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


def test_each_collection_lane_runs_a_lane_and_its_labeller_as_singulate_up_does():
    """collect.yaml's pods: the five roles as in lanes.yaml, plus compose.yaml's labeller, under the
    collection's own base namespace, with the ranker on the Job's policy and weights."""
    lane = {c["name"]: c for c in _kind("StatefulSet", "lane")["spec"]["template"]["spec"]["containers"]}
    pod = {c["name"]: c for c in _kind("StatefulSet", "collect-lane")["spec"]["template"]["spec"]["containers"]}
    labeller = next(s for s in services(kind="labeller"))
    assert set(pod) == set(lane) | {labeller.role}
    assert pod[labeller.role]["command"] == list(labeller.command)
    job = _kind("Job", "collect")["spec"]["template"]["spec"]["containers"][0]["command"]
    assert job[:4] == ["python", "-m", "singulate.cli", "collect"]
    names = ("--lanes", "--connect", "--namespace", "--weights", "--policy")
    option = {name: job[job.index(name) + 1] for name in names}
    assert option["--lanes"] == "auto" and option["--connect"] == "tcp/router:7447"
    # a bare 1e-6 or 4 is a string to PyYAML (YAML 1.1) but a number to the API server (YAML 1.2)
    text = (K8S / "collect.yaml").read_text()
    for part in job:
        if YAML12_NUMBER.fullmatch(part):
            assert f"'{part}'" in text or f'"{part}"' in text, f"collect.yaml: quote {part} in the command"
    for role, c in pod.items():
        env = {e["name"]: e.get("value") for e in c["env"]}
        assert env["SINGULATE_NAMESPACE"] == lane_namespace(option["--namespace"], "$(LANE_INDEX)"), role
        assert c["command"] == lane.get(role, c)["command"]
    ranker = {e["name"]: e.get("value") for e in pod["ranker"]["env"]}
    assert (ranker["SINGULATE_RANKER"], ranker["SINGULATE_RANKER_WEIGHTS"]) == (option["--policy"], option["--weights"])


def test_the_jobs_share_one_run_volume():
    claims = {v["persistentVolumeClaim"]["claimName"] for kind in ("bench", "collect")
              for v in _kind("Job", kind)["spec"]["template"]["spec"]["volumes"] if "persistentVolumeClaim" in v}
    assert claims == {_kind("PersistentVolumeClaim", "singulate-runs")["metadata"]["name"]}
