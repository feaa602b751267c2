"""simrobot's Rerun logging (issue 19): poses in batches of at most 0.5 s simulated, the table and
camera once per trial with the right pose from the trial's first index, and a short recording of
few chunks once compacted. A stand-in simulation: no physics, no rendering."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sapien

from services.simrobot.sim import Frame
from services.simrobot.viz import BATCH_SIM_S, SimViz
from shared.viz import Viz, trial_time
from singulate.launcher import compact_recording, rerun_executable

rr = pytest.importorskip("rerun")
LINKS = [f"robot/link{k}" for k in range(12)]
BOX = sapien.physx.PhysxCollisionShapeBox([0.05, 0.05, 0.05], sapien.physx.PhysxMaterial(0.5, 0.5, 0.0))


class FakeSim:
    """Bodies that move along x with time: 12 links, a table, one box."""

    def __init__(self) -> None:
        self.time, self.scene_generation = 0.0, 1
        self.scene_doc = {"objects": [{"name": "box", "color": [0.2, 0.4, 0.6]}]}

    def bodies(self) -> list[tuple[str, sapien.Pose, list[Any]]]:
        moving = sapien.Pose([0.1 * self.time, 0.0, 0.7])
        return [(path, moving, [BOX]) for path in LINKS] + [
            ("table", sapien.Pose([0.8, 0.0, 0.0]), [BOX]), ("objects/box", moving, [BOX])]


def _frame() -> Frame:
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 1.4]
    return Frame(rgb=np.zeros((6, 8, 3), np.uint8), depth=np.ones((6, 8), np.float32),
                 labels=np.zeros((6, 8), np.int32), K=np.array([[5.0, 0, 4], [0, 5.0, 3], [0, 0, 1]]),
                 T_base_camera=T, joint_names=[], joint_positions=np.zeros(0), stamp=0.0)


class Recorder(Viz):
    """A Viz whose calls are kept: (entity, times or None, what)."""

    def __init__(self) -> None:
        super().__init__("simrobot")
        self.rec, self.connections, self.calls = object(), 1, []
        self.now = 0.0

    def at(self, context: dict | None, phase: str, within: float = 0.0) -> bool:
        self.now = trial_time(int((context or {}).get("step") or 0), phase, within)
        return True

    def log(self, entity: str, archetype: Any, static: bool = False) -> None:
        self.calls.append((entity, None if static else [self.now], type(archetype).__name__))

    def send_columns(self, entity: str, times: Any, columns: Any) -> None:
        self.calls.append((entity, list(times), "columns"))


def _trial(viz: SimViz, sim: FakeSim, step: int, motion_s: float = 3.0) -> None:
    viz.set_context({"trial_id": "t", "push": 0, "step": step})
    viz.log_frame(_frame())
    viz.set_context({"trial_id": "t", "push": 1, "step": step + 1})
    viz.begin_motion()
    for _ in range(int(motion_s / 0.05)):
        sim.time += 0.05
        viz.log_motion()
    viz.end_motion()
    viz.log_frame(_frame())


def test_poses_go_in_batches_of_at_most_half_a_simulated_second():
    sim, rec = FakeSim(), Recorder()
    viz = SimViz(sim, rec)
    _trial(viz, sim, 0, motion_s=3.0)
    link = [times for entity, times, kind in rec.calls if entity == "world/robot/link0" and kind == "columns"]
    motion = [t for t in link if t[0] >= trial_time(1, "execute") and t[-1] < trial_time(1, "perceive")]
    assert 6 <= len(motion) <= 8, motion          # 3 s simulated: 6 or 7 batches, not 60 rows of their own
    assert all(t[-1] - t[0] <= BATCH_SIM_S + 1e-9 for t in motion)
    assert sum(len(t) for t in motion) >= 60       # every sample is in some batch
    assert not any(entity == "world/table" and kind == "columns" for entity, _, kind in rec.calls)  # it never moves


def test_table_and_camera_are_logged_once_per_trial_from_its_first_index():
    sim, rec = FakeSim(), Recorder()
    viz = SimViz(sim, rec)
    _trial(viz, sim, 0)
    sim.scene_generation += 1                      # the next trial: a new scene
    _trial(viz, sim, 1000)
    table = [times[0] for entity, times, kind in rec.calls if entity == "world/table" and kind == "Transform3D"]
    starts = [trial_time(0, "execute"), trial_time(1000, "execute")]
    assert len(table) == 2 and all(0 < t - s < 0.1 for t, s in zip(table, starts)), table
    clears = [times[0] for entity, times, kind in rec.calls if entity == "world/objects" and kind == "Clear"]
    assert clears == starts and all(t > c for t, c in zip(table, clears))   # the pose after the clear, never at it
    pinholes = [entity for entity, _, kind in rec.calls if kind == "Pinhole"]
    assert len(pinholes) == 2                      # once per trial, not per frame (4 frames)
    images = [times[0] for entity, times, kind in rec.calls if entity == "world/camera/rgb"]
    assert images == [trial_time(s, "perceive") for s in (0, 1, 1000, 1001)]


def _chunks(path: Path) -> int:
    done = subprocess.run([rerun_executable(), "rrd", "stats", str(path)], capture_output=True, text=True,
                          timeout=120)
    return int(re.sub(r"\D", "", re.search(r"num_chunks = (\d[\d \u2009\u202f\u00a0]*)", done.stdout + done.stderr)
                      .group(1)))


def test_a_short_recording_has_few_chunks_once_compacted(tmp_path):
    sim = FakeSim()
    viz = Viz("simrobot")
    viz.rec = rr.RecordingStream("singulate-test", recording_id="short")
    viz.rec.set_log_time_enabled(False)
    viz.rec.set_log_tick_enabled(False)
    path = tmp_path / "short.rrd"
    viz.rec.save(str(path))
    viz.connections = 1
    _trial(SimViz(sim, viz), sim, 0, motion_s=8.0)   # one push of 8 s simulated, 14 bodies
    viz.rec.flush(timeout_sec=10)
    viz.rec.disconnect()
    sent = _chunks(path)
    assert compact_recording(path)
    compacted = _chunks(path)
    assert compacted <= 100 and compacted < sent, (sent, compacted)
