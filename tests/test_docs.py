"""The docs state what the code and files hold: the planner's numbers in docs/protocol.md as
services/planner/config.py has them, the shipped table's pose in docs/scenes.md as the scene files
have it. A changed default fails here until the page says it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.planner.config import PlannerConfig

PAGE = " ".join((Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text().split())
C = PlannerConfig()


def cm(metres: float) -> str:
    return f"{100 * metres:.3g}"


PHRASES = [
    f"(default {C.max_attempts}, the planner's configuration)",
    f"plus a {cm(C.pre_push_gap)} cm gap",
    f"the fingers' lowest point at least {cm(C.finger_height)} cm above the table",
    f"pointing down: exactly {cm(C.finger_height)} cm",
    f"then {cm(C.cloud_margin + 0.002)} cm above that neighbour",   # the gap under the fingers: + 2 mm
    f"if at least {cm(C.min_contact)} cm of what the fingers meet first",
    f"the fingertips stay within {cm(C.max_tip_rise)} cm above the start",
    f"whose gripper keeps {cm(C.cloud_margin)} cm clear of every cloud point",
    f"within {cm(C.corridor_half_width)} cm of the push line (so a gripper",
    f"({C.ik_samples} upper-arm roll values sampled, the {C.ik_candidates} nearest free solutions",
    f"a pose {cm(C.approach_rise)} cm (and at least {cm(C.approach_clearance)} cm above the top",
    f"(IK waypoints {cm(C.waypoint_step)} cm apart, at {cm(C.approach_speed)} cm/s)",
    f"IK waypoints {cm(C.waypoint_step)} cm apart, no joint changing more than {C.max_joint_step:g} rad",
    f"after at least {cm(C.min_push_length)} cm past the start",
    f"(x <= {C.max_end_x:.2f} m, |y| <= {C.max_end_y:.2f} m",
    f"(if at least {cm(C.min_push_length)} cm remain)",
    f"may end after {C.min_push_fraction:g} of its own length",
    f"back {cm(C.back_off)} cm, up by at least {cm(C.retract_lift)} cm and {cm(C.lift_clearance)} cm above",
    f"at most {C.joint_speed_fraction:g} of its velocity limit",
    f"descends at {cm(C.approach_speed)} cm/s and pushes, backs away and rises at {cm(C.push_speed)} cm/s",
    f"at least {C.min_segment_time:g} s apart",
    f"{C.ik_budget} ikfast solves and {C.check_budget} configuration checks per proposal, "
    f"{C.motion_checks} of them for one LBKPIECE1 joint motion, {C.request_checks} per request",
    f"({C.safety_time:g} s a request)",
    f"every {C.cloud_stride}nd pixel, within {C.max_obstacle_range:g} m of the base and more than "
    f"{cm(C.min_obstacle_height)} cm above the table",
    f"less those within {cm(C.robot_margin)} cm of the arms' links) with {cm(C.cloud_margin)} cm to spare",
    f"(grown by {cm(C.hull_margin)} cm, and run back to x = {C.table_back_to_x:g}",
    f"with {cm(C.table_margin)} cm to spare; and the arm against the body and the other arm with "
    f"{cm(C.body_margin)} cm to spare",
]


@pytest.mark.parametrize("phrase", PHRASES)
def test_the_planner_section_states_the_configured_value(phrase):
    assert phrase in PAGE


def test_the_shipped_scenes_table_stands_where_docs_scenes_md_says():
    root = Path(__file__).resolve().parent.parent
    stated = " ".join((root / "docs" / "scenes.md").read_text().split())
    assert "the table stands at `table.pose.position` [0.68, 0, 0], unturned" in stated
    poses = {json.dumps(json.loads(f.read_text())["table"]["pose"]) for f in (root / "scenes").glob("exp*/*.json")}
    assert [json.loads(p) for p in poses] == [{"position": [0.68, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0]}]


def test_the_readmes_table_is_the_report_of_the_committed_summaries():
    from singulate.summaries import load_summaries, readme_table, results_table

    root = Path(__file__).resolve().parent.parent
    summaries = load_summaries(root / "docs" / "results" / "runs")
    assert readme_table((root / "README.md").read_text()) == results_table(summaries), \
        "regenerate it: singulate report --table docs/results/runs --readme README.md"


def test_the_protocol_pages_version_table_is_the_messages():
    import shared.messages as messages
    from shared.wire import Schema

    for schema in [v for v in vars(messages).values() if isinstance(v, Schema)]:
        assert f"`{schema.name}` | {schema.version[0]}.{schema.version[1]} |" in PAGE, schema.name


def test_the_run_summaries_behind_the_readme_are_not_ignored_by_git():
    import subprocess

    root = Path(__file__).resolve().parent.parent
    ignored = subprocess.run(["git", "check-ignore", "-q", "docs/results/runs/exp1-cnn-s0.json"], cwd=root)
    assert ignored.returncode == 1, "docs/results/runs/ is ignored: its summaries would never reach git"


def test_the_protocol_pages_weights_list_is_named_weights():
    # the list is kept by hand in two places; this keeps them the same
    from shared.push_cnn.network import DEFAULT_WEIGHTS, NAMED_WEIGHTS

    assert f"(`--weights {'|'.join(NAMED_WEIGHTS)}|PATH`, default `{DEFAULT_WEIGHTS}`" in PAGE
