"""Compact summaries of runs, small enough to commit (``docs/results/runs/*.json``), and the one
results table made from them (the README's): run directories stay out of git, their figures do
not.

A summary holds what a table row needs and where it came from: the set, the method, the seed,
perception's push lengths, each trial's outcome (for scene-by-scene comparisons), the counts,
the commit and the command. ``results_table`` pools a row's seeds per set.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

from singulate.runs import MANIFEST, final_records, method_label, summary, wilson

FORMAT = "singulate/run_summary"
VERSION = "1.0"
SETS = ("exp1", "exp2", "exp3", "exp4")
PAPER = {"exp1": 68, "exp2": 70, "exp3": 50, "exp4": 40}   # the paper's Push-CNN on a real PR2, % (Table 1)
PAPER_ROW = "the paper (real PR2, Push-CNN)"


def lengths_of(manifest: dict[str, Any]) -> list[float] | None:
    """Perception's push lengths in a run: as its perception said (the manifest's settings), else
    as asked for, else None (a run from before lengths: the one 20 cm push)."""
    found = manifest.get("settings", {}).get("perception", {}).get("settings", {}).get("lengths")
    asked = manifest.get("config", {}).get("lengths")
    chosen = found if found is not None else asked
    return [float(n) for n in chosen] if chosen is not None else None


def summarize(run_dir: Path, row: str | None = None, order: int = 50) -> dict[str, Any]:
    """The summary of one run directory; ``row``: its row's name in the results table (default:
    the method and its push lengths), ``order``: where the row stands (rows sort by it, then by
    name)."""
    path = run_dir / MANIFEST
    if not path.is_file():
        raise ValueError(f"{run_dir} is not a run directory (no {MANIFEST} in it)")
    manifest = json.loads(path.read_text())
    config, records = manifest["config"], final_records(run_dir)
    figures, lengths = summary(records), lengths_of(manifest)
    method = method_label(run_dir, records)
    argv = manifest["sessions"][0].get("argv") or []
    stop = stop_rule_of(records)
    default_row = f"{method}, lengths {'/'.join(f'{100 * n:g}' for n in lengths or [0.2])} cm" + \
        (", separation stop" if stop == "separation" else "")
    return {
        "format": FORMAT, "version": VERSION, "set": config.get("set"), "method": method,
        "row": row or default_row, "stop_rule": stop,
        "order": order, "seed": config.get("seed", 0), "lengths": lengths, "privileged": bool(config.get("privileged")),
        "trials": figures["trials"], "expected": len(config.get("scenes") or []), "success": figures["success"],
        "pushes_mean": round(figures["pushes_mean"], 3), "terminations": figures["terminations"],
        "off_table_trials": figures["off_table_trials"], "commit": manifest.get("commit"),
        "command": shlex.join(["singulate", *argv[1:]]) if argv else None,
        "outcomes": {r["trial_id"]: {"success": bool(r.get("success")), "pushes": r.get("pushes", 0),
                                     "termination": r.get("termination")} for r in records},
    }


def stop_rule_of(records: list[dict[str, Any]]) -> str:
    """The robot's stop rule in a run's records: "scores" for records from before stop rules."""
    rules = {r.get("stop_rule") or "scores" for r in records if r.get("termination") != "aborted"}
    if len(rules) > 1:
        raise ValueError(f"a run with several stop rules: {sorted(rules)}")
    return rules.pop() if rules else "scores"


def load_summary(path: Path) -> dict[str, Any]:
    try:
        found = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    if not _is_summary(found):
        raise ValueError(f"{path}: not a run summary ({FORMAT})")
    return found


def _is_summary(found: Any) -> bool:
    return isinstance(found, dict) and found.get("format") == FORMAT


def load_summaries(folder: Path) -> list[dict[str, Any]]:
    found = sorted(folder.glob("*.json"))
    out = [json.loads(p.read_text()) for p in found]
    bad = [str(p) for p, s in zip(found, out) if not _is_summary(s)]
    if bad:
        raise ValueError(f"not run summaries ({FORMAT}): {', '.join(bad)}")
    return out


def cell(summaries: list[dict[str, Any]]) -> str:
    """One row's figure on one set, its seeds pooled: "67/75 = 89 % (seeds 0-2)"; an incomplete
    run says how many of its trials it has."""
    success, trials = sum(s["success"] for s in summaries), sum(s["trials"] for s in summaries)
    expected = sum(s["expected"] or s["trials"] for s in summaries)
    seeds = sorted({s["seed"] for s in summaries})
    where = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {','.join(map(str, seeds))}"
    lo, hi = wilson(success, trials)
    text = f"{success}/{trials} = {100 * success / max(trials, 1):.0f} % ({100 * lo:.0f}-{100 * hi:.0f}; {where})"
    return text + (f", {trials} of {expected} trials" if trials < expected else "")


def results_table(summaries: list[dict[str, Any]]) -> str:
    """The results table: the paper's row, then one row per ``row`` name (by ``order``, then name),
    one column per experiment."""
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for s in sorted(summaries, key=lambda s: (s.get("order", 50), s["row"])):
        rows.setdefault(s["row"], {}).setdefault(s["set"], []).append(s)
    lines = ["| | " + " | ".join(f"{name} ({n} objects)" for name, n in zip(SETS, (4, 6, "6 identical", 8))) + " |",
             "|---|" + "---|" * len(SETS), f"| {PAPER_ROW} | " + " | ".join(f"{PAPER[name]} %" for name in SETS) + " |"]
    for row, by_set in rows.items():
        lines.append(f"| {row} | " + " | ".join(cell(by_set[name]) if name in by_set else "-" for name in SETS) + " |")
    return "\n".join(lines) + "\n"


def compare(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Trials whose outcome differs between two summaries of the same set: "exp1/003: success
    after 4 pushes -> budget after 11"."""
    def said(o: dict[str, Any]) -> str:
        return f"{'success' if o['success'] else o['termination']} after {o['pushes']}"

    return [f"{t}: {said(a['outcomes'][t])} -> {said(b['outcomes'][t])}" for t in sorted(a["outcomes"])
            if t in b["outcomes"] and a["outcomes"][t]["success"] != b["outcomes"][t]["success"]]


def file_name(summary: dict[str, Any]) -> str:
    """Where a summary goes in its folder: ``<set>-<method>-s<seed>[-l<lengths in cm>][-separation].json``."""
    lengths = summary["lengths"]
    tag = "" if lengths is None else "-l" + "_".join(f"{100 * n:g}" for n in lengths)
    tag += "-separation" if summary.get("stop_rule") == "separation" else ""
    return f"{summary['set']}-{summary['method']}-s{summary['seed']}{tag}.json".replace("/", "_")


TABLE_START = "<!-- results table: singulate report --table docs/results/runs -->"
TABLE_END = "<!-- end of results table -->"


def readme_table(text: str) -> str:
    """The results table as a README holds it, between its two markers."""
    start, end = text.index(TABLE_START) + len(TABLE_START), text.index(TABLE_END)
    return text[start:end].strip("\n") + "\n"


def with_table(text: str, table: str) -> str:
    """The README with ``table`` between its markers."""
    start, end = text.index(TABLE_START) + len(TABLE_START), text.index(TABLE_END)
    return text[:start] + "\n" + table + text[end:]
