"""Counterfactual labels of a frame's proposals, spread over worker processes (each keeps a
physics copy per scene). Privileged: reads ground truth."""

from __future__ import annotations

import multiprocessing as mp
import os
from typing import Callable

import numpy as np

from privileged.counterfactual import Counterfactual, Proposal
from services.planner.stances import Stance
from shared.wire import Body

_copies: dict[str, Counterfactual] = {}   # per worker: scene key -> its physics copy


Item = tuple[int, Proposal, int | None, Stance | None]   # index, proposal, its object, stance (None: the first)


def _label_chunk(task: tuple[str, Body, bytes, list[Item], bool]) -> list[tuple[int, Body]]:
    key, scene, physx, items, later = task
    if key not in _copies:
        if len(_copies) >= 4:
            _copies.clear()
        _copies[key] = Counterfactual(scene)
    cf = _copies[key]
    return [(i, cf.label(physx, p, target, stance, later)) for i, p, target, stance in items]


class LabelPool:
    """``workers`` processes (default: the CPU count); labels in the proposals' order."""

    def __init__(self, workers: int | None = None):
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.pool = mp.get_context("spawn").Pool(self.workers) if self.workers > 1 else None

    def label(self, scene_key: str, scene: Body, physx: bytes, proposals: list[Proposal],
              targets: list[int | None], stances: list[Stance | None] | None = None, later: bool = True
              ) -> list[Body]:
        return self.submit(scene_key, scene, physx, proposals, targets, stances, later)()

    def submit(self, scene_key: str, scene: Body, physx: bytes, proposals: list[Proposal],
               targets: list[int | None], stances: list[Stance | None] | None = None, later: bool = True
               ) -> Callable[[], list[Body]]:
        """``label`` started in the workers; the returned call waits for its outcomes. The caller
        goes on meanwhile (the collector runs the trial's next push while a frame is labelled)."""
        items = list(zip(range(len(proposals)), proposals, targets, stances or [None] * len(proposals)))
        chunks = [items[k::self.workers] for k in range(self.workers)]   # interleaved: even work
        tasks = [(scene_key, scene, physx, chunk, later) for chunk in chunks if chunk]
        if self.pool is None:
            done = [_label_chunk(t) for t in tasks]
            return lambda: _in_order(done, len(proposals))
        pending = self.pool.map_async(_label_chunk, tasks)
        return lambda: _in_order(pending.get(), len(proposals))

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()


def _in_order(done: list[list[tuple[int, Body]]], n: int) -> list[Body]:
    out: list[Body] = [{}] * n
    for i, body in (pair for chunk in done for pair in chunk):
        out[i] = body
    return out


def proposals_of(columns: Body) -> list[Proposal]:
    """Proposal objects from protocol columns (``start``, ``direction``, ``length``, ``segment``)."""
    return [Proposal(np.asarray(s, np.float64), np.asarray(d, np.float64), float(n), int(g))
            for s, d, n, g in zip(columns["start"], columns["direction"], columns["length"], columns["segment"])]


def columns_of(proposals: list[Proposal]) -> Body:
    """Protocol columns of Proposal objects (the inverse of ``proposals_of``)."""
    return {"start": np.array([p.start for p in proposals], np.float64).reshape(-1, 3),
            "direction": np.array([p.direction for p in proposals], np.float64).reshape(-1, 3),
            "length": np.array([p.length for p in proposals], np.float64),
            "segment": np.array([p.segment for p in proposals], np.int32)}
