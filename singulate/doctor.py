"""``singulate doctor``: what this machine needs for the stack, checked before a user meets a
failure deeper in (Python, the packages, a Vulkan device SAPIEN can render with, the shipped
weights and scenes), each with what to do where it falls short."""

from __future__ import annotations

import importlib
import subprocess
import sys
from typing import Callable

PACKAGES = {"numpy": "numpy", "scipy": "scipy", "cv2": "opencv-python", "yaml": "pyyaml", "msgpack": "msgpack",
            "zenoh": "eclipse-zenoh", "rerun": "rerun-sdk", "sapien": "sapien", "ompl": "ompl",
            "pr2_ikfast": "pr2-ikfast", "torch": "torch", "matplotlib": "matplotlib"}
FIX_SETUP = "run `make setup` (or `pip install -e .` in the project's virtual environment)"
# a camera picture in a fresh process: a missing or too old Vulkan driver kills the process
RENDER_PROBE = ("import sapien; s = sapien.Scene(); s.add_ground(0); "
                "c = s.add_camera('probe', 32, 24, 1.0, 0.05, 10.0); s.update_render(); c.take_picture(); "
                "print('rendered')")


def check_python() -> str | None:
    if sys.version_info < (3, 11):
        return f"Python {sys.version.split()[0]}: singulate needs 3.11 or newer"
    return None


def check_packages() -> str | None:
    missing = []
    for module, package in PACKAGES.items():
        try:
            importlib.import_module(module)
        except Exception as exc:   # an import can fail in many ways (a missing library, a bad build)
            missing.append(f"{package} ({type(exc).__name__}: {str(exc).splitlines()[0][:80]})")
    return f"cannot import {', '.join(missing)}: {FIX_SETUP}" if missing else None


def check_rendering() -> str | None:
    try:
        done = subprocess.run([sys.executable, "-c", RENDER_PROBE], capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return "a SAPIEN camera picture took over 2 minutes"
    if "rendered" in done.stdout:
        return None
    said = (done.stderr or done.stdout).strip().splitlines()
    return (f"SAPIEN cannot render ({said[-1][:120] if said else f'exit {done.returncode}'}): it needs a Vulkan "
            "driver with VK_KHR_external_semaphore_fd. Without a GPU that is Mesa's lavapipe >= 24.3: "
            "`bash scripts/ensure_vulkan.sh` installs it on Debian 12 (bookworm-backports) or 13; elsewhere "
            "install mesa-vulkan-drivers and libvulkan1 from your system, or your GPU's Vulkan driver")


def check_weights() -> str | None:
    try:
        from shared.push_cnn.network import DEFAULT_WEIGHTS, load_network

        load_network(DEFAULT_WEIGHTS)
    except Exception as exc:   # whatever stops the default ranker from starting
        return f"the default weights do not load ({exc}): a checkout with weights/ whole, or {FIX_SETUP}"
    return None


def check_scenes() -> str | None:
    from shared.experiments import EXPERIMENTS
    from singulate.bench import experiment_scenes

    try:
        for number in EXPERIMENTS:
            experiment_scenes(number)
    except Exception as exc:
        return f"the shipped scene sets are not whole ({exc})"
    return None


CHECKS: dict[str, Callable[[], str | None]] = {
    "python": check_python, "packages": check_packages, "rendering (Vulkan)": check_rendering,
    "default weights": check_weights, "scene sets": check_scenes,
}


def doctor() -> int:
    """Runs every check, prints one line each; 0 when all pass, else 1."""
    failed = 0
    for name, check in CHECKS.items():
        problem = check()
        failed += problem is not None
        print(f"{'ok  ' if problem is None else 'FAIL'} {name}" + (f": {problem}" if problem else ""), flush=True)
    print("everything singulate needs is here" if not failed else f"{failed} check(s) failed: see above")
    return 0 if not failed else 1
