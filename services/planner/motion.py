"""Joint-space motion with OMPL's LBKPIECE1, and timing of joint paths within velocity limits."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

ou.setLogLevel(ou.LOG_WARN)
_seeded = False


def seed(value: int) -> None:
    """OMPL's random seed; it can be set once per process, before the first plan."""
    global _seeded
    if not _seeded:
        ou.RNG.setSeed(int(value) + 1)  # OMPL takes 0 to mean "pick one"
        _seeded = True


def plan_joint_path(start: np.ndarray, goal: np.ndarray, valid: Callable[[np.ndarray], bool],
                    lower: np.ndarray, upper: np.ndarray, time_limit: float,
                    resolution: float) -> tuple[np.ndarray | None, str]:
    """A collision-free (n, 7) path from ``start`` to ``goal`` within [lower, upper], or (None, why).

    ``valid`` is called on states along every motion, ``resolution`` (a fraction of the space's
    extent) apart; the path is shortcut-simplified within the same time budget.
    """
    n = len(start)
    if time_limit <= 0:
        return None, "no planning time left"
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(lambda s: valid(np.array([s[i] for i in range(n)])))
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(resolution)
    a, b = space.allocState(), space.allocState()
    for i in range(n):
        a[i], b[i] = float(start[i]), float(goal[i])
    setup.setStartAndGoalStates(a, b)
    setup.setPlanner(og.LBKPIECE1(info))
    status = setup.solve(time_limit)
    if not setup.haveExactSolutionPath():
        return None, f"LBKPIECE1: {status} in {time_limit:.2f} s"
    setup.simplifySolution(max(0.05, 0.3 * time_limit))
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
