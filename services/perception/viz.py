"""What perception shows in Rerun, under /perception: the colour image with the segments over it
and the proposals as arrows, and the table plane's hull in 3D (base_footprint)."""

from __future__ import annotations

import numpy as np

from services.perception.core import Perception
from shared.protocol import frame_sequence
from shared.viz import Viz

ARROW_PIXELS = 28.0  # drawn length of a proposal arrow in the image


class PerceptionViz:
    def __init__(self) -> None:
        self.viz = Viz("perception")

    def log(self, frame: dict, result: Perception) -> None:
        if not self.viz.enabled:
            return
        import rerun as rr

        v = self.viz
        v.set_time(sequence=frame_sequence(frame["frame_id"]), sim_time=frame["stamp"])
        v.set_context(frame.get("context"))
        v.log("image/rgb", rr.Image(frame["rgb"]).compress(jpeg_quality=80))
        v.log("image/segments", rr.SegmentationImage(result.segments, opacity=0.5))
        p = result.proposals
        vectors = ARROW_PIXELS * np.column_stack([np.cos(p.angle), np.sin(p.angle)])
        v.log("image/proposals", rr.Arrows2D(origins=p.pixel.astype(np.float32), vectors=vectors,
                                             class_ids=p.segment))
        hull = result.table.hull
        v.log("world/table_hull", rr.LineStrips3D([np.vstack([hull, hull[:1]])], colors=[[40, 200, 90]]))
        v.log("world/proposals", rr.Arrows3D(origins=p.start, vectors=p.direction * p.length[:, None],
                                             class_ids=p.segment))
