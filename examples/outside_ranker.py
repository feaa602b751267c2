"""A ranker written from docs/protocol.md alone: zenoh, msgpack and numpy, no singulate imports.

It scores a push by how well it points away from the centre of the pile (the mean of all
proposal starts): 1 straight out, 0.5 sideways, 0 straight in. Run it in place of the stack's:

    singulate up --skip ranker &
    python examples/outside_ranker.py --connect tcp/127.0.0.1:7447
    singulate trial --scene scenes/exp1/000.json --ranker outside-example
"""

from __future__ import annotations

import argparse
import json
import time

import msgpack
import numpy as np
import zenoh

IMPLEMENTATION = "outside-example"   # the name in the liveliness token: `trial --ranker` must give it


def pack(schema: str, body: dict) -> bytes:
    """The envelope {schema, version, body}; an array as {dtype, shape, data} (little-endian, C order)."""
    def wire(v):
        return {"dtype": v.dtype.str, "shape": list(v.shape), "data": v.tobytes()} if isinstance(v, np.ndarray) else v
    return msgpack.packb({"schema": schema, "version": [1, 0], "body": {k: wire(v) for k, v in body.items()}})


def array(field: dict) -> np.ndarray:
    return np.frombuffer(field["data"], dtype=np.dtype(field["dtype"])).reshape(field["shape"])


def score(proposals: dict) -> np.ndarray:
    start, direction = array(proposals["start"])[:, :2], array(proposals["direction"])[:, :2]
    outward = start - start.mean(axis=0) if len(start) else start
    norms = np.linalg.norm(outward, axis=1) * np.linalg.norm(direction, axis=1)
    cos = (outward * direction).sum(axis=1) / np.maximum(norms, 1e-9)   # 0 where a start is the centre
    return (0.5 + 0.5 * np.clip(cos, -1.0, 1.0)).astype("<f8")   # float64 exactly: float32 is refused


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the stack's Zenoh router")
    parser.add_argument("--namespace", default="singulate")
    args = parser.parse_args()
    config = zenoh.Config()   # what every singulate session sets: a client of the router, no multicast scouting
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    key = f"{args.namespace}/ranker/rank"

    with zenoh.open(config) as session:
        errors = session.declare_publisher(f"{args.namespace}/errors/ranker")

        def on_query(query: zenoh.Query) -> None:
            began = time.perf_counter()
            try:
                envelope = msgpack.unpackb(query.payload.to_bytes())
                if envelope["schema"] != "singulate/rank_request" or envelope["version"][0] != 1:
                    raise ValueError(f"expected singulate/rank_request 1.x, not {envelope['schema']} "
                                     f"{envelope['version']}")
                body = envelope["body"]
                reply = {"frame_id": body["frame_id"], "scores": score(body["proposals"]),
                         "elapsed": time.perf_counter() - began, "implementation": IMPLEMENTATION}
            except Exception as exc:   # a request it cannot use: say why (error reply and errors key), keep serving
                report = pack("singulate/error_report", {"role": "ranker", "implementation": IMPLEMENTATION, "key": key,
                              "schema": "singulate/rank_request", "reason": f"{type(exc).__name__}: {exc}",
                              "time": time.time()})
                errors.put(report)
                return query.reply_err(report)
            query.reply(key, pack("singulate/rank_reply", reply))   # on the queried key: Zenoh refuses any other

        session.declare_queryable(key, on_query)
        # the token after the queryable, and held in a variable: a token dropped is undeclared
        token = session.liveliness().declare_token(f"{args.namespace}/alive/ranker/{IMPLEMENTATION}")
        print(f"{IMPLEMENTATION} ranking on {key} via {args.connect}", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            token.undeclare()   # the watchers see it go now; closing the session ends the rest


if __name__ == "__main__":
    main()
