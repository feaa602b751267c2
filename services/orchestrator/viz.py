"""What the orchestrator shows in Rerun, under /orchestrator: why each push was chosen, over the
camera image (``image/why/*``: every proposal coloured by score, the top five labelled with rank
and score, the planner's refusals of higher-ranked ones with their codes, the chosen one bold),
a score legend, the chosen push in 3D, the minimum pairwise distance with its 3 cm threshold, and
the trial's log. Each at its phase's slot of the push's block on ``trial_time``
(``shared/viz.py``); a new frame clears the why layer, so one index never shows one push's
outcome beside the next push's choice.

``VizPorts`` wraps the trial's ports: it sees every observation, ranking and plan as
``run_trial`` makes them, and the trial logic stays free of visualisation."""

from __future__ import annotations

import logging
import os
from collections import Counter
from typing import Any, Callable

import numpy as np

from shared.protocol import DEFAULT_POSITIVE_THRESHOLD, rank_order
from shared.singulation import SUCCESS_DISTANCE
from shared.viz import Viz, arrow_vectors, blueprint, has_inputs, score_colors
from shared.wire import Body

log = logging.getLogger("orchestrator")
TOP = 5               # proposals labelled with their rank and score
REFUSED_COLOR = [230, 60, 220]
CHOSEN_COLOR = [255, 255, 255]
SUMMARY_AT = [480.0, 40.0]   # image pixels: top middle of the 960 x 540 frame


def ranks(scores: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """Each proposal's rank (1 = best), ties by the longer push, then in order, as the planner
    tries them."""
    order = rank_order(scores, lengths)
    out = np.empty(len(order), dtype=np.int64)
    out[order] = np.arange(1, len(order) + 1)
    return out


def _step(observation: Any) -> dict | None:
    return observation.frame.get("context")


class TrialViz:
    def __init__(self, viz: Viz | None = None, threshold: float = DEFAULT_POSITIVE_THRESHOLD):
        self.threshold = threshold   # the orchestrator's: what counts as positive in the summary
        # the implementation the blueprint is made for: first the stack's (``singulate up --ranker``
        # sets it), so a recording holds one blueprint; a rank reply from another one corrects it
        self.ranker: str | None = os.environ.get("SINGULATE_RANKER") or None
        self._scores: dict[str, np.ndarray] = {}     # frame id -> the ranker's scores
        self._attempts: dict[str, list[Body]] = {}   # frame id -> the planner's attempts so far
        self.viz = viz or Viz("orchestrator", on_connect=self._on_connect)

    def _on_connect(self, rec: Any) -> None:
        import rerun as rr

        rec.send_blueprint(blueprint(self.ranker))
        rec.log("/orchestrator/image/legend", legend(rr), static=True)
        rec.log("/orchestrator/min_distance/threshold",
                rr.SeriesLines(colors=[[200, 60, 60]], names=["3 cm: success"], widths=[1.0]), static=True)
        rec.log("/orchestrator/min_distance", rr.SeriesLines(colors=[[60, 140, 255]], names=["min distance"]),
                static=True)

    def ranked_by(self, implementation: str | None) -> None:
        """The blueprint follows the ranker: the input panels only for one that logs inputs."""
        if implementation != self.ranker:
            was, self.ranker = self.ranker, implementation
            if self.viz.enabled and has_inputs(was) != has_inputs(implementation):
                self.viz.rec.send_blueprint(blueprint(implementation))

    def perceived(self, observation: Any) -> None:
        """A new frame: the last push's why layer goes."""
        self._scores.clear()
        self._attempts.clear()
        if self.viz.at(_step(observation), "perceive"):
            import rerun as rr

            self.viz.log("image/why", rr.Clear(recursive=True))
            self.viz.log("world/chosen_push", rr.Clear(recursive=False))

    def ranked(self, observation: Any, trial: Body, scores: np.ndarray) -> None:
        self._scores[observation.frame["frame_id"]] = np.asarray(scores, dtype=np.float64)
        if not self.viz.at(trial, "rank"):
            return
        import rerun as rr

        p = observation.proposals["proposals"]
        origins, vectors = _arrows(p)
        rank = ranks(scores, p["length"])
        top = np.flatnonzero(rank <= TOP)
        top = top[np.argsort(rank[top])]
        self.viz.log("image/why/scores", rr.Arrows2D(origins=origins, vectors=vectors, colors=score_colors(scores),
                                                     radii=1.0))
        self.viz.log("image/why/top", rr.Arrows2D(origins=origins[top], vectors=vectors[top],
                                                  colors=score_colors(scores[top]), radii=2.0))
        # one label per handle (its lengths share a start), set off at the image's side, a line to it
        handles: dict[tuple[float, float], list[int]] = {}
        for k in top:
            handles.setdefault(tuple(origins[k].tolist()), []).append(int(k))
        at = np.array(list(handles), np.float32).reshape(-1, 2)
        anchors = callouts(at, float(observation.frame.get("width") or 960))
        texts = [f"#{rank[ks[0]]} {scores[ks[0]]:.2f} " + "/".join(f"{100 * float(p['length'][k]):.0f}" for k in ks)
                 + " cm" for ks in handles.values()]
        firsts = [ks[0] for ks in handles.values()]
        self.viz.log("image/why/top_labels", rr.Points2D(anchors, radii=2.0, colors=score_colors(scores[firsts]),
                                                         labels=texts, show_labels=True))
        self.viz.log("image/why/top_leaders", rr.LineStrips2D([[a, o] for a, o in zip(anchors, at)],
                                                              colors=[[230, 230, 230]], radii=0.5))
        positive = int((scores >= self.threshold).sum())
        self._summary(rr, f"push {int(trial.get('push') or 0) + 1}: {len(scores)} proposals, {positive} positive, "
                          f"best {scores.max(initial=0.0):.2f}; planning ...")

    def planned(self, observation: Any, reply: Body) -> None:
        frame_id = observation.frame["frame_id"]
        attempts = self._attempts.setdefault(frame_id, [])
        attempts += reply.get("attempts") or []
        scores = self._scores.get(frame_id)
        if scores is None or not self.viz.at(_step(observation), "plan"):
            return
        import rerun as rr

        p = observation.proposals["proposals"]
        origins, vectors = _arrows(p)
        rank = ranks(scores, p["length"])
        refused = [a for a in attempts if not a.get("ok") and 0 <= int(a["proposal"]) < len(scores)]
        ids = np.asarray([int(a["proposal"]) for a in refused], dtype=np.int64)
        self.viz.log("image/why/refused", rr.Arrows2D(
            origins=origins[ids], vectors=vectors[ids], colors=[REFUSED_COLOR], radii=2.0, show_labels=True,
            labels=[f"#{rank[k]} {_cm(p, k)} refused: {a.get('code') or 'no plan'}" for k, a in zip(ids, refused)]))
        push = int((_step(observation) or {}).get("push") or 0) + 1
        why = f"refused: {_codes(refused)}" if refused else "none refused"
        k = reply.get("proposal")
        if not reply.get("ok") or k is None:
            self._summary(rr, f"push {push}: no plan yet; {why}")
            return
        k = int(k)
        arm = reply["trajectory"]["arm"]
        self.viz.log("image/why/chosen", rr.Arrows2D(
            origins=origins[k:k + 1], vectors=1.6 * vectors[k:k + 1], colors=[CHOSEN_COLOR], radii=4.0,
            show_labels=True, labels=[f"CHOSEN #{rank[k]} {scores[k]:.2f} {_cm(p, k)}"]))
        self._summary(rr, f"push {push}: proposal {k}, rank #{rank[k]}, score {scores[k]:.2f}, {_cm(p, k)}, {arm} arm; "
                          f"{why}")
        start, direction = np.asarray(p["start"][k]), np.asarray(p["direction"][k])
        length = reply.get("push_length") or float(p["length"][k])
        self.viz.log("world/chosen_push", rr.Arrows3D(origins=[start], vectors=[direction * length],
                                                      colors=[CHOSEN_COLOR], radii=0.006))

    def _summary(self, rr: Any, text: str) -> None:
        """One line at the top of the image (over the wall, clear of the pile)."""
        self.viz.log("image/why/summary", rr.Points2D([SUMMARY_AT], radii=0.5, colors=[CHOSEN_COLOR],
                                                      labels=[text], show_labels=True))

    def progress(self, event: Body) -> None:
        """A trial event: its line in the log; after a check, the distance and the threshold."""
        phase = "plan" if event["event"] == "ended" else "check"
        if not self.viz.at(event, phase):
            return
        import rerun as rr

        text, prefix = event["text"], f"{event['trial_id']}: "
        self.viz.log("log", rr.TextLog(text if text.startswith(prefix) else prefix + text))
        if event.get("min_distance") is not None:
            self.viz.log("min_distance", rr.Scalars(event["min_distance"]))
            self.viz.log("min_distance/threshold", rr.Scalars(SUCCESS_DISTANCE))


LABEL_SPACING = 22.0   # px between two labels of the why layer's side columns
LABEL_MARGIN = 70.0    # px from the image's edge to a side column


def callouts(points: np.ndarray, width: float, spacing: float = LABEL_SPACING) -> np.ndarray:
    """Where the labels of ``points`` (image pixels) go so that none overlaps another: in a
    column near the image's left edge for points in its left half, its right edge for the rest,
    each at its point's height, moved down just enough to stay ``spacing`` below the one above."""
    anchors = np.zeros_like(np.asarray(points, np.float32))
    for left in (True, False):
        mine = np.flatnonzero((points[:, 0] < width / 2) == left) if len(points) else np.zeros(0, int)
        below = -np.inf
        for i in mine[np.argsort(points[mine, 1], kind="stable")]:
            y = max(float(points[i, 1]), below + spacing)
            anchors[i] = (LABEL_MARGIN if left else width - LABEL_MARGIN, y)
            below = y
    return anchors


def _codes(refused: list[Body]) -> str:
    """"2 x object_collision, 1 x out_of_reach"."""
    counts = Counter(a.get("code") or "no plan" for a in refused)
    return ", ".join(f"{n} x {code}" for code, n in counts.most_common())


def _arrows(p: Body) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(p["pixel"], dtype=np.float32), arrow_vectors(p["angle"], p["length"])


def _cm(p: Body, k: int) -> str:
    """A proposal's push length as the why layer labels it ("10 cm")."""
    return f"{100 * float(p['length'][k]):.0f} cm"


def legend(rr: Any) -> Any:
    """A colour bar in the image's top left corner: score 0 (red) to 1 (green)."""
    values = np.linspace(0.0, 1.0, 11)
    labels = ["score 0" if v == 0 else "1" if v == 1 else "0.5" if abs(v - 0.5) < 1e-9 else "" for v in values]
    return rr.Boxes2D(centers=[[20 + 16 * i, 16] for i in range(len(values))], half_sizes=[[8, 8]] * len(values),
                      colors=score_colors(values), labels=labels, show_labels=True, draw_order=30.0)


class VizPorts:
    """The trial's ports, each answer also shown (``TrialViz``); everything else passes through.
    A failure to show something is logged and never reaches the trial."""

    def __init__(self, ports: Any, viz: TrialViz):
        self.ports, self.viz = ports, viz

    def _show(self, what: Callable[..., None], *args: Any) -> None:
        try:
            what(*args)
        except Exception as exc:   # visualisation must never abort a trial
            log.warning("rerun: %s failed: %s", what.__name__, exc)

    def reset(self, scene: Body, context: Body) -> Any:
        observation = self.ports.reset(scene, context)
        self._show(self.viz.perceived, observation)
        return observation

    def rank(self, observation: Any, trial: Body) -> tuple[np.ndarray, dict[str, float]]:
        scores, timing = self.ports.rank(observation, trial)
        self._show(self.viz.ranked_by, (getattr(self.ports, "ranker", None) or {}).get("implementation"))
        self._show(self.viz.ranked, observation, trial, scores)
        return scores, timing

    def plan(self, observation: Any, scores: np.ndarray, threshold: float | None = None
             ) -> tuple[Body, dict[str, float]]:
        reply, timing = self.ports.plan(observation, scores, threshold)
        self._show(self.viz.planned, observation, reply)
        return reply, timing

    def execute(self, trajectory: Body, context: Body) -> tuple[Body, Any, dict[str, float]]:
        reply, observation, timing = self.ports.execute(trajectory, context)
        self._show(self.viz.perceived, observation)
        return reply, observation, timing

    def ground_truth(self) -> tuple[list[Body], dict[str, float]]:
        return self.ports.ground_truth()

    def _summary(self, rr: Any, text: str) -> None:
        """One line at the top of the image (over the wall, clear of the pile)."""
        self.viz.log("image/why/summary", rr.Points2D([SUMMARY_AT], radii=0.5, colors=[CHOSEN_COLOR],
                                                      labels=[text], show_labels=True))

    def progress(self, event: Body) -> None:
        self.ports.progress(event)
