"""Frame benchmark: simrobot's render + publish time per RGB-D frame (the service's own path:
render, frame and ground-truth messages, publication), and transport latency from publish to a
subscriber's decoded arrays, over a loopback Zenoh router.

    python benchmarks/bench_frames.py [--frames 40] [--width 960 --height 540]

Prints p50 / p95 of each and a final line of JSON with the figures (milliseconds).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.simrobot.service import SimRobotService  # noqa: E402
from services.simrobot.sim import CameraConfig  # noqa: E402
from shared.messages import FRAME  # noqa: E402
from shared.scene import SCENES_ROOT, load_scene  # noqa: E402
from shared.session import SessionConfig, open_session  # noqa: E402
from singulate.launcher import free_port  # noqa: E402


def _percentiles(values: list[float]) -> dict[str, float]:
    return {"p50": round(float(np.percentile(values, 50)), 2), "p95": round(float(np.percentile(values, 95)), 2)}


def _receiver(session, key: str, sent: dict[str, float]) -> tuple[list[float], threading.Event, threading.Thread]:
    """A worker that decodes each frame, as the services do, and records its latency (ms)."""
    latencies: list[float] = []
    done = threading.Event()
    inbox = session.declare_subscriber(key, zenoh.handlers.FifoChannel(64))

    def receive() -> None:
        while not done.is_set():
            sample = inbox.try_recv()
            if sample is None:
                time.sleep(0.0005)
                continue
            frame = FRAME.decode(sample.payload.to_bytes(), key)
            _ = float(frame["depth"][0, 0]) + int(frame["rgb"][0, 0, 0])  # arrays really there
            latencies.append((time.perf_counter() - sent[frame["frame_id"]]) * 1000)

    worker = threading.Thread(target=receive, daemon=True)
    worker.start()
    return latencies, done, worker


def _stamp_send_times(service: SimRobotService, sent: dict[str, float]) -> None:
    """The frame id is known only inside emit_frame: stamp the send time on the id generator."""
    next_id = service.ids.next

    def stamped_id() -> str:
        frame_id = next_id()
        sent[frame_id] = time.perf_counter()
        return frame_id

    service.ids.next = stamped_id  # type: ignore[method-assign]


def _report(args: argparse.Namespace, frame_times: list[float], latencies: list[float]) -> None:
    render_publish = _percentiles(frame_times)
    transport = _percentiles(latencies)
    print(f"render + publish per {args.width} x {args.height} frame: p50 {render_publish['p50']} ms, "
          f"p95 {render_publish['p95']} ms (target p50 <= 250 ms)")
    print(f"publish -> decoded arrays: p50 {transport['p50']} ms, p95 {transport['p95']} ms "
          f"(target p50 <= 10 ms), {len(latencies)}/{args.frames} frames received")
    print(json.dumps({"benchmark": "frames", "width": args.width, "height": args.height, "frames": args.frames,
                      "render_publish_ms": render_publish, "transport_ms": transport,
                      "received": len(latencies)}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    args = parser.parse_args()

    port = free_port()
    router = open_session(SessionConfig(mode="router", connect=[], listen=[f"tcp/127.0.0.1:{port}"]))
    config = SessionConfig(connect=[f"tcp/127.0.0.1:{port}"], namespace="bench")
    subscriber_session = open_session(config)
    sent: dict[str, float] = {}
    latencies, done, worker = _receiver(subscriber_session, config.keys.frame, sent)
    service = SimRobotService(config, CameraConfig(width=args.width, height=args.height), settle_time=1.0)
    service.sim.load(load_scene(SCENES_ROOT / "exp1" / "000.json"))
    service.sim.settle(1.0)
    service.sim.render()  # the first frame compiles shaders: not counted
    time.sleep(0.5)
    _stamp_send_times(service, sent)
    frame_times: list[float] = []
    for _ in range(args.frames):
        service.sim.step(10)  # something moves between frames, as in a run
        t0 = time.perf_counter()
        service.emit_frame()
        frame_times.append((time.perf_counter() - t0) * 1000)
        time.sleep(0.05)
    deadline = time.monotonic() + 5
    while len(latencies) < args.frames and time.monotonic() < deadline:
        time.sleep(0.01)
    done.set()
    worker.join()
    _report(args, frame_times, latencies)
    service.close()
    subscriber_session.close()
    router.close()


if __name__ == "__main__":
    main()
