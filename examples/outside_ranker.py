"""A ranker written from docs/protocol.md alone: zenoh, msgpack and numpy, no singulate imports.

It scores a push by how well it points away from the centre of the pile (the mean of all
proposal starts): 1 straight out, 0.5 sideways, 0 straight in. Run it in place of the stack's:

    singulate up --skip ranker &
    python examples/outside_ranker.py --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import msgpack
import numpy as np
import zenoh

IMPLEMENTATION = "outside-example"


def pack(schema: str, version: list[int], body: dict) -> bytes:
    """The envelope of every message: {schema, version, body}; arrays as {dtype, shape, data}."""
    def wire(value):
        if isinstance(value, np.ndarray):
            little = value.astype(value.dtype.newbyteorder("<"), copy=False)
            return {"dtype": little.dtype.str, "shape": list(little.shape),
                    "data": np.ascontiguousarray(little).tobytes()}
        if isinstance(value, dict):
            return {k: wire(v) for k, v in value.items()}
        return value
    return msgpack.packb({"schema": schema, "version": version, "body": wire(body)}, use_bin_type=True)


def array(field: dict) -> np.ndarray:
    return np.frombuffer(field["data"], dtype=np.dtype(field["dtype"])).reshape(field["shape"])


def score(body: dict) -> np.ndarray:
    proposals = body["proposals"]
    start = array(proposals["start"])[:, :2]
    direction = array(proposals["direction"])[:, :2]
    if len(start) == 0:
        return np.zeros(0)
    outward = start - start.mean(axis=0)
    norms = np.linalg.norm(outward, axis=1) * np.linalg.norm(direction, axis=1)
    cos = np.where(norms > 1e-9, (outward * direction).sum(axis=1) / np.maximum(norms, 1e-9), 0.0)
    return 0.5 + 0.5 * cos


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the stack's Zenoh router")
    parser.add_argument("--namespace", default="singulate")
    args = parser.parse_args()

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    key = f"{args.namespace}/ranker/rank"

    def refuse(query: zenoh.Query, reason: str) -> None:
        print(f"refused a request on {key}: {reason}", flush=True)
        report = {"role": "ranker", "implementation": IMPLEMENTATION, "key": key,
                  "schema": "singulate/rank_request", "reason": reason, "time": time.time()}
        query.reply_err(pack("singulate/error_report", [1, 0], report))

    def on_query(query: zenoh.Query) -> None:
        began = time.perf_counter()
        try:
            envelope = msgpack.unpackb(query.payload.to_bytes(), raw=False)
            if envelope.get("schema") != "singulate/rank_request" or envelope.get("version", [0])[0] != 1:
                return refuse(query, f"expected singulate/rank_request 1.x, got {envelope.get('schema')} "
                                     f"{envelope.get('version')}")
            body = envelope["body"]
            scores = score(body)
        except Exception as exc:  # a malformed request: say why, keep serving
            return refuse(query, f"{type(exc).__name__}: {exc}")
        reply = {"frame_id": body["frame_id"], "scores": scores.astype(np.float64),
                 "elapsed": time.perf_counter() - began, "implementation": IMPLEMENTATION}
        query.reply(key, pack("singulate/rank_reply", [1, 0], reply))

    queryable = session.declare_queryable(key, on_query)
    token = session.liveliness().declare_token(f"{args.namespace}/alive/ranker/{IMPLEMENTATION}")
    print(f"{IMPLEMENTATION} ranking on {key} via {args.connect}", flush=True)
    stop = threading.Event()
    try:
        stop.wait()
    except KeyboardInterrupt:
        pass
    finally:
        token.undeclare()
        queryable.undeclare()
        session.close()


if __name__ == "__main__":
    main()
