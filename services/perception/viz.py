"""What perception shows in Rerun, under /perception: the colour image with the segments over it
and the proposals as arrows, the table plane's hull in 3D (base_footprint), and one log line per
frame with the gaps between the groups it sees on the table (what the "separation" stop reads)."""

from __future__ import annotations

import colorsys

import numpy as np

from services.perception.core import Perception
from shared.viz import Viz, arrow_vectors

SEGMENT_CLASSES = 1024   # segment labels given a colour; 0 (no segment: background, table) is transparent


def segment_classes() -> list[tuple[int, str, tuple[int, int, int, int]]]:
    """(label, name, rgba): 0 transparent, the others spread round the hue circle."""
    classes = [(0, "no segment", (0, 0, 0, 0))]
    for k in range(1, SEGMENT_CLASSES):
        r, g, b = colorsys.hsv_to_rgb((k * 0.618034) % 1.0, 0.75, 1.0)
        classes.append((k, f"segment {k}", (int(255 * r), int(255 * g), int(255 * b), 255)))
    return classes


class PerceptionViz:
    def __init__(self) -> None:
        self.viz = Viz("perception")
        self._connection = 0   # the sink the segment colours were sent to

    def log(self, frame: dict, result: Perception) -> None:
        if not self.viz.enabled:
            return
        import rerun as rr

        v = self.viz
        if self._connection != v.connections:
            self._connection = v.connections
            v.log("image", rr.AnnotationContext(segment_classes()), static=True)
        v.at(frame.get("context"), "perceive")
        v.log("image/rgb", rr.Image(frame["rgb"]).compress(jpeg_quality=80))
        v.log("image/segments", rr.SegmentationImage(result.segments, opacity=0.5))
        p = result.proposals
        v.log("image/proposals", rr.Arrows2D(origins=p.pixel.astype(np.float32),
                                             vectors=arrow_vectors(p.angle, p.length), class_ids=p.segment))
        hull = result.table.hull
        v.log("world/table_hull", rr.LineStrips3D([np.vstack([hull, hull[:1]])], colors=[[40, 200, 90]]))
        v.log("world/proposals", rr.Arrows3D(origins=p.start, vectors=p.direction * p.length[:, None],
                                             class_ids=p.segment))
        gaps = ", ".join(f"{100 * g:.1f}" for g in result.gaps[:12]) or "none"   # k gaps: k + 1 groups seen
        v.log("log", rr.TextLog(f"{frame['frame_id']}: gaps between the groups on the table (cm) {gaps}"))
