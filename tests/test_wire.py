import msgpack
import numpy as np
import pytest

from shared.messages import ACK, EXECUTE_REQUEST, FRAME
from shared.wire import WireError


def _frame(h=4, w=6):
    rng = np.random.default_rng(0)
    return {
        "frame_id": "run.abcd.000001", "scene": "exp1/000", "stamp": 1.5, "width": w, "height": h,
        "rgb": rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
        "depth": rng.random((h, w), dtype=np.float32),
        "K": np.array([[530.0, 0, 479.5], [0, 530, 269.5], [0, 0, 1]]),
        "T_base_camera": np.eye(4),
        "joint_names": ["a", "b"], "joint_positions": np.array([0.1, -0.2]),
    }


def _envelope(payload: bytes) -> dict:
    return msgpack.unpackb(payload, raw=False)


def test_frame_round_trip_keeps_arrays_exactly():
    body = _frame()
    body["depth"][0, 0] = np.nan  # invalid pixels are allowed in depth
    out = FRAME.decode(FRAME.encode(body), "k")
    for name in ("rgb", "depth", "K", "T_base_camera", "joint_positions"):
        np.testing.assert_array_equal(out[name], body[name])
        assert out[name].dtype == body[name].dtype
    assert out["frame_id"] == body["frame_id"] and out["joint_names"] == ["a", "b"]


def test_arrays_are_little_endian_c_order_bytes():
    env = _envelope(FRAME.encode(_frame()))
    depth = env["body"]["depth"]
    assert depth["dtype"] == "<f4" and depth["shape"] == [4, 6] and len(depth["data"]) == 4 * 6 * 4
    assert env["schema"] == "singulate/frame" and env["version"] == [1, 1]


def test_big_endian_input_is_sent_little_endian():
    body = _frame()
    body["K"] = body["K"].astype(">f8")
    out = FRAME.decode(FRAME.encode(body), "k")
    np.testing.assert_array_equal(out["K"], _frame()["K"])


def test_newer_minor_with_unknown_fields_is_accepted():
    env = _envelope(FRAME.encode(_frame()))
    env["version"] = [1, 7]
    env["body"]["future_field"] = 3
    out = FRAME.decode(msgpack.packb(env, use_bin_type=True), "k")
    assert "future_field" not in out


@pytest.mark.parametrize("mutate, needle", [
    (lambda e: e.update(version=[2, 0]), "version 2.0 is not supported"),
    (lambda e: e.update(schema="singulate/other"), "got schema"),
    (lambda e: e.update(version="1.0"), "is not [major, minor]"),
    (lambda e: e["body"].pop("K"), "K: missing"),
    (lambda e: e["body"]["K"].update(dtype="<f4", data=b"\0" * 36), "dtype float32 where float64"),
    (lambda e: e["body"]["K"].update(shape=[9], data=b"\0" * 72), "shape [9] where [3, 3]"),
    (lambda e: e["body"]["K"].update(data=b"\0" * 5), "5 data bytes"),
    (lambda e: e["body"]["K"].update(dtype=">f8"), "big-endian"),
    (lambda e: e["body"]["K"].update(dtype="nonsense"), "unknown dtype"),
    (lambda e: e["body"].update(K={"shape": [3, 3], "data": b"", "extra": 1}), "expected an array map"),
    (lambda e: e["body"].update(stamp="soon"), "stamp: expected a number"),
    (lambda e: e["body"].update(width=5), "do not match"),
])
def test_malformed_frames_are_rejected_with_key_schema_and_reason(mutate, needle):
    env = _envelope(FRAME.encode(_frame()))
    mutate(env)
    with pytest.raises(WireError) as info:
        FRAME.decode(msgpack.packb(env, use_bin_type=True), "singulate/robot/frame")
    text = str(info.value)
    assert needle in text and "singulate/robot/frame" in text and "singulate/frame" in text


def test_nan_pose_is_rejected():
    env = _envelope(FRAME.encode(_frame()))
    T = np.eye(4)
    T[0, 3] = np.nan
    env["body"]["T_base_camera"]["data"] = T.tobytes()
    with pytest.raises(WireError, match="NaN or infinite"):
        FRAME.decode(msgpack.packb(env, use_bin_type=True), "k")


@pytest.mark.parametrize("payload", [b"", b"\xc1garbage", b"\x93\x01\x02\x03", msgpack.packb({"schema": 1})])
def test_non_messages_are_rejected(payload):
    with pytest.raises(WireError):
        ACK.decode(payload, "k")


def test_oversized_array_is_rejected_before_allocation():
    env = _envelope(FRAME.encode(_frame()))
    env["body"]["rgb"]["shape"] = [100_000, 100_000, 3]
    with pytest.raises(WireError, match="more than the limit"):
        FRAME.decode(msgpack.packb(env, use_bin_type=True), "k")


def test_execute_request_cross_checks_shapes_and_times():
    good = {"arm": "left", "joint_names": list("abcdefg"),
            "parts": [{"name": "reach", "times": np.array([0.0, 1.0]), "positions": np.zeros((2, 7))}]}
    assert EXECUTE_REQUEST.decode(EXECUTE_REQUEST.encode(good))["arm"] == "left"
    bad = dict(good, parts=[{"name": "reach", "times": np.array([0.0, 0.0]), "positions": np.zeros((2, 7))}])
    with pytest.raises(ValueError, match="increase strictly"):
        EXECUTE_REQUEST.encode(bad)
    with pytest.raises(ValueError, match="not one of"):
        EXECUTE_REQUEST.encode(dict(good, arm="middle"))


def test_sender_bugs_raise_on_encode():
    with pytest.raises(ValueError, match="missing"):
        ACK.encode({})


def test_the_trial_record_checks_its_fields_and_keeps_the_rest():
    from services.orchestrator.trial import TrialSpec, aborted_record
    from shared.messages import TRIAL_RECORD
    from shared.scene import SCENES_ROOT, load_scene

    record = aborted_record(TrialSpec("t", load_scene(SCENES_ROOT / "exp1" / "000.json"), "exp1", "m"), "why")
    record |= {"interactions": 3, "missing": None, "min_distance_after_push": [None, 0.01]}   # others add fields
    assert TRIAL_RECORD.decode(TRIAL_RECORD.encode(record)) == record
    for bad, why in ((record | {"termination": "gave_up"}, "not one of"), (record | {"pushes": -1}, "pushes"),
                     ({k: v for k, v in record.items() if k != "trial_id"}, "trial_id: missing")):
        with pytest.raises(ValueError, match=why):
            TRIAL_RECORD.encode(bad)
