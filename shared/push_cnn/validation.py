"""Held-out validation of Push-CNN weights on dense data (``singulate collect --dense``): every
proposal of every frame of the validation scenes (the split is by scene, ``collect.split_of``).

Figures, for any weights (the shipped ``vanilla`` and ``aggregated`` too):
- ``average_precision`` over every proposal, beside the set's positive rate (AP's chance level);
- ``top1``: over the frames where any proposal singulates in the counterfactual, the share whose
  highest-scored proposal does, executable or not;
- ``top1_executable``: the same where the planner's verdict on each proposal is in the data
  (``collect --verdicts``: frames of held-out scenes), for the highest-scored proposal that has a
  plan, counted over the frames where any proposal singulates;
- ``mean_regret``: over the frames with values (``proposal_value``, collections since push
  lengths), the mean of the frame's highest value less the value of the ranker's pick: its
  highest-scored proposal that has a plan where the frame has verdicts, else its highest-scored
  proposal overall (ties: the lowest proposal index). ``mean_regret_planned`` and
  ``mean_regret_without_verdicts`` give the two kinds of frame apart, with their counts;
  ``regret_frames_without_values`` counts the frames left out for want of values, and
  ``regret_frames_without_plan`` those with verdicts but no proposal with a plan (no pick);
- ``executed_average_precision``: AP over the pushes the collecting policy really executed, each
  with its executed label (shared/push_cnn/labels.py on ground truth), as the sparse data had them;
- ``reliability``: the probabilities in ten bins, each bin's mean probability and observed rate;
- ``by_frame``: the main figures apart for scenes' start frames and for frames after a push, and
  ``kind_mean_average_precision``, their two APs' mean (each kind weighs the same);
- ``by_family``: the same apart for each object family (``train``, and ``val-shapes``: shapes no
  weights were trained on), and ``selection_average_precision``, the families' kind-mean APs
  averaged, each family weighing the same: the figure that picks the default weights;
- ``stop``: the robot stops when no proposal reaches the decision threshold on p. A **false stop**
  is a frame where some proposal singulates but none reaches it. ``threshold`` is the one the
  rule gives (``stop_threshold``): the largest at which at most ``FALSE_STOP_LIMIT`` of the frames
  with a singulating proposal would stop, on start frames and after a push alike (the lower of
  the two). Beside it, each kind's false-stop rate at that threshold and at the weights' own
  (their manifest's ``stop``, else their training positive rate), and the share of frames with no
  singulating proposal at which the robot would stop.
- ``policy_stops``, per data directory: the collecting policy's own false stops, by the scores it
  gave while collecting (its clearance check included) against the protocol's 0.5.

    singulate dataset validate data/dense-random-p1 data/dense-p1-1 data/dense-f2-2 --weights dense-f3 dense-f1
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from shared.protocol import DEFAULT_POSITIVE_THRESHOLD
from shared.push_cnn.dense import TRAIN_FAMILY, family_of, frames_of
from shared.push_cnn.training import average_precision
from shared.wire import Body

BINS = 10
# per frame, so that a trial of up to 11 pushes ends in a false stop in about 1 in 10 at most; fixed
# before the frames at which a policy would stop were in any data set (collect --positive-threshold)
FALSE_STOP_LIMIT = 0.01
STOP_RULE = (f"the largest threshold on p at which at most {100 * FALSE_STOP_LIMIT:g} % of the held-out frames "
             "with a singulating proposal would stop, in each object family and kind of frame (start, after a "
             "push): the lowest of them")


def frame_top1(scores: np.ndarray, labels: np.ndarray, frames: np.ndarray) -> tuple[int, int]:
    """(hits, frames with a positive): frames where the best-scored proposal is positive."""
    hits = counted = 0
    for rows in frame_rows(frames):
        if labels[rows].any():
            counted += 1
            hits += bool(labels[rows[np.argmax(scores[rows])]])
    return hits, counted


def frame_top1_executable(scores: np.ndarray, labels: np.ndarray, frames: np.ndarray, planned: np.ndarray,
                          asked: np.ndarray) -> tuple[int, int]:
    """(hits, frames with a positive) over the frames with verdicts: frames where the best-scored
    proposal that has a plan is positive."""
    hits = counted = 0
    for rows in frame_rows(frames):
        if asked[rows].any() and labels[rows].any():
            counted += 1
            ok = rows[planned[rows]]
            hits += bool(len(ok)) and bool(labels[ok[np.argmax(scores[ok])]])
    return hits, counted


class Regrets(NamedTuple):
    regret: np.ndarray          # (F,) per frame with values: its best value less its pick's
    among_planned: np.ndarray   # (F,) bool: the pick was among the proposals with a plan (the frame has verdicts)
    without_values: int         # frames left out: no proposal has a value
    without_plan: int           # frames left out: verdicts, but no proposal with a value has a plan


def frame_rows(frames: np.ndarray) -> list[np.ndarray]:
    """Each frame's row indices, ascending (so that argmax breaks ties by the lowest proposal index)."""
    _, which = np.unique(frames, return_inverse=True)
    order = np.argsort(which, kind="stable")
    return np.split(order, np.cumsum(np.bincount(which))[:-1]) if len(frames) else []


def frame_regrets(scores: np.ndarray, values: np.ndarray, frames: np.ndarray, planned: np.ndarray | None = None,
                  asked: np.ndarray | None = None) -> Regrets:
    """Per frame with a finite value: its highest value less that of the highest-scored proposal
    (with a value) that has a plan where the frame has verdicts (any row ``asked``), else of the
    highest-scored overall. Without ``planned``/``asked``: no verdicts anywhere."""
    planned = np.ones(len(scores), bool) if planned is None else planned
    asked = np.zeros(len(scores), bool) if asked is None else asked
    regret, among_planned, without_values, without_plan = [], [], 0, 0
    for rows in frame_rows(frames):
        valued = rows[np.isfinite(values[rows])]
        if not len(valued):
            without_values += 1
            continue
        with_verdicts = bool(asked[rows].any())
        candidates = valued[planned[valued]] if with_verdicts else valued
        if not len(candidates):
            without_plan += 1
            continue
        pick = candidates[np.argmax(scores[candidates])]
        regret.append(float(values[valued].max() - values[pick]))
        among_planned.append(with_verdicts)
    return Regrets(np.array(regret, np.float64), np.array(among_planned, bool), without_values, without_plan)


def regret_figures(regrets: Regrets) -> Body:
    """The ``mean_regret`` figures of the module's docstring."""
    def mean(x: np.ndarray) -> float | None:
        return round(float(x.mean()), 4) if len(x) else None

    planned = regrets.among_planned
    return {"mean_regret": mean(regrets.regret), "regret_frames": int(len(regrets.regret)),
            "mean_regret_planned": mean(regrets.regret[planned]), "regret_frames_planned": int(planned.sum()),
            "mean_regret_without_verdicts": mean(regrets.regret[~planned]),
            "regret_frames_without_verdicts": int((~planned).sum()),
            "regret_frames_without_plan": regrets.without_plan, "regret_frames_without_values": regrets.without_values}


def frame_best(scores: np.ndarray, labels: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: its best score, and whether any of its proposals singulates."""
    names, which = np.unique(frames, return_inverse=True)
    best = np.full(len(names), -np.inf)
    np.maximum.at(best, which, scores)
    has_positive = np.zeros(len(names), bool)
    has_positive[which[labels > 0]] = True
    return best, has_positive


def stop_threshold(best: np.ndarray, has_positive: np.ndarray, limit: float = FALSE_STOP_LIMIT) -> float | None:
    """The largest threshold t at which at most ``limit`` of the frames with a singulating proposal
    have no score >= t (None without such frames): the k-th lowest best score, k = floor(limit n)."""
    ranked = np.sort(best[has_positive])
    return float(ranked[int(limit * len(ranked))]) if len(ranked) else None


def stop_figures(best: np.ndarray, has_positive: np.ndarray, threshold: float) -> Body:
    """At ``threshold``: the false-stop rate, and the share of frames without a singulating proposal that stop."""
    stops = best < threshold
    return {"false_stop_rate": round(float(stops[has_positive].mean()), 4) if has_positive.any() else None,
            "stop_rate_without_positive": (round(float(stops[~has_positive].mean()), 4)
                                           if (~has_positive).any() else None)}


def stop_validation(scores: np.ndarray, labels: np.ndarray, frames: np.ndarray, pushes: np.ndarray,
                    current: float | None = None, families: np.ndarray | None = None) -> Body:
    """The ``stop`` figures of the module's docstring; ``current``: the weights' own threshold on p;
    ``families``: each row's object family, each family's kinds of frame counted apart."""
    families = np.full(len(scores), TRAIN_FAMILY) if families is None else families
    groups = {}
    for family in np.unique(families):
        for kind, select in FRAME_KINDS.items():
            rows = select(pushes) & (families == family)
            if rows.any():
                best, has_positive = frame_best(scores[rows], labels[rows], frames[rows])
                groups[kind if family == TRAIN_FAMILY else f"{family} {kind}"] = {
                    "frames_with_positive": int(has_positive.sum()),
                    "frames_without_positive": int((~has_positive).sum()),
                    "threshold": stop_threshold(best, has_positive), "best": best, "has": has_positive}
    chosen = [k["threshold"] for k in groups.values() if k["threshold"] is not None]
    # written with 6 decimals, rounded down: rounded up, the frame the threshold was taken from would stop
    threshold = math.floor(min(chosen) * 1e6) / 1e6 if chosen else None
    for k in groups.values():
        best, has_positive = k.pop("best"), k.pop("has")
        k["at_threshold"] = stop_figures(best, has_positive, threshold) if threshold is not None else None
        k["at_current"] = stop_figures(best, has_positive, current) if current is not None else None
    return {"rule": STOP_RULE, "limit": FALSE_STOP_LIMIT, "threshold": threshold, "current": current,
            "by_frame": groups}


def reliability(scores: np.ndarray, labels: np.ndarray, bins: int = BINS) -> list[Body]:
    """Per probability bin [k/bins, (k+1)/bins): count, mean probability, observed positive rate."""
    which = np.minimum((scores * bins).astype(int), bins - 1)
    out = []
    for k in range(bins):
        rows = which == k
        n = int(rows.sum())
        out.append({"bin": [k / bins, (k + 1) / bins], "n": n,
                    "mean_probability": round(float(scores[rows].mean()), 4) if n else None,
                    "observed_rate": round(float(labels[rows].mean()), 4) if n else None})
    return out


def expected_calibration_error(bins: list[Body]) -> float:
    n = sum(b["n"] for b in bins)
    return round(sum(b["n"] * abs(b["mean_probability"] - b["observed_rate"]) for b in bins if b["n"]) / max(n, 1), 4)


def dense_validation(scores: np.ndarray, labels: np.ndarray, frames: np.ndarray, executed: np.ndarray,
                     executed_labels: np.ndarray, verdicts: np.ndarray | None = None,
                     values: np.ndarray | None = None) -> Body:
    """The figures of the module's docstring, for the validation rows given (``verdicts``: each
    row's planner verdict, ``collect.VERDICTS`` index or 255 where not asked; ``values``: each
    row's ``proposal_value``, NaN where none)."""
    hits, counted = frame_top1(scores, labels, frames)
    bins = reliability(scores, labels)
    executable: Body = {"top1_executable": None, "top1_executable_hits": 0, "frames_with_verdicts": 0}
    asked = np.zeros(len(scores), bool) if verdicts is None else verdicts != 255
    if asked.any():
        e_hits, e_counted = frame_top1_executable(scores, labels, frames, verdicts == 0, asked)
        executable = {"top1_executable": round(e_hits / e_counted, 4) if e_counted else None,
                      "top1_executable_hits": e_hits, "frames_with_verdicts": int(len(np.unique(frames[asked]))),
                      "planned_share": round(float((verdicts[asked] == 0).mean()), 4)}
    values = np.full(len(scores), np.nan) if values is None else values
    planned = None if verdicts is None else verdicts == 0
    executable |= regret_figures(frame_regrets(scores, values, frames, planned, asked))
    return executable | {"proposals": int(len(labels)), "frames": int(len(np.unique(frames))),
            "positive_rate": round(float(labels.mean()), 4) if len(labels) else None,
            "average_precision": round(average_precision(scores, labels), 4),
            "top1": round(hits / counted, 4) if counted else None, "top1_hits": hits, "frames_with_positive": counted,
            "executed": int(executed.sum()), "executed_positives": int(executed_labels[executed].sum()),
            "executed_average_precision": round(average_precision(scores[executed], executed_labels[executed]), 4),
            "reliability": bins, "expected_calibration_error": expected_calibration_error(bins)}


FRAME_KINDS = {"start": lambda pushes: pushes == 1, "after_a_push": lambda pushes: pushes > 1}   # push 1: the first
KIND_FIGURES = ("frames", "proposals", "positive_rate", "average_precision", "top1", "frames_with_positive",
                "top1_executable", "frames_with_verdicts", "mean_regret", "regret_frames")


def by_frame_kind(scores: np.ndarray, labels: np.ndarray, frames: np.ndarray, executed: np.ndarray,
                  executed_labels: np.ndarray, verdicts: np.ndarray | None, pushes: np.ndarray,
                  values: np.ndarray | None = None) -> Body:
    """The main figures apart for a scene's start frames and for frames after a push (``pushes``:
    each row's push number in its scene, 1 for the first): a trial spends most of its pushes on the latter."""
    out: Body = {}
    for kind, select in FRAME_KINDS.items():
        rows = select(pushes)
        if rows.any():
            sub = dense_validation(scores[rows], labels[rows], frames[rows], executed[rows], executed_labels[rows],
                                   _subset(verdicts, rows), _subset(values, rows))
            out[kind] = {k: sub[k] for k in KIND_FIGURES}
    return out


def _subset(column: np.ndarray | None, rows: np.ndarray) -> np.ndarray | None:
    return None if column is None else column[rows]


def plot_reliability(results: dict[str, Body], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 4.4))
    ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--", label="calibrated")
    for name, result in results.items():
        bins = [b for b in result["reliability"] if b["n"]]
        ax.plot([b["mean_probability"] for b in bins], [b["observed_rate"] for b in bins], marker="o",
                label=f"{name} (AP {result['average_precision']:.2f})")
    ax.set_xlabel("predicted probability")
    ax.set_ylabel("observed positive rate (counterfactual)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Reliability on held-out scenes")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def validation_of(net: Any, data: Any, current: float | None = None) -> Body:
    """The figures of ``net`` on the validation rows of a dense data set (shared/push_cnn/training.Dataset);
    ``current``: the weights' own stop threshold on p, if known."""
    from shared.push_cnn.network import probabilities

    val = np.flatnonzero(data.split == "val")
    frames = frames_of(data.lines)[val]
    executed = np.array([data.lines[i]["executed"] for i in val], bool)
    executed_labels = np.array([data.lines[i]["executed_label"] for i in val], np.float64)
    verdicts = np.array([255 if data.lines[i].get("verdict") is None else data.lines[i]["verdict"] for i in val],
                        np.int64)
    pushes = np.array([data.lines[i]["push"] for i in val], np.int64)
    families = np.array([family_of(data.lines[i]["trial_id"]) for i in val])
    lengths = None if data.lengths is None else data.lengths[val]
    scores, labels = probabilities(net, data.inputs, lengths, rows=val), data.labels[val].astype(np.float64)
    values = np.full(len(val), np.nan) if data.values is None else data.values[val].astype(np.float64)
    columns = (scores, labels, frames, executed, executed_labels, verdicts)

    def main_figures(rows: np.ndarray) -> Body:   # the KIND_FIGURES of a subset of the rows
        sub = dense_validation(*(c[rows] for c in columns), values[rows])
        return {k: sub[k] for k in KIND_FIGURES}

    by_family = {}
    for family in np.unique(families):
        rows = families == family
        kinds = by_frame_kind(*(c[rows] for c in columns), pushes[rows], values[rows])
        by_family[str(family)] = main_figures(rows) | {
            "by_frame": kinds, "kind_mean_average_precision": kind_mean_average_precision(kinds)}
    figures = dense_validation(*columns, values)
    kinds = by_frame_kind(*columns, pushes, values)
    sizes = np.array([data.lines[i].get("objects") or 0 for i in val], np.int64)
    # where the ranker fails: dense piles apart from sparse ones
    by_pile_size = {str(int(size)): main_figures(sizes == size) for size in np.unique(sizes[sizes > 0])}
    return figures | {"by_frame": kinds, "kind_mean_average_precision": kind_mean_average_precision(kinds),
                      "by_family": by_family, "by_pile_size": by_pile_size,
                      "selection_average_precision": selection_average_precision(by_family),
                      "stop": stop_validation(scores, labels, frames, pushes, current, families)}


def selection_average_precision(by_family: Body) -> float | None:
    """The figure that picks the default weights (fixed before any weights were validated on held-out
    shapes): the kind-mean AP of each object family in the held-out set, averaged, each family
    weighing the same; with the training family alone, its kind-mean AP."""
    values = [f["kind_mean_average_precision"] for f in by_family.values()]
    return None if not values or None in values else round(float(np.mean(values)), 4)


def kind_mean_average_precision(kinds: Body) -> float | None:
    """AP averaged over the two kinds of frame, each weighing the same (a start-frame majority must
    not decide); it picked the default weights up to F3, ``selection_average_precision`` since."""
    if len(kinds) < len(FRAME_KINDS):
        return None
    return round(float(np.mean([k["average_precision"] for k in kinds.values()])), 4)


def policy_stops(directory: Path, limit: int | None = None) -> Body:
    """The collecting policy's own stop on every frame of a dense collection (both splits), by the
    scores it gave (``proposal_score``: the ranker's, its clearance check included) against the
    protocol's 0.5: the share of frames with a singulating proposal where none of its scores
    reached 0.5; how many of those had every singulating proposal scored 0 (the cnn ranker's
    clearance check: the gripper would stand inside another segment); and how many of all
    singulating proposals were scored 0. Only a collection run with a small ``--positive-threshold`` holds such frames;
    with the protocol's, the trial ended there and nothing was stored (the share is 0)."""
    from shared import records
    from shared.push_cnn.dense import COLLECTION, INTERACTIONS, frame_labels

    lines = records.ResultsLog(directory / INTERACTIONS).records()[:limit]
    counts = {kind: {"frames_with_positive": 0, "false_stops": 0, "false_stops_every_positive_zero": 0,
                     "frames_without_positive": 0, "stops": 0, "positives": 0, "positives_scored_zero": 0}
              for kind in FRAME_KINDS}
    by_scene: dict[int, list[int]] = {}
    for line in lines:
        by_scene.setdefault(line["scene_index"], []).append(line["push"])
    for index, pushes in sorted(by_scene.items()):
        with np.load(directory / "frames" / f"{index:05d}.npz") as npz:   # the columns only, not the images
            offsets, scores = npz["proposal_offsets"], npz["proposal_score"]
            labels = frame_labels(npz, slice(0, len(scores)))
        for row, push in enumerate(sorted(pushes)):
            rows = slice(int(offsets[row]), int(offsets[row + 1]))
            kind = counts["start" if push == 1 else "after_a_push"]
            stop = not len(scores[rows]) or float(np.max(scores[rows])) < DEFAULT_POSITIVE_THRESHOLD
            positive_scores = scores[rows][labels[rows] > 0]
            kind["positives"] += len(positive_scores)
            kind["positives_scored_zero"] += int((positive_scores == 0).sum())   # the clearance check's
            if len(positive_scores):
                kind["frames_with_positive"] += 1
                kind["false_stops"] += stop
                kind["false_stops_every_positive_zero"] += stop and bool((positive_scores == 0).all())
            else:
                kind["frames_without_positive"] += 1
                kind["stops"] += stop
    for kind in counts.values():
        kind["false_stop_rate"] = round(kind["false_stops"] / max(kind["frames_with_positive"], 1), 4)
    document = json.loads((directory / COLLECTION).read_text())
    return {"policy": document["policy"], "weights": document.get("weights"),
            "positive_threshold": document.get("positive_threshold", DEFAULT_POSITIVE_THRESHOLD), "by_frame": counts}


def validate(weights: list[str], directories: list[Path], plot: Path | None = None, limit: int | None = None,
             write_stop: bool = False) -> Body:
    """Each weights' figures on the validation split of the dense ``directories``; with ``write_stop``,
    each weights' manifest gets the stop threshold the rule gives on this set (``stop`` there)."""
    from shared.push_cnn.dense import load_dense_data
    from shared.push_cnn.network import decision_threshold, load_network

    data = load_dense_data(directories, limit)
    results = {}
    for name in weights:
        net, _, manifest = load_network(name)
        results[name] = validation_of(net, data, decision_threshold(manifest))
        if write_stop:
            write_stop_threshold(name, results[name]["stop"], data.digest, directories)
    if plot is not None:
        plot_reliability(results, plot)
    return {"dataset": data.digest, "directories": [str(d) for d in directories], "weights": results,
            "policy_stops": {str(d): policy_stops(d, limit) for d in directories}}


def write_stop_threshold(name: str, stop: Body, digest: str, directories: list[Path]) -> None:
    """Record the rule's threshold in the weights' manifest, where the cnn ranker reads it."""
    from shared.push_cnn.network import read_manifest, resolve_weights

    if stop["threshold"] is None:
        raise ValueError(f"{name}: no held-out frame with a singulating proposal, so no stop threshold")
    path = resolve_weights(name)
    manifest = read_manifest(path)
    manifest["stop"] = stop_entry(stop, digest, directories)
    path.with_suffix(".json").write_text(json.dumps(manifest, indent=1) + "\n")


def stop_entry(stop: Body, digest: str, directories: list[Path]) -> Body:
    """A manifest's ``stop``: the threshold, its rule, the held-out set it was chosen on, its figures."""
    return {"threshold": stop["threshold"], "rule": stop["rule"], "limit": stop["limit"], "dataset": digest,
            "directories": [str(d) for d in directories],
            "by_frame": {kind: {k: v for k, v in f.items() if k != "at_current"}
                         for kind, f in stop["by_frame"].items()}}


def main(weights: list[str], directories: list[Path], plot: Path | None, out: Path | None,
         limit: int | None = None, write_stop: bool = False) -> None:
    result = validate(weights, directories, plot, limit, write_stop)
    text = json.dumps(result, indent=1)
    if out is not None:
        out.write_text(text + "\n")
    figures = ("selection_average_precision", "kind_mean_average_precision", "average_precision", "top1",
               "top1_executable", "mean_regret", "mean_regret_planned", "regret_frames", "regret_frames_without_values",
               "executed_average_precision", "positive_rate", "proposals", "frames")
    summary = {name: {k: r[k] for k in figures} | {f"{kind} AP / top-1": (f["average_precision"], f["top1"])
                                                   for kind, f in r["by_frame"].items()} | _stop_summary(r["stop"])
               for name, r in result["weights"].items()}
    print(json.dumps(summary))
    print(json.dumps({"policy false stops (start, after a push)": {
        d: (f["by_frame"]["start"]["false_stop_rate"], f["by_frame"]["after_a_push"]["false_stop_rate"])
        for d, f in result["policy_stops"].items()}}))


def _stop_summary(stop: Body) -> Body:
    """The stop figures in one line each: threshold, and false-stop rates by kind at it and at the weights' own."""
    rates = {f"{kind} false stops (rule / own)": ((f["at_threshold"] or {}).get("false_stop_rate"),
                                                 (f["at_current"] or {}).get("false_stop_rate"))
             for kind, f in stop["by_frame"].items()}
    return {"stop threshold (rule / own)": (stop["threshold"], stop["current"])} | rates
