"""The paper's four experiments as a registry: the one place their recipe lives (ManiSkill-style:
a name, its parameters and a docstring that says what it tests). The command line's
``--experiment``, ``scenes generate --experiment`` and ``bench`` read it; the shipped scene sets
``scenes/expN/`` were generated from it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Experiment:
    number: int
    objects: int          # per scene
    family: str           # object family (services/simrobot/scenegen.py): never the training one
    seed: int             # of ``scenes generate``
    scenes: int           # in the shipped set
    paper: str            # what the paper's PR2 reached with the Push-CNN (Table 1), for comparison
    about: str

    @property
    def name(self) -> str:
        return f"exp{self.number}"


EXPERIMENTS: dict[int, Experiment] = {e.number: e for e in (
    Experiment(1, 4, "test", 1, 25, "68 %", "four novel objects; the paper's baseline reached 56 %"),
    Experiment(2, 6, "test", 2, 10, "70 %", "six novel objects; the paper's baseline reached 40 %"),
    Experiment(3, 6, "test-sponges", 3, 20, "50 %", "six identical sponges: one colour, segments run together"),
    Experiment(4, 8, "test", 4, 10, "40 %", "eight novel objects, the densest pile"),
)}


def experiment(number: int) -> Experiment:
    if number not in EXPERIMENTS:
        raise ValueError(f"no experiment {number}: choose one of {sorted(EXPERIMENTS)}")
    return EXPERIMENTS[number]
