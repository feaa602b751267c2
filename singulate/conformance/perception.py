"""perception's checks (docs/protocol.md, ``singulate/proposals``): every frame published on
NS/robot/frame gets one proposals message naming it, whose table, segments and proposals fit the
frame; a frame it cannot use gets a proposals message with ``error`` and an error report.

The checks publish synthetic frames on NS/robot/frame: run them on a stack that is not in a trial."""

from __future__ import annotations

import time

import numpy as np
import zenoh

from shared.keys import Keys
from shared.messages import FRAME, PROPOSALS
from shared.protocol import FrameIds
from singulate.conformance.common import (
    LIMITS,
    Body,
    Check,
    Tap,
    errors_tap,
    liveliness,
    newer_minor,
    other_major,
    rejected,
    report_problems,
    verdict,
    wrong_schema,
)
from singulate.conformance.synthetic import BOXES, TABLE_Z, bare_table, project, synthetic_frame

ROLE = "perception"
PLANE_TOL = 0.01              # m the found table may lie off the synthetic one
CONTEXT = {"trial_id": "conformance", "push": 0, "step": 0, "seed": 0}


def _answer(session: zenoh.Session, keys: Keys, payload: bytes, frame_id: str,
            wait: float | None = None) -> tuple[Body | None, str]:
    """Publish a frame; perception's proposals for it, or why there are none."""
    wait = LIMITS.answer_s if wait is None else wait
    with Tap(session, keys.proposals, PROPOSALS) as tap:
        began = time.perf_counter()
        session.put(keys.frame, payload)
        body = tap.by_frame(frame_id, wait)
        if body is not None:
            return body, f"{len(body['proposals']['angle'])} proposals in {1000 * (time.perf_counter() - began):.0f} ms"
        bad = f"; {len(tap.invalid)} invalid messages there: {tap.invalid[0][:200]}" if tap.invalid else ""
        return None, f"no singulate/proposals for frame {frame_id} on {keys.proposals} within {wait:.0f} s{bad}"


def _echo_problems(frame: Body, p: Body) -> list[str]:
    problems = [f"{name} {p[name]!r} is not the frame's {frame[name]!r}"
                for name in ("stamp", "width", "height") if p[name] != frame[name]]
    problems += [f"{name} is not the frame's" for name in ("K", "T_base_camera")
                 if not np.allclose(p[name], frame[name])]
    return problems + ([f"error: {p['error']}"] if p.get("error") else [])


def _signed_area(hull: np.ndarray) -> float:
    x, y = hull[:, 0], hull[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _table_problems(p: Body) -> list[str]:
    table = p.get("table")
    if table is None:
        return ["no table"]
    n, d, hull = table["normal"], table["offset"], table["hull"]
    problems = []
    if abs(np.linalg.norm(n) - 1.0) > 1e-3 or n[2] <= 0:
        problems.append(f"normal {np.round(n, 3).tolist()} is not a unit vector pointing up")
    seen = np.array([[0.35, 0.3, TABLE_Z], [0.75, -0.3, TABLE_Z], [0.6, 0.0, TABLE_Z]])   # bare table in view
    if np.abs(seen @ n + d).max() > PLANE_TOL:
        problems.append(f"the plane is {100 * np.abs(seen @ n + d).max():.1f} cm off the frame's table (z {TABLE_Z} m)")
    if len(hull) < 3:
        return problems + [f"a hull of {len(hull)} corners"]
    if np.abs(hull @ n + d).max() > PLANE_TOL:
        problems.append("hull corners off the plane")
    if _signed_area(hull) <= 0:
        problems.append("the hull is not counter-clockwise seen from above")
    return problems


def _segment_problems(frame: Body, p: Body) -> list[str]:
    seg = p.get("segments")
    if seg is None:
        return ["no segments"]
    K, T = frame["K"], frame["T_base_camera"]
    tops = project(K, T, np.array([[*box.centre, box.top] for box in BOXES]))
    ids = [int(seg[v, u]) for u, v in np.rint(tops).astype(int)]
    problems = []
    if 0 in ids:
        problems.append(f"a box's top is in no segment (segment ids at the tops: {ids})")
    elif len(set(ids)) < len(ids):
        problems.append(f"the two boxes share segment {ids[0]}")
    share = float((seg[bare_table(K, T)] != 0).mean())
    if share > 0.02:
        problems.append(f"{100 * share:.1f} % of the bare table's pixels are in a segment (the table is 0)")
    return problems + (["negative segment ids"] if seg.min() < 0 else [])


def _count(problems: list[str], bad: np.ndarray, text: str) -> None:
    if bad.any():
        problems.append(f"{int(bad.sum())} of {len(bad)}: {text} (first: proposal {int(np.argmax(bad))})")


def _inside(points: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """Which points lie inside the convex, counter-clockwise hull (in x, y)."""
    a, b = hull[:, :2], np.roll(hull[:, :2], -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (points[:, None, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (points[:, None, 0] - a[:, 0])
    return (cross >= -1e-9).all(axis=1)


def _proposal_problems(frame: Body, p: Body) -> list[str]:
    c = p["proposals"]
    n = len(c["angle"])
    if n == 0:
        return ["no proposals for two boxes on a table"]
    K, T = frame["K"], frame["T_base_camera"]
    d, start, pixel = c["direction"], c["start"], c["pixel"]
    problems: list[str] = []
    _count(problems, (np.abs(np.linalg.norm(d, axis=1) - 1) > 1e-3) | (np.abs(d[:, 2]) > 1e-3),
           "the direction is not a unit vector parallel to the floor")
    _count(problems, np.abs(project(K, T, start) - pixel).max(axis=1) > 1.0, "pixel is not the start's projection")
    _count(problems, (pixel < 0).any(axis=1) | (pixel[:, 0] >= frame["width"]) | (pixel[:, 1] >= frame["height"]),
           "pixel outside the image")
    image = project(K, T, start + 0.05 * d) - project(K, T, start)
    off = np.angle(np.exp(1j * (c["angle"] - np.arctan2(image[:, 1], image[:, 0]))))
    _count(problems, (np.abs(off) > 0.05) | (c["angle"] <= -np.pi) | (c["angle"] > np.pi),
           "angle is not atan2(dv, du) of the push in the image, in (-pi, pi]")
    _count(problems, c["length"] <= 0, "length is not positive")
    ids = np.unique(p["segments"]) if p.get("segments") is not None else np.zeros(0)
    _count(problems, ~np.isin(c["segment"], ids[ids > 0]), "segment is not a segment of the message")
    height = start[:, 2] - TABLE_Z
    _count(problems, (height < 0.009) | (height > max(b.height for b in BOXES) + 0.01),
           "the start is not on an object (1 cm above the table up to its top)")
    if p.get("table") is not None and len(p["table"]["hull"]) >= 3:
        _count(problems, ~_inside(start + c["length"][:, None] * d, p["table"]["hull"]),
               "the push ends outside the table's hull")
    return problems


def _context_problems(frame: Body, p: Body) -> list[str]:
    got = p.get("context") or {}
    if any(got.get(k) != v for k, v in frame["context"].items()):
        return [f"context {got} is not the frame's {frame['context']}"]
    return []


def _content_checks(frame: Body, p: Body | None, why: str) -> list[Check]:
    names = {"echo": "the proposals message carries the frame's stamp, size and camera, and no error",
             "table": "its table is the frame's table (plane within 1 cm, a counter-clockwise hull on it)",
             "segments": "its segments: each box a segment of its own, the bare table none",
             "proposals": "every proposal: a unit push along the floor from an object, its pixel and angle "
                          "from the camera, a segment of the message, ending on the table",
             "context": "the frame's context is copied into its proposals"}
    if p is None:
        return [Check(name, False, f"nothing to check: {why}") for name in names.values()]
    found = {"echo": _echo_problems(frame, p), "table": _table_problems(p), "segments": _segment_problems(frame, p),
             "proposals": _proposal_problems(frame, p), "context": _context_problems(frame, p)}
    return [verdict(names[k], found[k]) for k in names]


def _unusable_frame(session: zenoh.Session, keys: Keys, frame_id: str, wait: float) -> Check:
    name = "a frame without valid depth: a proposals message with error and none, and an error report naming it"
    with errors_tap(session, keys, ROLE) as errors:
        p, why = _answer(session, keys, FRAME.encode(synthetic_frame(frame_id, valid_depth=False)), frame_id, wait)
        problems = [why] if p is None else []
        if p is not None and (not p.get("error") or len(p["proposals"]["angle"])):
            problems.append(f"error {p.get('error')!r} with {len(p['proposals']['angle'])} proposals")
        problems += report_problems(errors, ROLE, keys.frame, mention=frame_id)
    return verdict(name, problems, (p or {}).get("error") or "")


def _answered(session: zenoh.Session, keys: Keys, name: str, payload: bytes, frame_id: str, wait: float) -> Check:
    p, why = _answer(session, keys, payload, frame_id, wait)
    return Check(name, p is not None, why)


def check_perception(session: zenoh.Session, keys: Keys, allow_motion: bool = False) -> list[Check]:
    """Every check of a running perception (it never moves anything: ``allow_motion`` is unused)."""
    ids = FrameIds("conformance")
    checks = [liveliness(session, keys, ROLE)]
    frame = synthetic_frame(ids.next(), context=CONTEXT)
    p, why = _answer(session, keys, FRAME.encode(frame), frame["frame_id"])
    checks.append(Check(f"a frame on {keys.frame} gets a singulate/proposals naming it on {keys.proposals}",
                        p is not None, why))
    checks += _content_checks(frame, p, why)
    wait = LIMITS.answer_s if p is not None else LIMITS.report_s   # first one unanswered: no long waits
    checks.append(_unusable_frame(session, keys, ids.next(), wait))
    newer = ids.next()
    checks.append(_answered(session, keys, "a frame of a newer minor, with a field it does not know, is used",
                            newer_minor(FRAME, synthetic_frame(newer)), newer, wait))
    checks.append(rejected(session, keys, ROLE, keys.frame, wrong_schema(),
                           f"a message of another schema on {keys.frame} is reported on {keys.errors(ROLE)}"))
    checks.append(rejected(session, keys, ROLE, keys.frame, other_major(FRAME, synthetic_frame(ids.next())),
                           f"a frame of major {FRAME.version[0] + 1} is reported on {keys.errors(ROLE)}"))
    last = ids.next()
    checks.append(_answered(session, keys, "it still answers frames after bad ones",
                            FRAME.encode(synthetic_frame(last)), last, wait))
    return checks
