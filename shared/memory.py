"""The C allocator's settings for a process that handles frame-sized buffers."""

from __future__ import annotations

import ctypes
import ctypes.util

M_MMAP_THRESHOLD = -3   # glibc's mallopt parameter


def pin_mmap_threshold(nbytes: int = 1 << 20) -> bool:
    """Serve every allocation of ``nbytes`` or more with its own mapping, given back when freed.

    glibc raises its threshold once the first frame-sized buffer is freed, and from then on such
    buffers come from a heap that fragments: the orchestrator grew in 5 MB steps over 50 trials.
    The price is fresh pages for each such buffer, a few ms per frame, which the services that
    only read frames (perception, planner) do not pay; the orchestrator and simrobot (which
    renders three 8.3 MB pictures a frame) pin it. False where the C library is not glibc."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(M_MMAP_THRESHOLD, nbytes))
    except (OSError, AttributeError):
        return False


def available_bytes() -> int | None:
    """Memory the system could give now without swapping (MemAvailable), None where unknown (Linux /proc)."""
    try:
        with open("/proc/meminfo") as fh:
            return next((int(line.split()[1]) * 1024 for line in fh if line.startswith("MemAvailable:")), None)
    except OSError:
        return None


def resident_mb(pid: int | str = "self") -> float | None:
    """A process's resident memory (VmRSS) in MB; None once it is gone (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            return next((int(line.split()[1]) / 1024.0 for line in fh if line.startswith("VmRSS:")), None)
    except OSError:
        return None
