"""shared/frames.FrameBuffer: the last N items by frame id, and waits for one."""

import threading

import pytest

from shared.frames import FrameBuffer


def test_the_oldest_frame_goes_first_and_a_wait_ends_when_its_frame_comes():
    buffer: FrameBuffer[int] = FrameBuffer(kept=2)
    for k in range(3):
        buffer.put(f"f{k}", k)
    assert buffer.wait("f0", 0.0) is None and buffer.wait("f1", 0.0) == 1 and buffer.wait("f2", 0.0) == 2
    threading.Timer(0.1, lambda: buffer.put("f3", 3)).start()
    assert buffer.wait("f3", 5.0) == 3
    assert buffer.wait("never", 0.05) is None


def test_a_waiter_gives_up_when_its_check_raises():
    buffer: FrameBuffer[int] = FrameBuffer(kept=2)
    calls = []

    def lost() -> None:
        calls.append(1)
        if len(calls) > 2:
            raise RuntimeError("the service went away")

    with pytest.raises(RuntimeError, match="went away"):
        buffer.wait("f0", 10.0, lost)
