"""``singulate snapshot --scene FILE --out DIR``: one frame of a scene, written to files.

Writes rgb.png, depth.npy (float32 metres, 0 = invalid) and meta.json with K, camera_pose
(T_base_camera: optical frame x right, y down, z forward -> base_footprint), width, height and
the ground-truth pose of every object.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from shared.client import request
from shared.messages import ACK, GROUND_TRUTH, GROUND_TRUTH_REQUEST, RESET_REQUEST
from shared.scene import load_scene
from shared.session import SessionConfig
from singulate.client import connect, frame_waiter


def snapshot(scene_path: str | Path, out_dir: str | Path, config: SessionConfig) -> dict[str, Any]:
    scene = load_scene(scene_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    keys = config.keys
    with connect(config, need=("simrobot",)) as session:
        waiter = frame_waiter(session, keys)
        try:
            ack = request(session, keys.reset, RESET_REQUEST, {"scene": scene}, ACK, timeout=120.0)
            if not ack["ok"]:
                raise RuntimeError(f"reset failed: {ack['error']}")
            frame = waiter.wait(ack["frame_id"])
        finally:
            waiter.close()
        truth = request(session, keys.ground_truth_query, GROUND_TRUTH_REQUEST, {}, GROUND_TRUTH)
    cv2.imwrite(str(out / "rgb.png"), cv2.cvtColor(frame["rgb"], cv2.COLOR_RGB2BGR))
    np.save(out / "depth.npy", frame["depth"])
    meta = {
        "frame_id": frame["frame_id"],
        "scene": frame["scene"],
        "width": frame["width"],
        "height": frame["height"],
        "K": frame["K"].tolist(),
        "camera_pose": frame["T_base_camera"].tolist(),
        "depth_units": "metres along the optical axis; 0 = invalid",
        "objects": [
            {"name": o["name"], "position": o["position"].tolist(), "quaternion": o["quaternion"].tolist()}
            for o in truth["objects"]
        ],
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta
