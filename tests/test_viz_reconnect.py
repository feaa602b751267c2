"""A service's Rerun logging outlives its sink: after the sink is restarted, the service connects
again and what it logs lands in the new sink's recording."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from shared import viz
from singulate.launcher import free_port, port_open, sink_command

rr = pytest.importorskip("rerun")


def _sink(port: int, path: Path) -> subprocess.Popen:
    sink = subprocess.Popen(sink_command(port, path), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while not port_open(port):
        assert time.monotonic() < deadline and sink.poll() is None, "the sink did not start"
        time.sleep(0.1)
    return sink


def _stop(sink: subprocess.Popen) -> None:
    sink.terminate()
    sink.wait(timeout=20)


def _log_images(v: viz.Viz, start: int, n: int) -> None:
    rng = np.random.default_rng(start)
    for i in range(start, start + n):
        v.at({"step": i}, "perceive")
        v.log("image", rr.Image(rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)))
        time.sleep(0.02)


def test_a_restarted_sink_gets_the_logging_again(tmp_path, monkeypatch):
    port = free_port()
    monkeypatch.setenv("SINGULATE_RERUN_URL", f"rerun+http://127.0.0.1:{port}/proxy")
    monkeypatch.setattr(viz, "CHECK_S", 0.2)
    first, second = tmp_path / "first.rrd", tmp_path / "second.rrd"
    sink = _sink(port, first)
    sent: list[int] = []
    v = viz.Viz("probe", on_connect=lambda rec: sent.append(1))
    try:
        assert v.enabled and v.connections == 1 and sent == [1]
        _log_images(v, 0, 10)
        v.rec.flush(timeout_sec=5)
        _stop(sink)
        _log_images(v, 10, 20)                  # into the void: the watcher finds the loss
        sink = _sink(port, second)
        deadline = time.monotonic() + 20
        while v.connections < 2:
            assert time.monotonic() < deadline, "never connected to the restarted sink"
            _log_images(v, 30, 1)
        assert sent == [1, 1], "on_connect runs again for the new sink"
        _log_images(v, 100, 20)
        v.rec.flush(timeout_sec=5)
    finally:
        v.close()
        _stop(sink)
    assert first.stat().st_size > 10 * 64 * 64
    assert second.stat().st_size > 20 * 64 * 64, "the new sink's recording holds what was logged after"


def test_no_url_no_logging(monkeypatch):
    monkeypatch.delenv("SINGULATE_RERUN_URL", raising=False)
    v = viz.Viz("probe")
    assert not v.enabled and v.connections == 0
    v.log("x", None)   # a no-op, never an error
