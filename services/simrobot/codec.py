"""simrobot's messages from its domain results (no I/O): the singulate/frame body of a rendered
frame, for the Zenoh adapter and the in-process pipeline alike."""

from __future__ import annotations

from services.simrobot.sim import Frame
from shared.wire import Body


def frame_body(frame: Frame, frame_id: str, scene: str, context: Body | None) -> Body:
    """The singulate/frame body of a rendered frame."""
    return {
        "frame_id": frame_id, "scene": scene, "stamp": frame.stamp,
        "width": frame.rgb.shape[1], "height": frame.rgb.shape[0],
        "rgb": frame.rgb, "depth": frame.depth, "K": frame.K, "T_base_camera": frame.T_base_camera,
        "joint_names": frame.joint_names, "joint_positions": frame.joint_positions, "context": context,
    }
