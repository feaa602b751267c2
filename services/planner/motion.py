"""Joint-space motion with OMPL's LBKPIECE1, and timing of joint paths within velocity limits."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

ou.setLogLevel(ou.LOG_WARN)


def _seed_ompl(value: int) -> None:
    """Reseed OMPL's generator of RNG seeds, so that the planner and sampler made next draw the
    same numbers for the same value. OMPL logs an error whenever that happens after its first
    draw ("will not lead to deterministic sampling"); it does reseed, and each plan makes its own
    planner and samplers after this call, so the message is muted here."""
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(value) % (2**31 - 1) + 1)  # OMPL takes 0 to mean "pick one"
    finally:
        ou.setLogLevel(ou.LOG_WARN)


def plan_joint_path(start: np.ndarray, goal: np.ndarray, valid: Callable[[np.ndarray], bool],
                    lower: np.ndarray, upper: np.ndarray, checks: int, resolution: float,
                    seed: int, stop: Callable[[], bool] = lambda: False) -> tuple[np.ndarray | None, str]:
    """A collision-free (n, 7) path from ``start`` to ``goal`` within [lower, upper], or (None, why).

    ``valid`` is called on states along every motion, ``resolution`` (a fraction of the space's
    extent) apart. The work is counted: LBKPIECE1 may check ``checks`` states and the shortcut
    simplification a quarter as many more; ``seed`` fixes OMPL's random draws, so the same call
    gives the same path whatever the load. ``stop`` ends it early (the safety clock).
    """
    n = len(start)
    counted = [0]

    def counting(s) -> bool:
        counted[0] += 1
        return valid(np.array([s[i] for i in range(n)]))

    _seed_ompl(seed)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(counting)
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(resolution)
    a, b = space.allocState(), space.allocState()
    for i in range(n):
        a[i], b[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(a, b)
    setup.setPlanner(og.LBKPIECE1(info))
    setup.solve(ob.PlannerTerminationCondition(lambda: counted[0] >= checks or stop()))
    if not setup.haveExactSolutionPath():
        return None, f"LBKPIECE1 found no path within {counted[0]} state checks"
    spent = counted[0]
    setup.simplifySolution(ob.PlannerTerminationCondition(lambda: counted[0] - spent >= checks // 4 or stop()))
    path = setup.getSolutionPath()
    states = np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
    return states, ""


def straight_path_free(a: np.ndarray, b: np.ndarray, valid: Callable[[np.ndarray], bool], step: float) -> bool:
    """Every configuration on the straight joint-space line a -> b, ``step`` (Euclidean, rad) apart, is valid."""
    count = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
    return all(valid(a + (b - a) * k / count) for k in range(1, count + 1))


def time_path(path: np.ndarray, speeds: np.ndarray, min_dt: float,
              segment_times: np.ndarray | None = None) -> np.ndarray:
    """Times (s from 0) for the points of ``path`` so that no joint exceeds ``speeds`` (rad/s);
    ``segment_times`` (optional, per segment) are lower bounds, e.g. a Cartesian speed."""
    if len(path) < 2:
        return np.zeros(len(path))
    needed = (np.abs(np.diff(path, axis=0)) / speeds).max(axis=1)
    dt = np.maximum(needed, min_dt)
    if segment_times is not None:
        dt = np.maximum(dt, segment_times)
    return np.concatenate([[0.0], np.cumsum(dt)])
