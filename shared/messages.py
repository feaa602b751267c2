"""The messages of the singulate protocol (docs/protocol.md is the prose version of this file).

Units: metres, radians, seconds. Quaternions are (w, x, y, z). Poses and points are in the
robot's ``base_footprint`` frame unless a field says otherwise.
"""

from __future__ import annotations

from typing import Any

from shared.wire import Array, Bool, Float, Int, ListOf, Map, Schema, Str, struct

ARM_CHOICES = ("left", "right")
SHAPES = ("box", "cylinder", "mesh")

_JOINT_NAMES = ListOf(Str(max_len=128), max_len=128)


def check_execute(body: dict[str, Any]) -> str | None:
    """Cross-field rules of an execute request; returns what is wrong, or None."""
    n = len(body["joint_names"])
    for part in body["parts"]:
        times, positions = part["times"], part["positions"]
        if positions.shape != (len(times), n):
            return (
                f"part {part['name']!r}: positions shape {list(positions.shape)}, "
                f"expected [{len(times)}, {n}]"
            )
        if len(times) and ((times[1:] - times[:-1]) <= 0).any():
            return f"part {part['name']!r}: times must increase strictly"
    return None


def check_frame(body: dict[str, Any]) -> str | None:
    """Cross-field rules of a frame; returns what is wrong, or None."""
    h, w = body["height"], body["width"]
    if body["rgb"].shape[:2] != (h, w) or body["depth"].shape != (h, w):
        return f"rgb {list(body['rgb'].shape)} / depth {list(body['depth'].shape)} do not match {w} x {h}"
    if len(body["joint_names"]) != len(body["joint_positions"]):
        return "joint_names and joint_positions differ in length"
    return None


CONTEXT = struct(  # where a frame sits in a run: for the shared ``push`` timeline, the ranker and the planner's seed
    optional=("seed",),
    seed=Int(lo=0, hi=2**62),         # the run's --seed (0 when absent), mixed into each plan's seed
    trial_id=Str(max_len=256),
    push=Int(lo=0, hi=10_000),        # pushes executed in this trial before this frame
    step=Int(lo=0, hi=10**9),         # run-wide counter: Rerun's ``push`` timeline
)

IMAGE_FIELDS = dict(  # a frame's images and camera, in frames and rank requests
    width=Int(lo=1, hi=8192),
    height=Int(lo=1, hi=8192),
    rgb=Array("uint8", (None, None, 3)),
    depth=Array("float32", (None, None)),
    K=Array("float64", (3, 3), finite=True),
    T_base_camera=Array("float64", (4, 4), finite=True),
)

FRAME = Schema(
    "singulate/frame",
    (1, 1),  # 1.1: optional context
    struct(
        optional=("context",),
        frame_id=Str(max_len=256),
        scene=Str(max_len=256),
        stamp=Float(lo=0.0),
        **IMAGE_FIELDS,
        joint_names=_JOINT_NAMES,
        joint_positions=Array("float64", (None,), finite=True, max_elements=128),
        context=CONTEXT,
    ),
    rule=check_frame,
)

ROBOT_LABEL = -1  # ground-truth label of pixels that see the robot; objects are 1.., nothing is 0

GROUND_TRUTH = Schema(
    "singulate/ground_truth",
    (1, 1),  # 1.1: robot pixels are labelled ROBOT_LABEL
    struct(
        optional=("labels", "frame_id"),
        frame_id=Str(max_len=256),
        scene=Str(max_len=256),
        stamp=Float(lo=0.0),
        objects=ListOf(
            struct(
                optional=("mesh",),
                name=Str(max_len=256),
                shape=Str(choices=SHAPES),
                size=Array("float64", (3,), finite=True),
                mesh=Str(),
                position=Array("float64", (3,), finite=True),
                quaternion=Array("float64", (4,), finite=True),
            ),
            max_len=256,
        ),
        labels=Array("int32", (None, None)),
    ),
)

# 1.1: optional context, stamped on the frames that follow
RESET_REQUEST = Schema("singulate/reset_request", (1, 1), struct(optional=("context",), scene=Map(), context=CONTEXT))

CAPTURE_REQUEST = Schema("singulate/capture_request", (1, 1), struct(optional=("context",), context=CONTEXT))

ABORT_REQUEST = Schema("singulate/abort_request", (1, 0), struct())

GROUND_TRUTH_REQUEST = Schema("singulate/ground_truth_request", (1, 0), struct())

# privileged: the exact physics of a frame, for counterfactual rollouts (labeller, oracle)
PHYSICS_STATE_REQUEST = Schema("singulate/physics_state_request", (1, 0), struct(frame_id=Str(max_len=256)))

PHYSICS_STATE = Schema(
    "singulate/physics_state",
    (1, 0),
    struct(
        frame_id=Str(max_len=256),
        scene=Map(),                                    # the scene document the robot loaded (meshes inlined)
        physx=Array("uint8", (None,), max_elements=64_000_000),   # PhysxSystem.pack() at the frame
        joint_names=_JOINT_NAMES,
        joint_positions=Array("float64", (None,), finite=True),
        labels=Array("int32", (None, None)),            # the frame's ground-truth label image
    ),
)


ACK = Schema(
    "singulate/ack",
    (1, 0),
    struct(optional=("error", "frame_id"), ok=Bool(), error=Str(), frame_id=Str(max_len=256)),
)

TRAJECTORY_PART = struct(
    name=Str(max_len=64),
    times=Array("float64", (None,), finite=True, max_elements=100_000),
    positions=Array("float64", (None, None), finite=True, max_elements=1_000_000),
)

TRAJECTORY = struct(  # one arm's motion: what the planner answers and the robot executes
    arm=Str(choices=ARM_CHOICES),
    joint_names=_JOINT_NAMES,
    parts=ListOf(TRAJECTORY_PART, min_len=1, max_len=16),
)

EXECUTE_REQUEST = Schema(
    "singulate/execute_request",
    (1, 1),  # 1.1: optional context, stamped on the frame after the motion
    struct(optional=("context",), **TRAJECTORY.fields, context=CONTEXT),
    rule=check_execute,
)

EXECUTE_REPLY = Schema(
    "singulate/execute_reply",
    (1, 2),  # 1.1: table_contacts; 1.2: timing
    struct(
        optional=("failed_part", "error", "frame_id", "table_contacts", "timing"),
        ok=Bool(),
        failed_part=Str(max_len=64),
        error=Str(),
        frame_id=Str(max_len=256),
        max_tracking_error=Float(lo=0.0),
        table_contacts=ListOf(Str(max_len=128), max_len=128),
        timing=struct(motion=Float(lo=0.0), settle=Float(lo=0.0), render=Float(lo=0.0)),  # wall s
    ),
)

ERROR_REPORT = Schema(
    "singulate/error_report",
    (1, 0),
    struct(
        role=Str(max_len=64),
        implementation=Str(max_len=128),
        key=Str(),
        schema=Str(),
        reason=Str(max_len=16384),
        time=Float(),
    ),
)


def check_proposal_columns(p: dict[str, Any]) -> str | None:
    """Every proposal column has one row per proposal; returns what is wrong, or None."""
    m = len(p["angle"])
    shapes = {"pixel": (m, 2), "start": (m, 3), "direction": (m, 3), "length": (m,), "segment": (m,)}
    for name, shape in shapes.items():
        if p[name].shape != shape:
            return f"proposals.{name} has shape {list(p[name].shape)}, expected {list(shape)} ({m} proposals)"
    return None


def check_proposals(body: dict[str, Any]) -> str | None:
    """Cross-field rules of a proposals message; returns what is wrong, or None."""
    if body.get("error") is None and (body.get("table") is None or body.get("segments") is None):
        return "table and segments are required unless error says why there are none"
    if body.get("segments") is not None and body["segments"].shape != (body["height"], body["width"]):
        return f"segments {list(body['segments'].shape)} do not match {body['width']} x {body['height']}"
    return check_proposal_columns(body["proposals"])


MAX_PROPOSALS = 4096

TABLE = struct(
    normal=Array("float64", (3,), finite=True),
    offset=Float(),
    hull=Array("float64", (None, 3), finite=True, max_elements=3 * 4096),
)

PROPOSAL_COLUMNS = struct(  # columns: row i of each is proposal i
    pixel=Array("int32", (None, 2), max_elements=2 * MAX_PROPOSALS),
    angle=Array("float64", (None,), finite=True, max_elements=MAX_PROPOSALS),
    start=Array("float64", (None, 3), finite=True, max_elements=3 * MAX_PROPOSALS),
    direction=Array("float64", (None, 3), finite=True, max_elements=3 * MAX_PROPOSALS),
    length=Array("float64", (None,), finite=True, max_elements=MAX_PROPOSALS),
    segment=Array("int32", (None,), max_elements=MAX_PROPOSALS),
)

def check_label_request(body: dict[str, Any]) -> str | None:
    """One target per proposal, every column as long."""
    n = len(body["targets"])
    for name, column in body["proposals"].items():
        if len(column) != n:
            return f"proposals.{name} has {len(column)} rows, targets {n}"
    return None


PUSH_COLUMNS = ("start", "direction", "length", "segment")   # what a counterfactual push needs of a proposal

# privileged: counterfactual labels of a frame's proposals, from a labeller beside the lane's
# simrobot (privileged/labeller.py; ``collect --lanes``)
LABEL_REQUEST = Schema(
    "singulate/label_request",
    (1, 0),
    struct(
        frame_id=Str(max_len=256),
        proposals=struct(**{name: PROPOSAL_COLUMNS.fields[name] for name in PUSH_COLUMNS}),
        targets=Array("int32", (None,), max_elements=MAX_PROPOSALS),   # the object each proposal lies on; -1: none
        later=Bool(),                                                   # also the oracle's longer settling
    ),
    rule=check_label_request,
)

LABEL_REPLY = Schema(
    "singulate/label_reply",
    (1, 0),
    struct(frame_id=Str(max_len=256), outcomes=ListOf(Map(), max_len=MAX_PROPOSALS)),
)


PROPOSALS = Schema(
    "singulate/proposals",
    (1, 2),  # 1.1: optional context (the frame's); 1.2: optional separation
    struct(
        optional=("table", "segments", "error", "context", "separation"),
        frame_id=Str(max_len=256),
        stamp=Float(lo=0.0),
        width=Int(lo=1, hi=8192),
        height=Int(lo=1, hi=8192),
        K=Array("float64", (3, 3), finite=True),
        T_base_camera=Array("float64", (4, 4), finite=True),
        table=TABLE,
        segments=Array("int32", (None, None)),
        proposals=PROPOSAL_COLUMNS,
        elapsed=Float(lo=0.0),
        error=Str(max_len=16384),
        context=CONTEXT,
        separation=struct(gaps=Array("float64", (None,), finite=True, max_elements=MAX_PROPOSALS)),
    ),
    rule=check_proposals,
)


def check_plan_request(body: dict[str, Any]) -> str | None:
    """Cross-field rules of a plan request; returns what is wrong, or None."""
    p, scores = body["proposals"], body["scores"]
    m = len(scores)
    for name, shape in {"start": (m, 3), "direction": (m, 3), "length": (m,)}.items():
        if p[name].shape != shape:
            return f"proposals.{name} has shape {list(p[name].shape)}, expected {list(shape)} ({m} scores)"
    if m and (scores.min() < 0.0 or scores.max() > 1.0):
        return f"scores must lie in [0, 1], got {scores.min():.3g} .. {scores.max():.3g}"
    if len(body["table"]["hull"]) < 3:
        return "table.hull needs at least 3 corners"
    return None


PLAN_REQUEST = Schema(
    "singulate/plan_request",
    (1, 1),  # 1.1: optional threshold
    struct(
        optional=("max_attempts", "threshold"),
        frame_id=Str(max_len=256),
        table=TABLE,
        proposals=struct(
            start=Array("float64", (None, 3), finite=True, max_elements=3 * MAX_PROPOSALS),
            direction=Array("float64", (None, 3), finite=True, max_elements=3 * MAX_PROPOSALS),
            length=Array("float64", (None,), finite=True, max_elements=MAX_PROPOSALS),
        ),
        scores=Array("float64", (None,), finite=True, max_elements=MAX_PROPOSALS),
        max_attempts=Int(lo=1, hi=MAX_PROPOSALS),
        threshold=Float(lo=0.0, hi=1.0),
    ),
    rule=check_plan_request,
)

PLAN_REPLY = Schema(
    "singulate/plan_reply",
    (1, 2),  # 1.1: push_length; 1.2: attempts' code and stance, safety_stop
    struct(
        optional=("proposal", "trajectory", "reason", "push_length", "safety_stop"),
        ok=Bool(),
        frame_id=Str(max_len=256),
        proposal=Int(lo=0, hi=MAX_PROPOSALS),
        push_length=Float(lo=0.0),   # m the planned push goes past its start (<= the proposal's length)
        trajectory=TRAJECTORY,
        attempts=ListOf(
            struct(
                optional=("arm", "code", "stance"),
                proposal=Int(lo=0, hi=MAX_PROPOSALS),
                score=Float(),
                ok=Bool(),
                arm=Str(choices=ARM_CHOICES),
                reason=Str(max_len=4096),
                code=Str(max_len=64),      # 1.2: why not, one of REFUSAL_CODES (empty when ok)
                stance=Str(max_len=64),    # 1.2: how the gripper is held (when ok)
                elapsed=Float(lo=0.0),
            ),
            max_len=MAX_PROPOSALS,
        ),
        reason=Str(max_len=4096),
        elapsed=Float(lo=0.0),
        safety_stop=Bool(),            # 1.2: the wall-clock safety stop ended the search
    ),
)


def check_rank_request(body: dict[str, Any]) -> str | None:
    """Cross-field rules of a rank request; returns what is wrong, or None."""
    h, w = body["height"], body["width"]
    for name in ("rgb", "depth", "segments"):
        if body[name].shape[:2] != (h, w):
            return f"{name} {list(body[name].shape)} does not match {w} x {h}"
    return check_proposal_columns(body["proposals"])


RANK_REQUEST = Schema(
    "singulate/rank_request",
    (1, 1),
    struct(
        frame_id=Str(max_len=256),
        trial=struct(
            optional=("previous", "step", "seed"),
            trial_id=Str(max_len=256),
            seed=Int(lo=0, hi=2**62),               # the run's --seed (0 when absent): see "Seeds"
            push=Int(lo=0, hi=10_000),              # pushes executed in this trial so far
            step=Int(lo=0, hi=10**9),               # the run's ``push`` timeline (visualisation)
            previous=struct(                        # the push executed last in this trial
                frame_id=Str(max_len=256),           # the frame it was chosen on
                proposal=Int(lo=0, hi=MAX_PROPOSALS),  # its index among that frame's proposals
            ),
        ),
        **IMAGE_FIELDS,
        table=TABLE,
        segments=Array("int32", (None, None)),
        proposals=PROPOSAL_COLUMNS,
    ),
    rule=check_rank_request,
)

def check_scores(body: dict[str, Any]) -> str | None:
    scores = body["scores"]
    if len(scores) and (scores.min() < 0.0 or scores.max() > 1.0):
        return f"scores must lie in [0, 1], got {scores.min():.3g} .. {scores.max():.3g}"
    return None


RANK_REPLY = Schema(
    "singulate/rank_reply", (1, 0),
    struct(
        optional=("implementation", "weights_sha256", "decision_threshold", "clearance_check"),
        frame_id=Str(max_len=256),
        implementation=Str(max_len=128),
        weights_sha256=Str(max_len=64),
        decision_threshold=Float(lo=0.0, hi=1.0),   # the cnn's: the p its score 0.5 stands for
        clearance_check=Bool(),                      # the cnn's: crowded pre-push points scored 0
        scores=Array("float64", (None,), finite=True, max_elements=MAX_PROPOSALS),  # one per proposal
        elapsed=Float(lo=0.0),
    ),
    rule=check_scores,
)

TRIAL_REQUEST = Schema(
    "singulate/trial_request",
    (1, 1),
    struct(
        optional=("max_pushes", "step", "seed"),
        trial_id=Str(max_len=256),
        seed=Int(lo=0, hi=2**62),         # the run's --seed (default 0), put in every frame's context
        experiment=Str(max_len=64),
        method=Str(max_len=128),          # label of the ranker under test, for the record
        scene=Map(),
        referee_stop=Bool(),              # end at the first successful check
        max_pushes=Int(lo=0, hi=1000),    # default: floor(1.3 n) + 1
        step=Int(lo=0, hi=10**9),         # first value of the run's ``push`` timeline for this trial
    ),
)

PROGRESS = Schema(
    "singulate/trial_progress",
    (1, 0),
    struct(
        optional=("min_distance", "step"),
        trial_id=Str(max_len=256),
        push=Int(lo=0, hi=10_000),
        budget=Int(lo=0, hi=10_000),
        step=Int(lo=0, hi=10**9),
        event=Str(max_len=64),            # reset, pushed, ended
        min_distance=Float(),
        text=Str(max_len=4096),
    ),
)

# The settings a service runs with, on NS/config/ROLE (field names and values of its settings dataclass)
CONFIG_REQUEST = Schema("singulate/config_request", (1, 0), struct())
SERVICE_CONFIG = Schema(
    "singulate/service_config", (1, 1),   # 1.1: optional commit
    struct(optional=("commit",), role=Str(max_len=64), implementation=Str(max_len=256), settings=Map(),
           commit=Str(max_len=128)),
)

# A trial record (one line of results.jsonl): plain JSON; docs/protocol.md lists its fields. Those
# every record has are checked; the rest (what a trial did, and what bench or collect add) pass as
# they are.
TERMINATIONS = ("success", "budget", "no_positive_proposal", "seen_singulated", "no_plan", "aborted")
TRIAL_RECORD = Schema(
    "singulate/trial_record", (1, 1),   # 1.1: termination seen_singulated
    struct(
        open=True,
        optional=("budget", "stopping_rule", "reason", "initial_min_distance", "initial_success", "after_push",
                  "success_after_push", "time", "final_poses", "started", "finished",
                  "seed", "ranker", "reruns", "missing", "lost_at", "attempt", "scene_file"),
        format=Str(max_len=64), trial_id=Str(max_len=256), scene=Str(max_len=256), experiment=Str(max_len=256),
        method=Str(max_len=256), n_objects=Int(lo=0, hi=1000), success=Bool(), pushes=Int(lo=0, hi=10_000),
        termination=Str(max_len=64, choices=TERMINATIONS), budget=Int(lo=0, hi=10_000), stopping_rule=Str(max_len=64),
        reason=Str(max_len=1_000_000), initial_min_distance=Float(), initial_success=Bool(),
        after_push=ListOf(Map(), max_len=10_000), success_after_push=ListOf(Bool(), max_len=10_000),
        time=Map(), final_poses=Map(),
        started=Float(), finished=Float(), seed=Int(lo=0, hi=2**63), ranker=Map(),
        reruns=ListOf(Map(), max_len=1000), missing=Str(max_len=64), lost_at=Float(), attempt=Int(lo=1, hi=1000),
        scene_file=Str(max_len=4096),
    ),
)
