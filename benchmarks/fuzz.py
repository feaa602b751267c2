"""Fuzz over Zenoh: malformed and adversarial messages to every queryable and subscription of a
running stack; every one must be refused or answered, no service may die, and each role must
serve a valid request afterwards.

    python benchmarks/fuzz.py [--malformed 2000] [--adversarial 100] [--seed 0] [--keys rank plan ...]

A private stack (baseline ranker, the privileged labeller of ``collect --lanes``, no Rerun
sink) starts on loopback. Per key, from an example
body built from the key's schema (shared/messages.py; required fields only):
- ``malformed`` cases that the wire must refuse before any work (docs/protocol.md, "Envelope and
  encoding"): the envelope truncated, random bytes, an unknown major, another schema, the body not
  a map, a required field missing, a field of the wrong type, an array of the wrong dtype, with
  data that does not match its shape, over its element limit, NaN in a finite number;
- ``adversarial`` cases that pass the schema: the limits of every field (empty and long
  arrays, strings at their length limit, numbers at their bounds, NaN in image arrays).
A query is counted ``refused`` (an error reply), ``answered`` (a reply), or ``no_answer`` (none
within the timeout: a hang). A publication is counted by the error reports on NS/errors/ROLE.
After each key every service's liveliness token must still be up, and at the end each role
answers NS/config/ROLE. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import messages as m  # noqa: E402
from shared.liveliness import AliveWatch  # noqa: E402
from shared.session import open_session  # noqa: E402
from shared.wire import Array, Bool, Float, Int, ListOf, Map, Schema, Str, Struct  # noqa: E402
from singulate.launcher import Stack, StackOptions  # noqa: E402

ROLES = ("simrobot", "perception", "ranker", "planner", "orchestrator", "labeller")   # the labeller: collect's
QUERY_S = 30.0   # s a refused or adversarial query may take before it counts as a hang


def example(spec: Any) -> Any:
    """A wire-level value (arrays as their maps) that the spec accepts, required fields only."""
    if isinstance(spec, Struct):
        return {name: example(s) for name, s in spec.fields.items() if name not in spec.optional}
    if isinstance(spec, Array):
        shape = [1 if n is None else n for n in spec.shape]
        return _array(np.zeros(shape, spec.dtype))
    if isinstance(spec, ListOf):
        return [example(spec.item) for _ in range(spec.min_len)]
    if isinstance(spec, Str):
        return spec.choices[0] if spec.choices else "x"
    if isinstance(spec, Int):
        return spec.lo if spec.lo is not None else 0
    if isinstance(spec, Float):
        return float(spec.lo) if spec.lo is not None else 0.0
    if isinstance(spec, Bool):
        return False
    if isinstance(spec, Map):
        return {}
    raise TypeError(f"no example for {spec!r}")


def _array(values: np.ndarray) -> dict[str, Any]:
    return {"dtype": values.dtype.str, "shape": list(values.shape), "data": values.tobytes()}


def paths(spec: Struct, prefix: tuple = ()) -> list[tuple[tuple, Any]]:
    """Every required field of the example body: (path, its spec)."""
    out = []
    for name, s in spec.fields.items():
        if name in spec.optional:
            continue
        out.append(((*prefix, name), s))
        if isinstance(s, Struct):
            out += paths(s, (*prefix, name))
    return out


def _set(body: dict, path: tuple, value: Any) -> dict:
    """A copy of ``body`` with the field at ``path`` set to ``value`` (or dropped: ``_DROP``)."""
    body = copy.deepcopy(body)
    target = body
    for name in path[:-1]:
        target = target[name]
    if value is _DROP:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return body


_DROP = object()
WRONG = {Str: 7, Int: "7", Float: "7.0", Bool: "yes", Array: 7, ListOf: 7, Map: 7, Struct: [7]}


def envelope(schema: Schema, body: Any, version: list | None = None, name: str | None = None) -> bytes:
    return msgpack.packb({"schema": name or schema.name, "version": version or list(schema.version), "body": body},
                         use_bin_type=True)


def malformed(schema: Schema, rng: random.Random) -> bytes:
    """One case the wire must refuse."""
    good = example(schema.body)
    fields = paths(schema.body)
    arrays = [(p, s) for p, s in fields if isinstance(s, Array)]
    kind = rng.choice(["truncated", "garbage", "major", "schema", "not_a_map"] + ["field"] * 3 * bool(fields)
                      + ["dtype", "mismatch", "oversized"] * bool(arrays)
                      + ["nan"] * any(isinstance(s, Float) for _, s in fields))
    whole = envelope(schema, good)
    if kind == "truncated":
        return whole[:rng.randrange(0, len(whole))]
    if kind == "garbage":
        return rng.randbytes(rng.randrange(0, 512))
    if kind == "major":
        return envelope(schema, good, [schema.version[0] + rng.randrange(1, 50), 0])
    if kind == "schema":
        return envelope(schema, good, name=f"singulate/no_such_{rng.randrange(10**6)}")
    if kind == "not_a_map":
        return envelope(schema, rng.choice([[], 7, "body", None, 1.5]))
    if kind == "field":
        path, spec = rng.choice(fields)
        value = _DROP if rng.random() < 0.4 else WRONG[type(spec)]
        return envelope(schema, _set(good, path, value))
    if kind == "nan":
        path, _ = rng.choice([(p, s) for p, s in fields if isinstance(s, Float)])
        return envelope(schema, _set(good, path, math.nan))
    path, spec = rng.choice(arrays)
    value = dict(example(spec))
    if kind == "dtype":
        value["dtype"] = rng.choice([d for d in ("<f4", "<f8", "|u1", "<i4", "<i8", "|b1", "bogus", ">f8")
                                     if d != np.dtype(spec.dtype).str])
    elif kind == "mismatch":
        value["data"] = value["data"] + b"\0" * rng.randrange(1, 64)
    else:
        value["shape"] = [spec.max_elements + rng.randrange(1, 10**6)] + [1] * (len(spec.shape) - 1)
    return envelope(schema, _set(good, path, value))


def adversarial(schema: Schema, rng: random.Random) -> bytes:
    """One case the schema accepts: fields at their limits."""
    body = example(schema.body)
    for path, spec in paths(schema.body):
        if rng.random() < 0.5:
            continue
        if isinstance(spec, Array):
            n = rng.choice([0, 1, 2, 64, min(spec.max_elements, 4096)])
            shape = [n if d is None else d for d in spec.shape]
            if math.prod(shape) > spec.max_elements:
                shape = [0 if d is None else d for d in spec.shape]
            values = np.zeros(shape, spec.dtype)
            if values.dtype.kind == "f" and not spec.finite and values.size:
                values.flat[rng.randrange(values.size)] = rng.choice([math.nan, math.inf, -math.inf])
            body = _set(body, path, _array(values))
        elif isinstance(spec, Str):
            body = _set(body, path, rng.choice(spec.choices) if spec.choices else "é" * min(spec.max_len // 2, 2048))
        elif isinstance(spec, Int):
            body = _set(body, path, rng.choice([v for v in (spec.lo, spec.hi) if v is not None] or [2**62]))
        elif isinstance(spec, Float):
            body = _set(body, path, rng.choice([v for v in (spec.lo, spec.hi) if v is not None] or [1e300, -1e300]))
    return envelope(schema, body)


def targets(keys: Any) -> list[tuple[str, str, str, Schema]]:
    """(name, kind, key, schema) of every queryable and subscription the stack's roles serve."""
    found = [("reset", "query", keys.reset, m.RESET_REQUEST), ("execute", "query", keys.execute, m.EXECUTE_REQUEST),
             ("capture", "query", keys.capture, m.CAPTURE_REQUEST), ("abort", "query", keys.abort, m.ABORT_REQUEST),
             ("ground_truth", "query", keys.ground_truth_query, m.GROUND_TRUTH_REQUEST),
             ("physics_state", "query", keys.ground_truth_state, m.PHYSICS_STATE_REQUEST),
             ("rank", "query", keys.rank, m.RANK_REQUEST), ("plan", "query", keys.plan, m.PLAN_REQUEST),
             ("trial", "query", keys.trial, m.TRIAL_REQUEST),
             ("label", "query", keys.ground_truth_label, m.LABEL_REQUEST),
             ("frame", "publication", keys.frame, m.FRAME), ("proposals", "publication", keys.proposals, m.PROPOSALS)]
    return found + [(f"config/{role}", "query", keys.config(role), m.CONFIG_REQUEST) for role in ROLES]


def ask(session: Any, key: str, payload: bytes) -> str:
    for reply in session.get(key, payload=payload, timeout=QUERY_S):
        return "answered" if reply.ok is not None else "refused"
    return "no_answer"


def fuzz_key(session: Any, watch: AliveWatch, target: tuple, n_bad: int, n_odd: int, seed: int) -> dict[str, Any]:
    name, kind, key, schema = target
    rng = random.Random(f"{seed}/{name}")
    counts: dict[str, dict[str, int]] = {"malformed": {}, "adversarial": {}}
    began = time.perf_counter()
    for label, make, n in (("malformed", malformed, n_bad), ("adversarial", adversarial, n_odd)):
        for _ in range(n):
            payload = make(schema, rng)
            if kind == "query":
                outcome = ask(session, key, payload)
            else:
                session.put(key, payload)
                outcome = "published"
            counts[label][outcome] = counts[label].get(outcome, 0) + 1
            if kind == "publication":
                time.sleep(0.002)   # inboxes are bounded (64): a flood is dropped, not a failure
    missing = watch.missing(ROLES)
    return {"key": name, "kind": kind, **counts, "seconds": round(time.perf_counter() - began, 1),
            "services_missing_after": missing}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--malformed", type=int, default=2000)
    parser.add_argument("--adversarial", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keys", nargs="+", help="only these targets (default all)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        options = StackOptions(namespace="fuzz", router_port=0, rerun=False, run_dir=Path(tmp),
                               extra_env={"SINGULATE_RANKER": "baseline"}, labeller=True)
        with Stack(options) as stack:
            stack.wait_ready(timeout=300)
            with open_session(stack.session_config) as session:
                keys = stack.session_config.keys
                watch = AliveWatch(session, keys)
                errors: Counter[str] = Counter()   # error reports by role
                sub = session.declare_subscriber(
                    keys.all_errors, lambda sample: errors.update([str(sample.key_expr).rsplit("/", 1)[-1]]))
                rows = [fuzz_key(session, watch, t, args.malformed, args.adversarial, args.seed)
                        for t in targets(keys) if not args.keys or t[0] in args.keys]
                time.sleep(2.0)
                served = {role: ask(session, keys.config(role), envelope(m.CONFIG_REQUEST, {})) for role in ROLES}
                sub.undeclare()
                watch.close()
            restarts = stack.restarts()
    ok = all(not r["services_missing_after"] for r in rows) and set(served.values()) == {"answered"} and not restarts
    bad_accepted = sum(r["malformed"].get("answered", 0) for r in rows)
    hangs = sum(r[label].get("no_answer", 0) for r in rows for label in ("malformed", "adversarial"))
    print(json.dumps({"benchmark": "fuzz", "seed": args.seed, "keys": rows, "error_reports": errors,
                      "served_after": served, "restarts": restarts, "malformed_answered": bad_accepted,
                      "no_answer": hangs, "ok": ok and bad_accepted == 0 and hangs == 0}))


if __name__ == "__main__":
    main()
