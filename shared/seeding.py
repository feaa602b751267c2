"""The one seeding rule of a run (docs/protocol.md, "Seeds"): every random choice draws from a
hash of the run's ``--seed``, the trial id, the push and, where it applies, an index, so that the
same command gives the same trial whatever the load, the lanes or what ran before."""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np


def stable_hash(*parts: object) -> int:
    """A 63-bit hash of the parts' text, the same in every process (Python's hash() is not)."""
    digest = hashlib.blake2b("\x1f".join(str(p) for p in parts).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def request_seed(config_seed: int, context: dict[str, Any] | None, content: bytes | None = None,
                 *salt: object) -> int:
    """The seed of one request: the service's own ``seed`` setting, the run's seed and the frame's
    place in the run (``context``: trial id and push), then ``salt`` (which choice it is); for a
    frame without a context, a hash of its ``content`` instead of the context."""
    if context and "trial_id" in context:
        return stable_hash(config_seed, context.get("seed", 0), context["trial_id"], context.get("push", 0), *salt)
    return stable_hash(config_seed, hashlib.blake2b(content or b"", digest_size=16).hexdigest(), *salt)


def frame_seed(config_seed: int, context: dict[str, Any] | None, depth: np.ndarray, joints: dict[str, float],
               *salt: object) -> int:
    """The seed of a request on a frame: from its context, else from its depth and joint state
    (never from the frame id, whose instance part is random)."""
    if context and "trial_id" in context:
        return request_seed(config_seed, context, None, *salt)
    content = np.ascontiguousarray(depth).tobytes() + repr(sorted(joints.items())).encode()
    return request_seed(config_seed, None, content, *salt)


def scene_seed(run_seed: int, trial_id: str) -> int:
    """The seed of a start scene's perturbation (``perturb_scene``)."""
    return stable_hash(run_seed, trial_id, "scene")
