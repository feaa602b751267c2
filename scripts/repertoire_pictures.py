"""Pictures of the planner's push repertoire, taken in SAPIEN: for a few stances, a single-object
scene, the plan of one push held in that stance, and the arm stopped at the pre-push pose (the
end of the reach) and at the end of the push, seen from beside the table.

    python scripts/repertoire_pictures.py [--out docs/images]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import sapien
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.planner.config import PlannerConfig  # noqa: E402
from services.planner.core import plan_proposal  # noqa: E402
from services.simrobot.sim import Simulation  # noqa: E402
from singulate.push_check import observe  # noqa: E402

SCENE = {
    "format": "singulate.scene", "version": "1.0", "name": "repertoire", "object_family": "test",
    "table": {"size": [0.8, 1.2], "height": 0.72, "thickness": 0.04,
              "pose": {"position": [0.56, 0.0, 0.0], "quaternion": [1, 0, 0, 0]}, "color": [0.62, 0.47, 0.32]},
    "objects": [{"name": "box", "shape": "box", "size": [0.08, 0.12, 0.07], "mass": 0.3, "color": [0.2, 0.4, 0.8],
                 "pose": {"position": [0.52, 0.18, 0.755], "quaternion": [1, 0, 0, 0]}}],
}
STANCES = {"fingers-down": "0,90", "side-sweep": "90,40", "fingertips-lead": "0,26"}


def look_at(eye: np.ndarray, target: np.ndarray) -> sapien.Pose:
    forward = (target - eye) / np.linalg.norm(target - eye)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    R = np.column_stack([forward, left, np.cross(forward, left)])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, eye
    return sapien.Pose(T)


def picture(sim: Simulation, camera) -> Image.Image:
    sim.scene.update_render()
    camera.take_picture()
    rgb = np.clip(camera.get_picture("Color")[..., :3] * 255 + 0.5, 0, 255).astype(np.uint8)
    return Image.fromarray(rgb)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="docs/images")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sim = Simulation()
    camera = sim.scene.add_camera("view", 640, 400, math.radians(45), 0.05, 10.0)
    camera.entity.set_pose(look_at(np.array([0.95, -0.75, 1.25]), np.array([0.45, 0.12, 0.85])))
    start, direction = np.array([0.52, 0.11, 0.755]), np.array([0.0, 1.0, 0.0])  # the box's right side, pushed left
    for name, stance in STANCES.items():
        sim.load(SCENE)
        sim.settle(1.0)
        seen = observe(sim, PlannerConfig())
        plan, refusal = plan_proposal(start, direction, 0.12, seen.world, seen.joints, PlannerConfig(stances=stance), 0)
        if plan is None:
            print(f"{name}: no plan ({refusal})")
            continue
        reach, push = plan.parts[0], plan.parts[1]
        sim.track(plan.joint_names, reach.times, reach.positions)
        frames = [picture(sim, camera)]
        sim.track(plan.joint_names, push.times, push.positions)
        frames.append(picture(sim, camera))
        sheet = Image.new("RGB", (1280, 400))
        for k, image in enumerate(frames):
            sheet.paste(image, (640 * k, 0))
        sheet.save(out / f"repertoire-{name}.png")
        print(f"{name}: {plan.arm} arm, {plan.stance.name}: {out / f'repertoire-{name}.png'}")


if __name__ == "__main__":
    main()
