"""shared/runner: where a service's settings come from (defaults < environment alias < --config <
its own flags), and that a bad value anywhere is a clear error, not a crash."""

import pytest

from services.perception.__main__ import main as perception_main
from services.planner.config import PlannerConfig
from services.ranker.__main__ import ENTRY as RANKER
from services.simrobot.__main__ import ENTRY as SIMROBOT
from shared.runner import build_parser, resolve_settings


def _args(entry, argv):
    parser, flagged = build_parser(entry)
    return parser.parse_args(argv), flagged


def test_each_source_overrides_the_one_before(monkeypatch, tmp_path):
    monkeypatch.delenv("SINGULATE_RANKER_WEIGHTS", raising=False)
    monkeypatch.delenv("SINGULATE_POSITIVE_THRESHOLD", raising=False)
    monkeypatch.setenv("SINGULATE_RANKER", "random")
    args, flagged = _args(RANKER, [])
    assert resolve_settings(RANKER, args, flagged).impl == "random"          # the alias over the default
    config = tmp_path / "ranker.yaml"
    config.write_text("impl: cnn\nseed: 4\npositive_threshold: 0.3\n")
    args, flagged = _args(RANKER, ["--config", str(config)])
    settings = resolve_settings(RANKER, args, flagged)
    assert (settings.impl, settings.seed, settings.positive_threshold) == ("cnn", 4, 0.3)   # the file over it
    args, flagged = _args(RANKER, ["--config", str(config), "--impl", "baseline"])
    assert resolve_settings(RANKER, args, flagged).impl == "baseline"        # a flag over the file
    assert resolve_settings(RANKER, args, flagged).seed == 4


def test_bad_settings_name_where_they_came_from(monkeypatch, tmp_path):
    monkeypatch.setenv("SINGULATE_POSITIVE_THRESHOLD", "lots")
    args, flagged = _args(RANKER, [])
    with pytest.raises(ValueError, match="SINGULATE_POSITIVE_THRESHOLD"):
        resolve_settings(RANKER, args, flagged)
    monkeypatch.setenv("SINGULATE_POSITIVE_THRESHOLD", "1.5")
    with pytest.raises(ValueError, match="outside"):
        resolve_settings(RANKER, args, flagged)
    monkeypatch.delenv("SINGULATE_POSITIVE_THRESHOLD")
    config = tmp_path / "simrobot.yaml"
    config.write_text("widht: 320\n")
    args, flagged = _args(SIMROBOT, ["--config", str(config)])
    with pytest.raises(ValueError, match=r"simrobot.yaml.*unknown simrobot settings \['widht'\]"):
        resolve_settings(SIMROBOT, args, flagged)


def test_a_service_with_an_unusable_config_exits_with_status_2(tmp_path, caplog):
    config = tmp_path / "perception.yaml"
    config.write_text("lengths: [-1]\n")
    assert perception_main(["--config", str(config)]) == 2
    assert "out of range" in caplog.text and "perception.yaml" in caplog.text


def test_the_push_lengths_come_from_their_environment_alias(monkeypatch):
    from services.perception.__main__ import ENTRY
    from services.perception.config import LENGTHS_ENV

    monkeypatch.setenv(LENGTHS_ENV, "0.2")
    assert resolve_settings(ENTRY, _args(ENTRY, [])[0]).lengths == (0.2,)
    monkeypatch.setenv(LENGTHS_ENV, "0.2,0.05")
    assert resolve_settings(ENTRY, _args(ENTRY, [])[0]).lengths == (0.2, 0.05)
    monkeypatch.setenv(LENGTHS_ENV, "0.2,x")
    with pytest.raises(ValueError, match="comma-separated numbers"):
        resolve_settings(ENTRY, _args(ENTRY, [])[0])


def test_the_planner_threshold_is_a_setting_like_any_other():
    assert PlannerConfig().positive_threshold == 0.5
    with pytest.raises(ValueError, match="positive_threshold"):
        PlannerConfig(positive_threshold=2.0)
