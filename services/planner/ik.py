"""Inverse kinematics of the PR2 arms with ``pr2-ikfast`` (analytic; the upper-arm roll is free).

Solutions are filtered by the joint limits of ``shared.robot.pr2`` (ikfast returns some outside
them) and continuous joints are unwrapped to lie nearest a reference configuration.
"""

from __future__ import annotations

import math

import numpy as np
import pr2_ikfast

from shared.robot import pr2


def limits(arm: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower, upper, continuous mask) of the arm's 7 joints."""
    lims = [pr2.JOINT_LIMITS[n] for n in pr2.arm_joints(arm)]
    return (np.array([lim.lower for lim in lims]), np.array([lim.upper for lim in lims]),
            np.array([lim.continuous for lim in lims]))


def velocities(arm: str) -> np.ndarray:
    return np.array([pr2.JOINT_LIMITS[n].velocity for n in pr2.arm_joints(arm)])


FREE_JOINT = 2  # upper_arm_roll: the free parameter of the ikfast solver


def unwrap(q: np.ndarray, reference: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """``q`` with its continuous joints moved by whole turns to within pi of ``reference``."""
    q = np.array(q, dtype=np.float64)
    d = q[..., continuous] - reference[continuous]
    q[..., continuous] = reference[continuous] + (d + math.pi) % (2 * math.pi) - math.pi
    return q


def solve(arm: str, T_tool: np.ndarray, torso: float, free: float, reference: np.ndarray) -> np.ndarray:
    """(k, 7) solutions within the joint limits for tool pose ``T_tool`` (base_footprint) at one
    value of the upper-arm roll, continuous joints unwrapped near ``reference``."""
    fn = pr2_ikfast.solve_right_ik if arm == "right" else pr2_ikfast.solve_left_ik
    # the solver works in torso-less base_link coordinates: base_footprint z minus 0.051
    trans = [float(T_tool[0, 3]), float(T_tool[1, 3]), float(T_tool[2, 3]) - pr2.BASE_LINK_Z]
    found = fn(trans, T_tool[:3, :3].tolist(), [float(torso), float(free)])
    if not found:
        return np.zeros((0, 7))
    q = unwrap(np.array([s[1:] for s in found], dtype=np.float64), reference, limits(arm)[2])
    lower, upper, continuous = limits(arm)
    ok = ((q >= lower - 1e-9) | continuous) & ((q <= upper + 1e-9) | continuous)
    return q[ok.all(axis=1)]


def sample(arm: str, T_tool: np.ndarray, torso: float, reference: np.ndarray, n_free: int,
           phase: float = 0.5) -> np.ndarray:
    """Solutions over ``n_free`` evenly spread upper-arm roll values, the grid shifted by
    ``phase`` (in [0, 1) of a step: the caller's seeded draw)."""
    lower, upper, _ = limits(arm)
    step = (upper[FREE_JOINT] - lower[FREE_JOINT]) / n_free
    values = lower[FREE_JOINT] + step * (np.arange(n_free) + phase)
    found = [solve(arm, T_tool, torso, float(v), reference) for v in values]
    return np.concatenate(found) if found else np.zeros((0, 7))


NUDGES = (0.0, 0.02, -0.02, 0.05, -0.05, 0.1, -0.1, 0.2, -0.2, 0.35, -0.35)


def nearest(arm: str, T_tool: np.ndarray, torso: float, previous: np.ndarray) -> np.ndarray | None:
    """The solution closest to ``previous`` (max joint change) over upper-arm roll values near
    its previous value; None if there is none."""
    lower, upper, _ = limits(arm)
    best, best_jump = None, math.inf
    for nudge in NUDGES:
        free = float(np.clip(previous[FREE_JOINT] + nudge, lower[FREE_JOINT], upper[FREE_JOINT]))
        q = solve(arm, T_tool, torso, free, previous)
        if len(q):
            jumps = np.abs(q - previous).max(axis=1)
            k = int(np.argmin(jumps))
            if jumps[k] < best_jump:
                best, best_jump = q[k], float(jumps[k])
        if best_jump < 0.05:  # no nearer one is worth the solves
            break
    return best
