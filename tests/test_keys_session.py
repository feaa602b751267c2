import pytest

from shared.keys import Keys
from shared.protocol import FrameIds, is_positive, positive_threshold
from shared.session import SessionConfig


def test_keys_live_under_the_namespace():
    k = Keys("lab/stack2")
    assert k.frame == "lab/stack2/robot/frame"
    assert k.alive("simrobot", "sapien") == "lab/stack2/alive/simrobot/sapien"
    assert k.parse_alive("lab/stack2/alive/ranker/cnn") == ("ranker", "cnn")
    assert k.parse_alive("other/alive/ranker/cnn") is None
    assert k.ground_truth_frame.startswith(k.ground_truth_prefix + "/")


@pytest.mark.parametrize("bad", ["", "a//b", "a/*", "with space", "/lead"])
def test_bad_namespaces_are_refused(bad):
    with pytest.raises(ValueError):
        Keys(bad)


def test_session_config_from_environment(monkeypatch):
    monkeypatch.setenv("SINGULATE_ZENOH_MODE", "client")
    monkeypatch.setenv("SINGULATE_ZENOH_CONNECT", "tcp/127.0.0.1:9000, tcp/127.0.0.1:9001")
    monkeypatch.setenv("SINGULATE_NAMESPACE", "ns1")
    c = SessionConfig.from_env()
    assert c.mode == "client" and c.connect == ["tcp/127.0.0.1:9000", "tcp/127.0.0.1:9001"]
    assert c.keys.frame == "ns1/robot/frame"
    assert SessionConfig.from_env().env()["SINGULATE_ZENOH_CONNECT"] == "tcp/127.0.0.1:9000,tcp/127.0.0.1:9001"


def test_defaults_are_loopback_and_multicast_off():
    c = SessionConfig()
    assert c.connect == ["tcp/127.0.0.1:7447"] and c.listen == []
    conf = c.zenoh_config()
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("transport/shared_memory/enabled") == "false"


def test_frame_ids_are_unique_across_instances():
    a, b = FrameIds("run1"), FrameIds("run1")
    ids = {a.next() for _ in range(100)} | {b.next() for _ in range(100)}
    assert len(ids) == 200 and all(i.startswith("run1.") for i in ids)


def test_positive_threshold(monkeypatch):
    assert positive_threshold() == 0.5 and is_positive(0.5, 0.5) and not is_positive(0.49, 0.5)
    monkeypatch.setenv("SINGULATE_POSITIVE_THRESHOLD", "0.7")
    assert positive_threshold() == 0.7 and not is_positive(0.6, positive_threshold())
    monkeypatch.setenv("SINGULATE_POSITIVE_THRESHOLD", "2")
    with pytest.raises(ValueError):
        positive_threshold()


def test_frame_sequence_is_the_frame_id_counter():
    from shared.protocol import FrameIds, frame_sequence

    ids = FrameIds("run")
    assert [frame_sequence(ids.next()) for _ in range(3)] == [1, 2, 3]
    assert frame_sequence("not-a-frame-id") is None
