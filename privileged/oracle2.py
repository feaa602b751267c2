"""The look-ahead oracle ranker (privileged: ground truth), for measurement only.

    python -m privileged.oracle2 [--workers N] [--k K] [zenoh session flags]

It serves ``NS/ranker/rank`` like any ranker and, like the one-push oracle (privileged/oracle.py),
pushes every proposal in physics copies of the frame's exact state (``NS/groundtruth/state``).
Then it looks one push further for the ``k`` proposals the one-push oracle likes best: the state
each leads to is rendered by simrobot's simulation with the arms at home and seen by perception
with the stack's own settings (``NS/config/perception``) and seed, as the trial's next frame would
be, and every proposal of it is pushed in turn (privileged/lookahead.py). Every outcome is
valued by how far it takes the pile toward singulated (``path_value``: 1.0 all singulated, above
0.5 by the objects singulated and the clearance opened over the objects left, 0.5 nothing changed,
below it harm or a push no gripper could make). A proposal scores the best of its one push and,
its gain over 0.5 times ``discount``, of the best two-push path through it; the others keep their
one-push values. So it stops only where every push would do harm, as the one-push oracle does.
A frame whose physics simrobot cannot give gets scores of 0, said on ``NS/errors/ranker``.
``--ranker oracle2`` starts it in a stack; ``k`` is chosen so that a frame of an 8-object pile
takes well under a minute on two workers (docs/results/lookahead.md).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from privileged.counterfactual import Proposal
from privileged.lookahead import Lookahead, LookaheadSettings, Sight
from privileged.oracle import GroundTruthRanker
from services.perception.config import PerceptionConfig
from shared.client import settings_in_use
from shared.runner import ServiceEntry, run_service
from shared.service import Body
from shared.session import SessionConfig
from shared.settings import settings_from_mapping

IMPLEMENTATION = "oracle2-privileged-ground-truth"   # singulate.bench.implementation_of("oracle2")
K_ENV = "SINGULATE_LOOKAHEAD_K"
DISCOUNT_ENV = "SINGULATE_LOOKAHEAD_DISCOUNT"


class LookaheadRanker(GroundTruthRanker):
    def __init__(self, config: SessionConfig, workers: int | None = None,
                 settings: LookaheadSettings | None = None):
        super().__init__(config, IMPLEMENTATION, workers)
        self.settings = settings or LookaheadSettings()
        self.lookahead: Lookahead | None = None   # built at the first frame: it needs perception's settings

    def perception_settings(self, key: str) -> PerceptionConfig:
        found = settings_in_use(self.session, self.keys, ["perception"]).get("perception", {})
        try:
            return settings_from_mapping(PerceptionConfig, found["settings"], "perception")
        except (KeyError, ValueError, TypeError) as exc:
            self.report_error(key, "singulate/service_config", f"perception's settings ({found.get('error') or exc}): "
                                                               "the look-ahead sees with perception's defaults")
            return PerceptionConfig()

    def score(self, body: Body, state: Body, proposals: list[Proposal], aims: list[int | None]) -> np.ndarray:
        if self.lookahead is None:
            perception = self.perception_settings(self.keys.rank)
            self.lookahead = Lookahead(self.pool, Sight(perception), self.settings)
            self.log.info("looking %d proposals ahead, perception's push lengths %s", self.settings.k,
                          list(perception.lengths))
        trial = body["trial"]
        looked = self.lookahead.rank(state["scene"], state["physx"].tobytes(), proposals, aims, trial)
        self.log.info("trial %s push %d: %d proposals, best one-push %.2f, best after looking %.2f (%d looked at, "
                      "%d follow-ups); %.1f s", trial["trial_id"], trial["push"], len(proposals),
                      looked.one_push.max(initial=0.0), looked.scores.max(initial=0.0), len(looked.follow_ups),
                      sum(looked.follow_ups.values()), looked.seconds)
        return looked.scores


@dataclass(frozen=True)
class Oracle2Settings:
    workers: int = 0                      # counterfactual processes (0: the CPU count)
    k: int = LookaheadSettings.k          # proposals looked past
    discount: float = LookaheadSettings.discount

    def __post_init__(self) -> None:
        if self.workers < 0 or self.k < 1 or not 0.0 < self.discount <= 1.0:
            raise ValueError("oracle2 settings out of range: workers >= 0, k >= 1, 0 < discount <= 1")


def _flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=int, help="counterfactual processes (default: CPU count)")
    parser.add_argument("--k", type=int, help=f"proposals looked past (default {LookaheadSettings.k}; "
                                              f"environment {K_ENV})")


def _build(config: SessionConfig, settings: Oracle2Settings) -> LookaheadRanker:
    return LookaheadRanker(config, settings.workers or None, LookaheadSettings(settings.k, settings.discount))


ENTRY = ServiceEntry("ranker", Oracle2Settings, _build, description=__doc__, flags=_flags,
                     env={"k": K_ENV, "discount": DISCOUNT_ENV})


def main(argv: list[str] | None = None) -> int:
    return run_service(ENTRY, argv)


if __name__ == "__main__":
    sys.exit(main())
