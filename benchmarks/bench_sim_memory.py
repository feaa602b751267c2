"""simrobot's memory over many scenes of new shapes: does it grow with every mesh it has loaded?

    python benchmarks/bench_sim_memory.py [--scenes scenes/DIR] [--count 300] [--mesh-cache N]

One Simulation (robot, camera, rendering: simrobot's) loads each scene of the set in turn and
renders one frame, as a trial's reset does. Procedural shapes (``--family convex``) bring new
meshes with every scene, and SAPIEN keeps every mesh file it has loaded (render models and
cooked PhysX convex meshes) until its caches are cleared. ``--mesh-cache N`` sets the number of
distinct meshes after which the simulation clears them (``MESH_CACHE_LIMIT``; 0: never).
Prints resident memory every 25 loads, then one JSON line: the slope (MB per 100 loads) fitted
after the first 50, and the mean load-and-render time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.simrobot import sim as simulation  # noqa: E402
from shared.memory import resident_mb  # noqa: E402
from shared.scene import load_scene  # noqa: E402

WARMUP = 50


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", type=Path, required=True, help="a folder of scene files (e.g. scenes generate "
                        "--family convex --objects 5 --count 300 --out /tmp/s)")
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument("--mesh-cache", type=int, default=None, help="meshes kept before the caches are cleared "
                        f"(default the simulation's, {simulation.MESH_CACHE_LIMIT}; 0: never cleared)")
    args = parser.parse_args()
    if args.mesh_cache is not None:
        simulation.MESH_CACHE_LIMIT = args.mesh_cache
    paths = sorted(args.scenes.glob("*.json"))[:args.count]
    sim = simulation.Simulation()
    samples, spent = [], 0.0
    for i, path in enumerate(paths, 1):
        began = time.perf_counter()
        sim.load(load_scene(path))
        sim.render()
        spent += time.perf_counter() - began
        mb = resident_mb()
        if mb is None:
            raise RuntimeError("no VmRSS in /proc/self/status")
        samples.append((i, mb))
        if i % 25 == 0:
            print(f"{i} loads: {samples[-1][1]:.1f} MB", flush=True)
    warm = np.array([s for s in samples if s[0] > WARMUP] or samples, dtype=float)
    slope = float(np.polyfit(warm[:, 0], warm[:, 1], 1)[0]) * 100 if len(warm) > 2 else None
    print(json.dumps({"benchmark": "sim_memory", "loads": len(paths), "mesh_cache_limit": simulation.MESH_CACHE_LIMIT,
                      "first_mb": round(samples[0][1], 1), "last_mb": round(samples[-1][1], 1),
                      "mb_per_100_loads": None if slope is None else round(slope, 2),
                      "load_and_render_s": round(spent / max(len(paths), 1), 3)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
