"""Reading compose.yaml: the launcher and Docker Compose run the same service commands."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

REPO_ROOT = Path(__file__).resolve().parent.parent
COMPOSE_FILE = REPO_ROOT / "compose.yaml"


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    role: str
    command: tuple[str, ...]

    def local_command(self) -> list[str]:
        """The command as a local process: "python" is this project's interpreter."""
        return [sys.executable if part == "python" else part for part in self.command]


def read_compose(path: Path = COMPOSE_FILE) -> dict:
    with open(path) as fh:
        return yaml.safe_load(fh)


def services(path: Path = COMPOSE_FILE, kind: str = "service") -> list[ServiceSpec]:
    """The stack's services (label singulate.kind=service), or those of another kind (the
    ``labeller``), in file order."""
    out = []
    for name, spec in read_compose(path)["services"].items():
        labels = spec.get("labels", {})
        if labels.get("singulate.kind") != kind:
            continue
        command = spec.get("command")
        if not isinstance(command, list) or not all(isinstance(c, str) for c in command):
            raise ValueError(f"{path}: service {name}: command must be a list of strings")
        out.append(ServiceSpec(name, labels.get("singulate.role", name), tuple(command)))
    return out
