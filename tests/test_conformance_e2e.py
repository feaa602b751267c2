"""``singulate conformance`` for every role: the stack's own services pass every check (motions
included), the motions are skipped without --allow-motion, and each check fails on a deliberately
wrong implementation (tests/conformance_fakes.py) where that one is wrong."""

import subprocess
import sys
import time
from pathlib import Path

import conformance_fakes as fakes
import numpy as np
import pytest

from shared.keys import Keys
from shared.messages import FRAME
from shared.robot import pr2
from singulate.conformance import ROLES, Check, check_role, report
from singulate.conformance.common import LIMITS, Tap
from singulate.conformance.motion import MOTION_CHECKS
from singulate.conformance.orchestrator import TRIAL_CHECKS

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parent.parent
SINGULATE = str(ROOT / ".venv" / "bin" / "singulate")


def outcome(checks: list[Check], start: str) -> Check:
    """The one check whose name starts with ``start``."""
    found = [c for c in checks if c.name.startswith(start)]
    assert len(found) == 1, (start, [c.name for c in checks])
    return found[0]


def failed(checks: list[Check], start: str, *details: str) -> bool:
    """Whether that check failed, saying each of ``details`` in its detail."""
    found = outcome(checks, start)
    return not found.ok and all(d in found.detail for d in details)


@pytest.fixture()
def fake(stack, monkeypatch):
    """Builds fakes on the stack's router (closed afterwards); the checks wait less for them."""
    monkeypatch.setattr(LIMITS, "answer_s", 3.0)
    monkeypatch.setattr(LIMITS, "report_s", 1.0)
    made = []

    def make(build):
        made.append(build(stack.session_config))
        time.sleep(0.5)   # its declarations reach the router
        return made[-1]

    yield make
    for f in made:
        f.close()


# ---------------------------------------------------------------- the stack's own services


@pytest.mark.parametrize("role", ROLES)
def test_the_stack_passes_every_check_of_its_role(session, keys, role):
    checks = check_role(role, session, keys, allow_motion=True)
    assert all(c.ok for c in checks), report(checks)
    assert not any(c.skipped for c in checks), report(checks)


def test_without_allow_motion_the_motions_are_skipped_and_the_arms_stay_home(session, keys):
    with Tap(session, keys.frame, FRAME) as frames:
        checks = check_role("simrobot", session, keys) + check_role("orchestrator", session, keys)
        frames.wait(lambda frame: False, timeout=1.0)   # takes in what was published
    assert all(c.ok for c in checks), report(checks)
    assert [c.name for c in checks if c.skipped] == [*MOTION_CHECKS, *TRIAL_CHECKS]
    assert len(frames.seen) == 4   # the reset's and three captures': no execution, no trial
    for frame in frames.seen:
        joints = dict(zip(frame["joint_names"], frame["joint_positions"]))
        for arm in pr2.ARMS:
            q = np.array([joints[n] for n in pr2.arm_joints(arm)])
            assert np.abs(q - pr2.home_pose(arm)).max() < 0.01


def test_the_command_passes_the_stack_and_fails_where_nothing_serves(stack):
    endpoint = stack.session_config.connect[0]
    for namespace, code in (("test", 0), ("nobody", 1)):
        done = subprocess.run([SINGULATE, "conformance", "--role", "planner", "--connect", endpoint,
                               "--namespace", namespace], capture_output=True, text=True, timeout=120)
        assert done.returncode == code, done.stdout + done.stderr
        assert "checks passed" in done.stdout


def test_the_outside_ranker_example_passes_the_ranker_checks(stack, session):
    """examples/outside_ranker.py, written from the protocol page alone, on a namespace of its own."""
    example = subprocess.Popen([sys.executable, str(ROOT / "examples" / "outside_ranker.py"), "--connect",
                                stack.session_config.connect[0], "--namespace", "outside-example"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert "ranking on" in example.stdout.readline()
        time.sleep(0.5)   # its token reaches the router
        checks = check_role("ranker", session, Keys("outside-example"))
        assert all(c.ok for c in checks), report(checks)
    finally:
        example.terminate()
        example.wait(timeout=10)


# ---------------------------------------------------------------- wrong implementations


def test_the_ranker_checks_fail_on_scores_outside_0_1_and_a_wrong_message_answered(session, fake):
    checks = check_role("ranker", session, fake(fakes.ranker).keys)
    assert outcome(checks, "liveliness").ok
    assert failed(checks, "a valid request gets one score", "scores must lie in [0, 1]")
    assert failed(checks, "a message of another schema", "ok reply")
    assert failed(checks, "it still ranks")


def test_the_perception_checks_fail_on_proposals_naming_another_frame(session, fake):
    checks = check_role("perception", session, fake(fakes.perception).keys)
    assert outcome(checks, "liveliness").ok
    assert failed(checks, "a frame on", "no singulate/proposals for frame")
    assert failed(checks, "its table is the frame's table")
    assert failed(checks, "a message of another schema")   # it reports no error
    assert failed(checks, "it still answers frames")


def test_the_planner_checks_fail_on_a_trajectory_out_of_the_joint_limits(session, fake):
    checks = check_role("planner", session, fake(fakes.planner).keys)
    assert outcome(checks, "a plan request on a frame it received").ok
    assert failed(checks, "its trajectory", "l_elbow_flex_joint reaches", "outside its limits", "velocity limit")
    assert failed(checks, "no positive score", "was planned")
    assert failed(checks, "a request naming a frame it never received")


def test_the_simrobot_checks_fail_on_no_token_no_frame_and_a_bad_scene_accepted(session, fake):
    checks = check_role("simrobot", session, fake(fakes.simrobot).keys)
    assert failed(checks, "liveliness")
    assert failed(checks, "a reset to a one-box scene", "names no frame")
    assert failed(checks, "a reset to a scene that fails validation", "ok reply")
    assert outcome(checks, "ground truth").skipped   # nothing serves it: as for a real robot
    assert failed(checks, "a message of another schema on fake-simrobot/robot/execute")


def test_the_orchestrator_checks_fail_on_a_record_over_its_budget(session, fake, capsys):
    checks = check_role("orchestrator", session, fake(fakes.orchestrator).keys, allow_motion=True)
    assert "WARNING" in capsys.readouterr().err
    assert outcome(checks, "liveliness token").ok
    assert failed(checks, TRIAL_CHECKS[0], "pushes 3 with a budget of 1", "'done'")
    assert failed(checks, TRIAL_CHECKS[1])   # "ended" without "reset" first
    assert failed(checks, "a trial request whose scene fails validation")
