"""``singulate push --scene FILE [--out DIR]``: one planned push on a scene, through the services.

Resets the robot to the scene, takes perception's proposals for that frame, ranks them with the
stand-in ranking (``singulate.evaluation.centred_push_scores``: no ranker service exists yet),
asks the planner for a plan, has the robot execute it, and reports what moved (from ground
truth). Writes ``push.json`` into ``--out`` when given.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from shared.client import request
from shared.messages import (
    EXECUTE_REPLY,
    EXECUTE_REQUEST,
    GROUND_TRUTH,
    GROUND_TRUTH_REQUEST,
    PLAN_REPLY,
    PLAN_REQUEST,
)
from shared.scene import load_scene
from shared.session import SessionConfig
from singulate.client import connect, reset_and_perceive
from singulate.evaluation import centred_push_scores, push_effect


def push_scene(scene_path: str | Path, config: SessionConfig, out_dir: str | Path | None = None,
               record_dir: Path | None = None) -> dict[str, Any]:
    scene = load_scene(scene_path)
    keys = config.keys
    with connect(config, need=("simrobot", "perception", "planner"), record_dir=record_dir) as session:
        frame, message = reset_and_perceive(session, keys, scene)
        if message["error"] is not None:
            raise RuntimeError(f"perception could not use frame {message['frame_id']}: {message['error']}")
        p = message["proposals"]
        if len(p["angle"]) == 0:
            raise RuntimeError(f"perception found no push proposal in frame {frame['frame_id']}")
        scores = centred_push_scores(p, message["segments"], frame["depth"], frame["K"], frame["T_base_camera"])
        body = {"frame_id": frame["frame_id"], "table": message["table"], "scores": scores,
                "proposals": {"start": p["start"], "direction": p["direction"], "length": p["length"]}}
        plan = request(session, keys.plan, PLAN_REQUEST, body, PLAN_REPLY, timeout=60.0)
        report: dict[str, Any] = {
            "scene": scene["name"], "frame_id": frame["frame_id"], "proposals": len(scores), "planned": plan["ok"],
            "plan_s": plan["elapsed"], "attempts": [{k: a[k] for k in ("proposal", "score", "ok", "arm", "reason")}
                                                    for a in plan["attempts"]],
        }
        if plan["ok"]:
            before = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH)["objects"]
            done = request(session, keys.execute, EXECUTE_REQUEST, plan["trajectory"], EXECUTE_REPLY, timeout=300.0)
            after = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH)["objects"]
            i = plan["proposal"]
            report.update(
                proposal=i, arm=plan["trajectory"]["arm"], start=p["start"][i].tolist(),
                direction=p["direction"][i].tolist(), executed=done["ok"], failed_part=done["failed_part"],
                error=done["error"], table_contacts=done["table_contacts"] or [], frame_after=done["frame_id"],
                moved={a["name"]: dict(zip(("distance", "angle"), push_effect(a["position"], b["position"],
                                                                             p["direction"][i])))
                       for a, b in zip(before, after)},
            )
        else:
            report["reason"] = plan["reason"]
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "push.json").write_text(json.dumps(report, indent=1, default=_plain) + "\n")
    return report


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, np.ndarray) else float(value)
