"""A run directory: results.jsonl (one fsynced line per finished trial), manifest.json, and the
report made from them (table.md like the paper's Table 1, success_vs_pushes.png)."""

from __future__ import annotations

import json
import logging
import math
import platform
import statistics
import sys
import time
from collections import Counter
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable

from shared.records import Record, ResultsLog, git_commit  # noqa: F401 (runs.ResultsLog, runs.git_commit)
from shared.shapes import object_family

log = logging.getLogger("singulate")

RESULTS = "results.jsonl"
ABORTED = "aborted.jsonl"
MANIFEST = "manifest.json"
PACKAGES = ("numpy", "scipy", "sapien", "eclipse-zenoh", "rerun-sdk", "ompl", "pr2-ikfast", "msgpack", "torch",
            "opencv-python")


def finished_trials(run_dir: Path) -> dict[str, Record]:
    """Trials of the run that ended (any termination but aborted), by trial id."""
    return {r["trial_id"]: r for r in ResultsLog(run_dir / RESULTS).records() if r.get("termination") != "aborted"}


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return versions


def write_manifest(run_dir: Path, config: dict[str, Any]) -> dict[str, Any]:
    """Create the manifest, or add this session to it; refuses a run directory of another method."""
    path = run_dir / MANIFEST
    session = {"started": time.time(), "commit": git_commit(), "argv": sys.argv, "host": platform.node()}
    if path.exists():
        manifest = json.loads(path.read_text())
        for name in ("experiment", "ranker", "weights", "referee_stop", "seed", "lengths"):
            default = 0 if name == "seed" else None   # a run made before seeds had seed 0
            held = manifest["config"].get(name, default)
            if held != config.get(name, default):
                raise ValueError(f"{run_dir} holds a run with {name}={held!r}, not "
                                 f"{config.get(name)!r}: pass another --out")
        manifest["sessions"].append(session)
    else:
        manifest = {"format": "singulate/run_manifest", "version": "1.0", "commit": session["commit"],
                    "config": config, "packages": package_versions(), "platform": platform.platform(),
                    "sessions": [session]}
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    tmp.replace(path)
    return manifest


def set_manifest_ranker(run_dir: Path, ranker: dict[str, Any]) -> None:
    """Record which ranker implementation answered (and its weights' sha256), as the trials saw it."""
    update_manifest(run_dir, {"ranker": ranker})


def update_manifest(run_dir: Path, fields: dict[str, Any]) -> None:
    """Set these fields of the run's manifest (nothing where it has none)."""
    path = run_dir / MANIFEST
    if not path.exists():
        return
    manifest = json.loads(path.read_text())
    manifest.update(fields)
    path.write_text(json.dumps(manifest, indent=1))


# ---------------------------------------------------------------- the report


def wilson(successes: int, total: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if total == 0:
        return 0.0, 1.0
    p = successes / total
    centre = (p + z * z / (2 * total)) / (1 + z * z / total)
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) / (1 + z * z / total)
    return max(0.0, centre - half), min(1.0, centre + half)


def summary(records: Iterable[Record]) -> dict[str, Any]:
    """A row of the results table. An aborted trial (one no rerun finished) counts as a failure."""
    records = list(records)
    pushes = [r.get("pushes", 0) for r in records]
    ok = sum(bool(r.get("success")) for r in records)
    mean = sum(pushes) / len(pushes) if pushes else 0.0
    std = math.sqrt(sum((p - mean) ** 2 for p in pushes) / (len(pushes) - 1)) if len(pushes) > 1 else 0.0
    ends: dict[str, int] = {}
    for r in records:
        ends[r["termination"]] = ends.get(r["termination"], 0) + 1
    ranks = sorted(p["plan_attempts"] for r in records for p in r.get("after_push", []) if p.get("plan_attempts"))
    fell = sum(any(p.get("off_table") for p in r.get("after_push", [])) for r in records)
    return {"trials": len(records), "success": ok, "rate": ok / len(records) if records else 0.0,
            "wilson": wilson(ok, len(records)), "pushes_mean": mean, "pushes_std": std, "terminations": ends,
            "executed_rank_median": float(statistics.median(ranks)) if ranks else None,
            "off_table_trials": fell, "off_table_share": fell / len(records) if records else 0.0,
            "stop_behaviour": stop_behaviour(records),
            "n_objects": sorted({r["n_objects"] for r in records}),
            "experiment": sorted({r["experiment"] for r in records}), "method": sorted({r["method"] for r in records})}


ROBOT_STOPS = ("no_positive_proposal", "seen_singulated")   # the robot's own decisions to stop


def stop_behaviour(records: Iterable[Record]) -> dict[str, Any] | None:
    """How the robot stops where the referee does not end trials (``--no-referee-stop``, stopping
    rule ``robot``; None without such trials): ``gave_up`` counts the trials that the robot ended
    itself (``ROBOT_STOPS``: no positive proposal, or perception saw the pile singulated) on a pile
    not singulated (too early); of the ``reached`` trials, whose pile was singulated after some push
    k, ``stopped_within_one`` counts those whose robot stopped after at most k + 1 pushes (not too late),
    and ``ended_within_one`` those that ended so, whatever ended them: a pile singulated by the
    budget's last push ends there, and the robot never had the choice."""
    robot = [r for r in records if r.get("stopping_rule") == "robot" and r.get("termination") != "aborted"]
    if not robot:
        return None
    gave_up = sum(r["termination"] in ROBOT_STOPS and not r.get("success") for r in robot)
    reached = within = ended = 0
    for r in robot:
        after = r.get("success_after_push") or []
        first = 0 if r.get("initial_success") else next((k + 1 for k, ok in enumerate(after) if ok), None)
        if first is None:
            continue
        reached += 1
        in_time = r.get("pushes", 0) <= first + 1
        within += r["termination"] in ROBOT_STOPS and in_time
        ended += in_time
    return {"trials": len(robot), "gave_up": gave_up, "gave_up_share": gave_up / len(robot), "reached": reached,
            "stopped_within_one": within, "stopped_within_one_share": within / reached if reached else None,
            "ended_within_one": ended}


def final_records(run_dir: Path) -> list[Record]:
    """Each trial's final record: the finished one, else its last aborted attempt (a failure)."""
    final: dict[str, Record] = {}
    for r in ResultsLog(run_dir / RESULTS).records():
        if r.get("termination") != "aborted" or final.get(r["trial_id"], {}).get("termination") in (None, "aborted"):
            final[r["trial_id"]] = r
    return list(final.values())


def success_curve(records: Iterable[Record], budget: int) -> list[float]:
    """Share of trials singulated after at most k pushes, k = 0 .. budget (the paper's figures);
    an aborted trial is a failure."""
    records = list(records)
    if not records:
        return [0.0] * (budget + 1)
    first = []
    for r in records:
        done = [0] if r.get("initial_success") else []
        done += [i + 1 for i, ok in enumerate(r["success_after_push"]) if ok]
        first.append(min(done) if done else math.inf)
    return [sum(f <= k for f in first) / len(records) for k in range(budget + 1)]


def compare_runs(a: list[Record], b: list[Record], tolerance: float = 0.001) -> list[str]:
    """What differs between two runs' final records, trial by trial: termination, push count,
    success, the chosen proposals, and final object positions beyond ``tolerance`` (m)."""
    first, second = {r["trial_id"]: r for r in a}, {r["trial_id"]: r for r in b}
    differences = [f"{t}: only in one run" for t in sorted(set(first) ^ set(second))]
    for t in sorted(set(first) & set(second)):
        x, y = first[t], second[t]
        differences += [f"{t}: {k} {x.get(k)!r} vs {y.get(k)!r}" for k in ("termination", "pushes", "success")
                        if x.get(k) != y.get(k)]
        chosen = [[p.get("proposal") for p in r.get("after_push", [])] for r in (x, y)]
        if chosen[0] != chosen[1]:
            differences.append(f"{t}: proposals {chosen[0]} vs {chosen[1]}")
        for name, pose in x.get("final_poses", {}).items():
            other = y.get("final_poses", {}).get(name)
            gap = math.dist(pose["position"], other["position"]) if other else math.inf
            if gap > tolerance:
                differences.append(f"{t}: {name} ends {1000 * gap:.1f} mm apart")
    return differences


def seeds_summary(by_seed: dict[int, list[Record]]) -> dict[str, Any]:
    """Runs of one method on one set under several seeds: each seed's success rate, their mean
    and (sample) standard deviation, and the Wilson interval of all trials pooled."""
    per_seed = {seed: summary(records) for seed, records in sorted(by_seed.items())}
    rates = [s["rate"] for s in per_seed.values()]
    mean = sum(rates) / len(rates) if rates else 0.0
    std = math.sqrt(sum((r - mean) ** 2 for r in rates) / (len(rates) - 1)) if len(rates) > 1 else 0.0
    success, trials = sum(s["success"] for s in per_seed.values()), sum(s["trials"] for s in per_seed.values())
    return {"seeds": {str(seed): {"success": s["success"], "trials": s["trials"], "rate": s["rate"],
                                  "terminations": s["terminations"]} for seed, s in per_seed.items()},
            "rate_mean": mean, "rate_std": std, "pooled": {"success": success, "trials": trials,
                                                           "wilson": wilson(success, trials)}}


def seeds_markdown(method: str, set_name: str, result: dict[str, Any]) -> str:
    lines = [f"{set_name}, {method}: one run per seed", "", "| Seed | Success/total | Success rate | Terminations |",
             "|---|---|---|---|"]
    for seed, s in result["seeds"].items():
        ends = ", ".join(f"{k} {v}" for k, v in sorted(s["terminations"].items()))
        lines.append(f"| {seed} | {s['success']}/{s['trials']} | {100 * s['rate']:.0f} % | {ends} |")
    pooled = result["pooled"]
    lo, hi = pooled["wilson"]
    lines += ["", f"Mean success rate over seeds {100 * result['rate_mean']:.1f} % (standard deviation "
              f"{100 * result['rate_std']:.1f} %); pooled {pooled['success']}/{pooled['trials']}, "
              f"95 % Wilson interval {100 * lo:.0f}-{100 * hi:.0f} %."]
    return "\n".join(lines) + "\n"


def table_markdown(runs: list[tuple[str, list[Record]]], expected: dict[str, int] | None = None) -> str:
    """The paper's Table 1 rows; ``expected``: each method's number of trials when its runs are
    whole, so that an incomplete one says so ("1/1 (1 of 25 trials: incomplete)")."""
    lines = ["| Scene set | Number of objects | Method | Success/total | Success rate (95 % Wilson) | "
             "Mean number of pushes | Terminations | Executed rank (median) | Object off the table |",
             "|---|---|---|---|---|---|---|---|---|"]
    for method, records in runs:
        s = summary(records)
        lo, hi = s["wilson"]
        whole = (expected or {}).get(method)
        short = f" ({s['trials']} of {whole} trials: incomplete)" if whole and s["trials"] < whole else ""
        ends = ", ".join(f"{k} {v}" for k, v in sorted(s["terminations"].items()))
        rank = "-" if s["executed_rank_median"] is None else f"{s['executed_rank_median']:g}"
        lines.append(f"| {','.join(s['experiment'])} | {','.join(map(str, s['n_objects']))} | {method} | "
                     f"{s['success']}/{s['trials']}{short} | "
                     f"{100 * s['rate']:.0f} % ({100 * lo:.0f}-{100 * hi:.0f} %) | "
                     f"{s['pushes_mean']:.2f} ± {s['pushes_std']:.2f} | {ends} | {rank} | "
                     f"{s['off_table_trials']}/{s['trials']} |")
    return "\n".join(lines) + "\n"


def length_rows(records: Iterable[Record]) -> dict[float, dict[str, int]]:
    """By proposal length (m), over the executed pushes: how many, how many ended in a successful
    check (the push that singulated the pile), the trials that made at least one, and how many of
    those succeeded."""
    rows: dict[float, dict[str, int]] = {}
    for r in records:
        used = set()
        for push in r.get("after_push", []):
            if push.get("length") is None or not push.get("executed", True):
                continue
            row = rows.setdefault(round(float(push["length"]), 4), {"pushes": 0, "singulating": 0, "trials": 0,
                                                                       "trials_success": 0})
            row["pushes"] += 1
            row["singulating"] += bool(push.get("success"))
            used.add(round(float(push["length"]), 4))
        for length in used:
            rows[length]["trials"] += 1
            rows[length]["trials_success"] += bool(r.get("success"))
    return dict(sorted(rows.items(), reverse=True))


def failures_by_family(records: Iterable[Record]) -> dict[str, dict[str, int]]:
    """Per shape family: the finished trials whose pile held it, and the failed ones in which it
    was one of the closest pair after the last push (what was left unsingulated), each trial
    counted once per family."""
    trials: Counter[str] = Counter()
    failed: Counter[str] = Counter()
    for r in records:
        if r.get("termination") == "aborted":
            continue
        trials.update({object_family(n) for n in r.get("final_poses") or {}})
        if not r.get("success"):
            failed.update({object_family(n) for n in (r.get("after_push") or [{}])[-1].get("closest") or []})
    return {family: {"trials": trials[family], "failed_closest": failed[family]} for family in sorted(trials | failed)}


def families_markdown(runs: list[tuple[str, list[Record]]]) -> str:
    """Failed trials by the shape families of the pair left closest, per method."""
    lines = []
    for method, records in runs:
        cells = [f"{family} {f['failed_closest']}/{f['trials']}" for family, f in failures_by_family(records).items()]
        if cells:
            lines.append(f"| {method} | {', '.join(cells)} |")
    if not lines:
        return ""
    return ("\nFailed trials by shape family (failed with one of the family in the closest pair after the last push "
            "/ trials whose pile held the family):\n\n| Method | Families |\n|---|---|\n" + "\n".join(lines) + "\n")


def stops_markdown(runs: list[tuple[str, list[Record]]]) -> str:
    """How the robot stopped, for the runs without the referee's stop (none: an empty string)."""
    lines = []
    for method, records in runs:
        stops = stop_behaviour(records)
        if stops:
            reached = stops["reached"]
            within = "-" if reached == 0 else f"{stops['stopped_within_one']}/{reached}"
            ended = "-" if reached == 0 else f"{stops['ended_within_one']}/{reached}"
            trials = stops["trials"]
            lines.append(f"| {method} | {trials} | {stops['gave_up']}/{trials} | {within} | {ended} |")
    if not lines:
        return ""
    return ("\nThe robot's own stop (`--no-referee-stop`): trials that the robot stopped itself (no positive "
            "proposal, or perception saw the pile apart) on a pile not singulated; of the trials that singulated, "
            "those that stopped themselves within one push after, and those that anything (the budget too) ended "
            "within one push after:\n\n"
            "| Method | Trials | Gave up too early | Stopped within one push | Ended within one push |\n"
            "|---|---|---|---|---|\n"
            + "\n".join(lines) + "\n")


def lengths_markdown(runs: list[tuple[str, list[Record]]]) -> str:
    """Success by executed push length: one row per method and length."""
    lines = ["| Scene set | Method | Push length | Pushes (share) | Pushes that singulated the pile | "
             "Trials with such a push | ... of them successful |", "|---|---|---|---|---|---|---|"]
    for method, records in runs:
        rows = length_rows(records)
        total = sum(row["pushes"] for row in rows.values())
        sets = ",".join(sorted({r["experiment"] for r in records}))
        for length, row in rows.items():
            lines.append(f"| {sets} | {method} | {100 * length:g} cm | {row['pushes']} "
                         f"({100 * row['pushes'] / max(total, 1):.0f} %) | {row['singulating']} | {row['trials']} | "
                         f"{row['trials_success']}/{row['trials']} |")
    return "\n".join(lines) + "\n"


MARKERS = "osD^vP*Xh<>"


def plot_success_vs_pushes(runs: list[tuple[str, list[Record]]], out: Path, title: str | None = None) -> None:
    """Success within k pushes, one line per method with its 95 % Wilson band; lines that would lie
    on each other are drawn a little apart (each method shifted by a fraction of a push, each with
    its own marker), so every one shows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    budget = max((r["budget"] for _, records in runs for r in records), default=1)
    fig, ax = plt.subplots(figsize=(5.6, 3.6), dpi=120)
    width = 0.3 / max(len(runs) - 1, 1)
    for k, (method, records) in enumerate(runs):
        curve = success_curve(records, budget)
        x = [i + (k - (len(runs) - 1) / 2) * width for i in range(budget + 1)]
        bands = [wilson(round(c * len(records)), len(records)) for c in curve]
        line, = ax.plot(x, [100 * c for c in curve], marker=MARKERS[k % len(MARKERS)], markersize=4,
                        label=f"{method} (n={len(records)})")
        ax.fill_between(x, [100 * lo for lo, _ in bands], [100 * hi for _, hi in bands], color=line.get_color(),
                        alpha=0.12, linewidth=0)
    ax.set_xlabel("number of pushes")
    ax.set_ylabel("success rate (%), 95 % Wilson band")
    ax.set_xlim(-0.3, budget + 0.3)
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=7)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def _trials_planned(run_dir: Path, found: int) -> int:
    """How many trials a run directory's run was to have (its manifest's scenes), else ``found``."""
    try:
        return len(json.loads((run_dir / MANIFEST).read_text())["config"]["scenes"]) or found
    except (OSError, ValueError, KeyError, TypeError):
        return found


def method_label(run_dir: Path, records: list[Record]) -> str:
    methods = sorted({r["method"] for r in records})
    return ",".join(methods) if methods else run_dir.name


def write_report(run_dirs: list[Path], out_dir: Path) -> tuple[Path, list[Path]]:
    """table.md of one or several run directories (rows by experiment, then in the order given)
    and one success-vs-pushes plot per experiment, into ``out_dir``: ``success_vs_pushes.png``
    when the runs are of one experiment, else ``success_vs_pushes_<experiment>.png`` each."""
    missing = [str(d) for d in run_dirs if not (d / RESULTS).is_file()]
    if missing:   # a log file or a typo would otherwise become an empty row of 0/0
        raise ValueError(f"not run directories (no {RESULTS} in them): {', '.join(missing)}")
    experiments: dict[str, dict[str, list[Record]]] = {}   # experiment -> method -> its runs' records, merged
    expected: dict[str, int] = {}
    for run_dir in run_dirs:
        records = final_records(run_dir)
        method = method_label(run_dir, records)
        key = ",".join(sorted({r.get("experiment") or "" for r in records})) or "none"
        experiments.setdefault(key, {}).setdefault(method, []).extend(records)
        expected[method] = expected.get(method, 0) + _trials_planned(run_dir, len(records))
    order = sorted(experiments)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = out_dir / "table.md"
    rows = [(method, records) for key in order for method, records in experiments[key].items()]
    table.write_text(table_markdown(rows, expected) + "\nBy executed push length (the proposal's length):\n\n"
                     + lengths_markdown(rows) + stops_markdown(rows) + families_markdown(rows))
    figures = []
    for key in order:
        figure = out_dir / ("success_vs_pushes.png" if len(order) == 1 else f"success_vs_pushes_{key}.png")
        plot_success_vs_pushes(list(experiments[key].items()), figure, title=key if len(order) > 1 else None)
        figures.append(figure)
    return table, figures
