"""Planned pushes executed with physics on 24 single-object scenes of seeded random poses: every
case counts (one with no plan counts as a push without effect)."""

import numpy as np
import pytest

from services.simrobot.scenegen import single_object_scene
from services.simrobot.sim import Simulation
from singulate.push_check import push_once

SEEDS = range(24)


@pytest.fixture(scope="module")
def outcomes():
    sim = Simulation()
    out = {}
    for seed in SEEDS:
        sim.load(single_object_scene(f"single/{seed:03d}", seed))
        sim.settle(2.0)
        out[seed] = push_once(sim)
    return out


def test_most_planned_pushes_move_their_object_along_the_push(outcomes):
    effective = [seed for seed, o in outcomes.items() if o.effective]
    report = {seed: (o.planned, o.failed, round(o.distance * 100, 1), round(o.angle)) for seed, o in outcomes.items()}
    assert len(effective) >= 0.8 * len(outcomes), report
    assert np.mean([o.planned for o in outcomes.values()]) >= 0.9, report


def test_the_arm_never_touches_the_table_nor_leaves_its_limits(outcomes):
    planned = [o for o in outcomes.values() if o.planned]
    assert all(o.executed for o in planned), {s: o.failed for s, o in outcomes.items() if o.failed}
    assert all(o.table_contacts == [] for o in planned), {s: o.table_contacts for s, o in outcomes.items()}
    assert all(o.within_limits for o in planned)

