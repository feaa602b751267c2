"""perception's messages from its domain results (no I/O): the one place a singulate/proposals
body is built, for the Zenoh adapter and the in-process pipeline alike."""

from __future__ import annotations

import numpy as np

from services.perception.core import Perception
from services.perception.proposals import Proposals
from shared.wire import Body


def proposals_body(frame: Body, result: Perception | None, elapsed: float, error: str | None = None) -> Body:
    """The singulate/proposals body of a frame: perception's result, or the error that stopped it."""
    proposals = result.proposals if result is not None else Proposals.empty()
    body: Body = {
        "frame_id": frame["frame_id"], "stamp": frame["stamp"],
        "width": frame["width"], "height": frame["height"],
        "K": frame["K"], "T_base_camera": frame["T_base_camera"],
        "proposals": {"pixel": proposals.pixel, "angle": proposals.angle, "start": proposals.start,
                      "direction": proposals.direction, "length": proposals.length,
                      "segment": proposals.segment},
        "elapsed": elapsed, "error": error, "context": frame.get("context"),
    }
    if result is not None:
        t = result.table
        body["table"] = {"normal": t.normal, "offset": t.offset, "hull": t.hull}
        body["segments"] = result.segments.astype(np.int32, copy=False)
        body["separation"] = {"gaps": result.gaps.astype(np.float64, copy=False)}
    return body
