"""``singulate proposals --scene FILE --out DIR``: one frame of a scene through perception.

Writes segments.png (one colour per segment), overlay.png (the colour image with the segments and
each proposal as an arrow) and proposals.json (format in docs/protocol.md, "singulate proposals").
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2

from shared.scene import load_scene
from shared.session import SessionConfig
from singulate.client import connect, reset_and_perceive
from singulate.drawing import draw_overlay, draw_segments


def proposals_document(message: dict[str, Any]) -> dict[str, Any]:
    """The JSON form of a ``singulate/proposals`` message (metres, radians, base_footprint)."""
    p = message["proposals"]
    table = message["table"]
    return {
        "frame_id": message["frame_id"],
        "K": message["K"].tolist(),
        "camera_pose": message["T_base_camera"].tolist(),
        "table": {"normal": table["normal"].tolist(), "offset": table["offset"], "hull": table["hull"].tolist()},
        "proposals": [
            {"pixel": p["pixel"][i].tolist(), "angle": float(p["angle"][i]), "start": p["start"][i].tolist(),
             "direction": p["direction"][i].tolist(), "length": float(p["length"][i]),
             "segment": int(p["segment"][i])}
            for i in range(len(p["angle"]))
        ],
    }


def take_proposals(scene_path: str | Path, out_dir: str | Path, config: SessionConfig) -> dict[str, Any]:
    scene = load_scene(scene_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    keys = config.keys
    with connect(config, need=("simrobot", "perception")) as session:
        frame, message = reset_and_perceive(session, keys, scene)
    if message["error"] is not None:
        raise RuntimeError(f"perception could not use frame {message['frame_id']}: {message['error']}")
    p = message["proposals"]
    cv2.imwrite(str(out / "segments.png"), draw_segments(message["segments"]))
    cv2.imwrite(str(out / "overlay.png"), draw_overlay(frame["rgb"], message["segments"], p["pixel"], p["angle"],
                                                       p["segment"]))
    document = proposals_document(message)
    (out / "proposals.json").write_text(json.dumps(document, indent=1) + "\n")
    return document
