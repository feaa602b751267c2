"""labeller: ``python -m privileged.labeller [--workers N] [zenoh session flags]``.

Counterfactual labels of a frame's proposals, served beside a lane's simrobot so that a lane on
another host labels with its own cores (``singulate up --lanes N --labeller``, ``collect --lanes
auto``). Privileged: it reads the frame's exact physics from ``NS/groundtruth/state`` and
answers on ``NS/groundtruth/label`` (docs/protocol.md, ``singulate/label_request``).
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from privileged.pool import LabelPool, proposals_of
from shared.client import RequestError, request
from shared.messages import LABEL_REPLY, LABEL_REQUEST, PHYSICS_STATE, PHYSICS_STATE_REQUEST
from shared.runner import ServiceEntry, run_service
from shared.service import Body, Rejected, Service
from shared.session import SessionConfig
from shared.wire import Schema, WireError

ENV = {"workers": "SINGULATE_LABELLER_WORKERS"}
IMPLEMENTATION = "counterfactual-privileged-ground-truth"
STATE_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class LabellerSettings:
    workers: int = 0   # counterfactual processes (0: the CPU count)

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ValueError(f"labeller setting workers must be 0 (the CPU count) or more, got {self.workers}")


def scene_key(scene: Body) -> str:
    """A scene's cache key in the workers: its name and a digest of the whole document."""
    digest = hashlib.sha256(json.dumps(scene, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return f"{scene.get('name', '?')}:{digest}"


def plain(value: Any) -> Any:
    """An outcome as msgpack takes it: numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


class LabellerService(Service):
    role = "labeller"

    def __init__(self, config: SessionConfig, workers: int = 0):
        super().__init__(config, implementation=IMPLEMENTATION)
        self.pool = LabelPool(workers or None)
        self.on_query(self.keys.ground_truth_label, LABEL_REQUEST, self.handle_label)

    def handle_label(self, body: Body, key: str) -> tuple[Schema, Body]:
        frame_id = body["frame_id"]
        try:
            state = request(self.session, self.keys.ground_truth_state, PHYSICS_STATE_REQUEST,
                            {"frame_id": frame_id}, PHYSICS_STATE, timeout=STATE_TIMEOUT_S)
        except (RequestError, WireError) as exc:
            raise Rejected(f"no physics state of frame {frame_id} from {self.keys.ground_truth_state}: {exc}") from None
        aims = [int(t) if t >= 0 else None for t in body["targets"]]
        n = len(state["scene"].get("objects", []))
        if any(a is not None and a >= n for a in aims):
            raise Rejected(f"a target beyond the scene's {n} objects")
        outcomes = self.pool.label(scene_key(state["scene"]), state["scene"], state["physx"].tobytes(),
                                   proposals_of(body["proposals"]), aims, later=body["later"])
        self.log.info("frame %s: %d proposals labelled, %d positive", frame_id, len(outcomes),
                      sum(bool(o.get("label")) for o in outcomes))
        return LABEL_REPLY, {"frame_id": frame_id, "outcomes": plain(outcomes)}

    def run(self) -> None:
        try:
            super().run()
        finally:
            self.pool.close()


def _build(config: SessionConfig, settings: LabellerSettings) -> Service:
    return LabellerService(config, settings.workers)


def _flags(parser: Any) -> None:
    parser.add_argument("--workers", type=int, help="counterfactual processes (default $SINGULATE_LABELLER_WORKERS, "
                                                    "else 0: the CPU count)")


ENTRY = ServiceEntry("labeller", LabellerSettings, _build, description=__doc__, env=ENV, flags=_flags)


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
